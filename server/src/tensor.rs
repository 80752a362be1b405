//! A plain f32 tensor: the currency between request decoding, feature building and the runtimes.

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
}
