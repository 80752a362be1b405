//! A plain row-major f32 tensor, the currency between burn, tract and ONNX Runtime here.

/// Row-major f32 data with its shape.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorF32 {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl TensorF32 {
    /// Checks that `data` holds exactly the elements of `shape`.
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Result<TensorF32, String> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(format!("shape {shape:?} holds {n} values, got {}", data.len()));
        }
        Ok(TensorF32 { shape, data })
    }

    pub fn zeros(shape: Vec<usize>) -> TensorF32 {
        let n = shape.iter().product();
        TensorF32 {
            shape,
            data: vec![0.0; n],
        }
    }

    /// The largest |a - b| over two tensors of the same shape (infinite when shapes differ,
    /// NaN-aware: a NaN on either side counts as infinite).
    pub fn max_abs_diff(&self, other: &TensorF32) -> f64 {
        if self.shape != other.shape {
            return f64::INFINITY;
        }
        self.data
            .iter()
            .zip(&other.data)
            .map(|(&a, &b)| {
                let d = (a as f64 - b as f64).abs();
                if d.is_nan() {
                    f64::INFINITY
                } else {
                    d
                }
            })
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_is_checked_and_diffs_measured() {
        assert!(TensorF32::new(vec![2, 2], vec![0.0; 3]).is_err());
        let a = TensorF32::new(vec![2], vec![1.0, 2.0]).unwrap();
        let b = TensorF32::new(vec![2], vec![1.5, 2.0]).unwrap();
        assert_eq!(a.max_abs_diff(&b), 0.5);
        assert_eq!(a.max_abs_diff(&TensorF32::zeros(vec![1, 2])), f64::INFINITY);
        let n = TensorF32::new(vec![2], vec![f32::NAN, 2.0]).unwrap();
        assert_eq!(a.max_abs_diff(&n), f64::INFINITY);
    }
}
