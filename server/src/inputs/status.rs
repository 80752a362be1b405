//! The ego status as the encoder takes it.

use tisa_core::status::StatusVector;
use tisa_runtime::Tensor;

/// Status [1, 8] (the graph applies `status_scale` itself).
pub fn status_tensor(status: &StatusVector) -> Tensor {
    Tensor {
        shape: vec![1, tisa_core::STATUS_DIM],
        data: status.to_array().to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_core::status::Command;

    #[test]
    fn status_layout() {
        let s = StatusVector {
            command: Command::Right,
            velocity: [3.0, 0.0],
            acceleration: [0.5, 0.0],
        };
        let t = status_tensor(&s);
        assert_eq!(t.shape, vec![1, 8]);
        assert_eq!(t.data, vec![0.0, 0.0, 1.0, 0.0, 3.0, 0.0, 0.5, 0.0]);
    }
}
