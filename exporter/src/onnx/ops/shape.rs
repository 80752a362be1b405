//! Shape operators: Reshape, Transpose, Concat, Gather, Shape, Slice, Unsqueeze, Range, Cast.
//! Unsqueeze takes its axes as an attribute before opset 13 and as an input from 13 on; the rest
//! keep one signature over the opsets the exporter writes (Slice with inputs since 10, Range 11).

use crate::onnx::{Attr, BuildError, Elem, GraphBuilder, Value};

/// Reshape to a constant target (`0` copies the input's axis, `-1` is inferred).
pub fn reshape(b: &mut GraphBuilder, x: &Value, shape: &[i64]) -> Result<Value, BuildError> {
    let s = b.const_i64("shape", shape)?;
    b.node(
        "Reshape",
        &[x, &s],
        &[],
        &format!("reshape to {shape:?} (0 copies, -1 infers)"),
    )
}

/// Reshape to a shape computed in the graph.
pub fn reshape_dynamic(b: &mut GraphBuilder, x: &Value, shape: &Value) -> Result<Value, BuildError> {
    b.node("Reshape", &[x, shape], &[], "reshape to a computed shape")
}

pub fn transpose(b: &mut GraphBuilder, x: &Value, perm: &[i64]) -> Result<Value, BuildError> {
    b.node(
        "Transpose",
        &[x],
        &[("perm", Attr::Ints(perm.to_vec()))],
        &format!("transpose {perm:?}"),
    )
}

pub fn concat(b: &mut GraphBuilder, xs: &[&Value], axis: i64) -> Result<Value, BuildError> {
    b.node(
        "Concat",
        xs,
        &[("axis", Attr::Int(axis))],
        &format!("concatenate along axis {axis}"),
    )
}

/// `x` indexed along `axis` by an i64 `indices` tensor.
pub fn gather(b: &mut GraphBuilder, x: &Value, indices: &Value, axis: i64) -> Result<Value, BuildError> {
    b.node(
        "Gather",
        &[x, indices],
        &[("axis", Attr::Int(axis))],
        &format!("gather along axis {axis}"),
    )
}

/// The shape of `x` as an i64 vector.
pub fn shape_of(b: &mut GraphBuilder, x: &Value) -> Result<Value, BuildError> {
    b.node("Shape", &[x], &[], "shape")
}

/// `x[starts..ends]` along `axes` (constants).
pub fn slice(b: &mut GraphBuilder, x: &Value, starts: &[i64], ends: &[i64], axes: &[i64]) -> Result<Value, BuildError> {
    b.opset().require("Slice", 10)?;
    let s = b.const_i64("starts", starts)?;
    let e = b.const_i64("ends", ends)?;
    let a = b.const_i64("axes", axes)?;
    b.node(
        "Slice",
        &[x, &s, &e, &a],
        &[],
        &format!("slice {starts:?}..{ends:?} on axes {axes:?}"),
    )
}

/// Inserts axes of size 1.
pub fn unsqueeze(b: &mut GraphBuilder, x: &Value, axes: &[i64]) -> Result<Value, BuildError> {
    let doc = format!("insert axes {axes:?}");
    if b.opset().axes_as_input() {
        let a = b.const_i64("axes", axes)?;
        b.node("Unsqueeze", &[x, &a], &[], &doc)
    } else {
        b.node("Unsqueeze", &[x], &[("axes", Attr::Ints(axes.to_vec()))], &doc)
    }
}

/// `[start, start + delta, …)` below `limit` (scalars of one type).
pub fn range(b: &mut GraphBuilder, start: &Value, limit: &Value, delta: &Value) -> Result<Value, BuildError> {
    b.opset().require("Range", 11)?;
    b.node("Range", &[start, limit, delta], &[], "range(start, limit, delta)")
}

pub fn cast(b: &mut GraphBuilder, x: &Value, to: Elem) -> Result<Value, BuildError> {
    let to_code = match to {
        Elem::F32 => 1,
        Elem::I64 => 7,
        Elem::Bool => 9,
    };
    b.node(
        "Cast",
        &[x],
        &[("to", Attr::Int(to_code))],
        &format!("cast to {}", to.name()),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onnx::ops::testing::{check_both, check_both_opset, f32_in, Case};
    use crate::onnx::{Dim, Opset};
    use tisa_runtime::Tensor;

    fn x23() -> Tensor {
        Tensor::new(vec![2, 3], vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]).unwrap()
    }

    #[test]
    fn reshape_and_transpose() {
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[2, 3])?;
            reshape(b, &xi, &[0, 3, 1])
        });
        check_both(&case, &[("x", x23())], &[2, 3, 1], &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0], 0.0);
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[2, 3])?;
            transpose(b, &xi, &[1, 0])
        });
        check_both(&case, &[("x", x23())], &[3, 2], &[0.0, 3.0, 1.0, 4.0, 2.0, 5.0], 0.0);
    }

    #[test]
    fn concat_gather_slice() {
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[2, 3])?;
            concat(b, &[&xi, &xi], 0)
        });
        let mut twice = x23().data;
        twice.extend(x23().data);
        check_both(&case, &[("x", x23())], &[4, 3], &twice, 0.0);
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[2, 3])?;
            let idx = b.initializer_i64("idx", &[2], &[2, 0], "indices")?;
            gather(b, &xi, &idx, 1)
        });
        check_both(&case, &[("x", x23())], &[2, 2], &[2.0, 0.0, 5.0, 3.0], 0.0);
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[2, 3])?;
            slice(b, &xi, &[1], &[3], &[1])
        });
        check_both(&case, &[("x", x23())], &[2, 2], &[1.0, 2.0, 4.0, 5.0], 0.0);
    }

    #[test]
    fn unsqueeze_in_both_signatures() {
        for opset in [11, 13, 17] {
            let case = Case::new(|b| {
                let xi = f32_in(b, "x", &[2, 3])?;
                unsqueeze(b, &xi, &[1])
            });
            check_both_opset(
                &case,
                Opset::new(opset).unwrap(),
                &[("x", x23())],
                &[2, 1, 3],
                &x23().data,
                0.0,
            );
        }
    }

    #[test]
    fn shape_range_cast_on_a_symbolic_axis() {
        // y = cast(range(0, shape(x)[0], 1)) + 0·x[:, 0]: the positions 0..batch as floats.
        let case = Case::new(|b| {
            let xi = b.input("x", Elem::F32, &[Dim::sym("batch"), Dim::Fixed(3)], "x")?;
            let s = shape_of(b, &xi)?;
            let zero = b.scalar_i64("zero", 0)?;
            let n = gather(b, &s, &zero, 0)?;
            let one = b.scalar_i64("one", 1)?;
            let r = range(b, &zero, &n, &one)?;
            cast(b, &r, Elem::F32)
        });
        let x = Tensor::new(vec![4, 3], vec![0.5; 12]).unwrap();
        check_both(&case, &[("x", x)], &[4], &[0.0, 1.0, 2.0, 3.0], 0.0);
    }
}
