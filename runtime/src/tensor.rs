//! A plain f32 tensor: the currency between request decoding, feature building, the runtimes
//! (tract, ONNX Runtime, burn) and the parity check.

/// A dense row-major f32 tensor.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Tensor {
    /// A tensor whose data length matches its shape.
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Result<Tensor, String> {
        let n = element_count(&shape).ok_or_else(|| format!("shape {shape:?} is too large"))?;
        if n != data.len() {
            return Err(format!("shape {shape:?} needs {n} values, got {}", data.len()));
        }
        Ok(Tensor { shape, data })
    }

    pub fn zeros(shape: Vec<usize>) -> Tensor {
        let n = shape.iter().product();
        Tensor {
            shape,
            data: vec![0.0; n],
        }
    }

    /// The size of axis 0 (1 for a scalar).
    pub fn batch(&self) -> usize {
        self.shape.first().copied().unwrap_or(1)
    }

    /// Stacks `n` copies of a batch-1 tensor along axis 0.
    pub fn repeat_batch(&self, n: usize) -> Tensor {
        let mut shape = self.shape.clone();
        if shape.is_empty() {
            shape.push(1);
        }
        let rows = shape[0];
        shape[0] = rows * n;
        let mut data = Vec::with_capacity(self.data.len() * n);
        for _ in 0..n {
            data.extend_from_slice(&self.data);
        }
        Tensor { shape, data }
    }

    /// Concatenates tensors along axis 0; every part must have the same shape after axis 0.
    pub fn stack(parts: &[&Tensor]) -> Result<Tensor, String> {
        let first = parts.first().ok_or("nothing to stack")?;
        let tail = first.shape.get(1..).ok_or("cannot stack scalars")?;
        let mut rows = 0;
        for p in parts {
            if p.shape.get(1..) != Some(tail) {
                return Err(format!("cannot stack {:?} with {:?}", p.shape, first.shape));
            }
            rows += p.shape[0];
        }
        let mut shape = first.shape.clone();
        shape[0] = rows;
        let mut data = Vec::with_capacity(parts.iter().map(|p| p.data.len()).sum());
        for p in parts {
            data.extend_from_slice(&p.data);
        }
        Ok(Tensor { shape, data })
    }

    /// A tensor whose row i is row `rows[i]` of this one (along axis 0).
    pub fn gather_rows(&self, rows: &[usize]) -> Result<Tensor, String> {
        let data = gather_rows(&self.data, self.batch(), rows)?;
        let mut shape = self.shape.clone();
        if shape.is_empty() {
            shape.push(1);
        }
        shape[0] = rows.len();
        Ok(Tensor { shape, data })
    }

    /// The largest |a − b| over two tensors of the same shape; infinite when the shapes differ
    /// or either side holds a NaN.
    pub fn max_abs_diff(&self, other: &Tensor) -> f64 {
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

    /// The largest |value|.
    pub fn max_abs(&self) -> f64 {
        self.data.iter().fold(0.0f64, |m, &v| m.max((v as f64).abs()))
    }

    /// Puts a batch axis of 1 in front.
    pub fn with_batch_axis(mut self) -> Tensor {
        self.shape.insert(0, 1);
        self
    }
}

/// The product of the dims, or `None` on overflow.
pub fn element_count(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d))
}

/// The rows `rows` (along axis 0) of `data`, a row-major tensor of `batch` rows, in that order.
pub fn gather_rows(data: &[f32], batch: usize, rows: &[usize]) -> Result<Vec<f32>, String> {
    let width = data.len().checked_div(batch).unwrap_or(0);
    let mut out = Vec::with_capacity(width * rows.len());
    for &r in rows {
        if r >= batch {
            return Err(format!("row {r} of a batch of {batch}"));
        }
        out.extend_from_slice(&data[r * width..(r + 1) * width]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_checks_length() {
        assert!(Tensor::new(vec![2, 3], vec![0.0; 6]).is_ok());
        assert!(Tensor::new(vec![2, 3], vec![0.0; 5]).is_err());
        assert!(Tensor::new(vec![usize::MAX, 3], vec![]).is_err());
    }

    #[test]
    fn repeat_batch_stacks_rows() {
        let t = Tensor::new(vec![1, 2], vec![1.0, 2.0]).unwrap();
        let r = t.repeat_batch(3);
        assert_eq!(r.shape, vec![3, 2]);
        assert_eq!(r.data, vec![1.0, 2.0, 1.0, 2.0, 1.0, 2.0]);
        assert_eq!(r.batch(), 3);
        assert_eq!(Tensor::zeros(vec![2, 0, 4]).data.len(), 0);
        assert_eq!(t.with_batch_axis().shape, vec![1, 1, 2]);
    }

    #[test]
    fn stack_and_gather_move_whole_rows() {
        let a = Tensor::new(vec![1, 2], vec![1.0, 2.0]).unwrap();
        let b = Tensor::new(vec![2, 2], vec![3.0, 4.0, 5.0, 6.0]).unwrap();
        let s = Tensor::stack(&[&a, &b]).unwrap();
        assert_eq!(s.shape, vec![3, 2]);
        assert_eq!(s.data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert!(Tensor::stack(&[&a, &Tensor::zeros(vec![1, 3])]).is_err());
        assert!(Tensor::stack(&[]).is_err());
        let g = s.gather_rows(&[2, 0, 0]).unwrap();
        assert_eq!(g.shape, vec![3, 2]);
        assert_eq!(g.data, vec![5.0, 6.0, 1.0, 2.0, 1.0, 2.0]);
        assert_eq!(a.gather_rows(&[0, 0, 0]).unwrap(), a.repeat_batch(3));
        assert!(s.gather_rows(&[3]).is_err());
    }

    #[test]
    fn differences_are_measured_nan_aware() {
        let a = Tensor::new(vec![2], vec![1.0, -2.0]).unwrap();
        let b = Tensor::new(vec![2], vec![1.5, -2.0]).unwrap();
        assert_eq!(a.max_abs_diff(&b), 0.5);
        assert_eq!(a.max_abs(), 2.0);
        assert_eq!(a.max_abs_diff(&Tensor::zeros(vec![1, 2])), f64::INFINITY);
        let n = Tensor::new(vec![2], vec![f32::NAN, -2.0]).unwrap();
        assert_eq!(a.max_abs_diff(&n), f64::INFINITY);
    }
}
