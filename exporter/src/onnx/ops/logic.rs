//! Comparisons and selection: Less, Greater, Where (the attention mask). Less/Greater since opset
//! 9 on floats and integers, Where since 9.

use crate::onnx::{BuildError, GraphBuilder, Value};

pub fn less(b: &mut GraphBuilder, x: &Value, y: &Value) -> Result<Value, BuildError> {
    b.node("Less", &[x, y], &[], "x < y")
}

pub fn greater(b: &mut GraphBuilder, x: &Value, y: &Value) -> Result<Value, BuildError> {
    b.node("Greater", &[x, y], &[], "x > y")
}

/// `cond ? x : y`, broadcast.
pub fn where_(b: &mut GraphBuilder, cond: &Value, x: &Value, y: &Value) -> Result<Value, BuildError> {
    b.node("Where", &[cond, x, y], &[], "cond ? x : y")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onnx::ops::shape::unsqueeze;
    use crate::onnx::ops::testing::{check_both, f32_in, Case};
    use tisa_runtime::Tensor;

    #[test]
    fn a_causal_mask_from_comparisons() {
        // mask[i][j] = j > i ? -1e9 : x[i][j] for a 3×3 x, with i and j as i64 constants.
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[3, 3])?;
            let idx = b.initializer_i64("idx", &[3], &[0, 1, 2], "positions")?;
            let rows = unsqueeze(b, &idx, &[1])?;
            let cols = unsqueeze(b, &idx, &[0])?;
            let future = greater(b, &cols, &rows)?;
            let neg = b.scalar_f32("neg", -1e9)?;
            where_(b, &future, &neg, &xi)
        });
        let x = Tensor::new(vec![3, 3], (1..=9).map(|v| v as f32).collect()).unwrap();
        let n = -1e9;
        check_both(
            &case,
            &[("x", x)],
            &[3, 3],
            &[1.0, n, n, 4.0, 5.0, n, 7.0, 8.0, 9.0],
            0.0,
        );
    }

    #[test]
    fn less_selects() {
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[4])?;
            let y = f32_in(b, "y", &[4])?;
            let c = less(b, &xi, &y)?;
            where_(b, &c, &xi, &y)
        });
        let x = Tensor::new(vec![4], vec![1.0, 5.0, -2.0, 0.0]).unwrap();
        let y = Tensor::new(vec![4], vec![2.0, 3.0, -3.0, 0.0]).unwrap();
        check_both(&case, &[("x", x), ("y", y)], &[4], &[1.0, 3.0, -3.0, 0.0], 0.0);
    }
}
