//! burn tensors to and from the host tensors of `tisa-runtime` (row-major f32 with a shape), the
//! currency of the plan loop and of the parity check.

use burn::tensor::{Device, Tensor, TensorData};
use tisa_runtime::{RuntimeError, Tensor as HostTensor};

/// Failures of the burn runtime are named after it.
pub(crate) fn burn_error(e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::new("burn", e)
}

/// A host tensor of rank `D` on `device`.
pub fn to_burn<const D: usize>(t: &HostTensor, device: &Device) -> Result<Tensor<D>, RuntimeError> {
    let shape: [usize; D] = t
        .shape
        .clone()
        .try_into()
        .map_err(|s| burn_error(format!("expected a rank-{D} tensor, got shape {s:?}")))?;
    Ok(Tensor::from_data(TensorData::new(t.data.clone(), shape), device))
}

/// The tensor's values on the host.
pub fn to_host<const D: usize>(t: Tensor<D>) -> Result<HostTensor, RuntimeError> {
    let shape = t.dims().to_vec();
    let data = t
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| burn_error(format!("{e:?}")))?;
    HostTensor::new(shape, data).map_err(burn_error)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_and_shapes_survive_the_round_trip() {
        let device = Device::flex();
        let host = HostTensor::new(vec![2, 3], vec![1.0, -2.0, 3.5, 0.0, 5.0, -6.25]).unwrap();
        let t = to_burn::<2>(&host, &device).unwrap();
        assert_eq!(t.dims(), [2, 3]);
        assert_eq!(to_host(t).unwrap(), host);
        let e = to_burn::<3>(&host, &device).unwrap_err();
        assert!(
            e.to_string().contains("rank-3") && e.to_string().contains("[2, 3]"),
            "{e}"
        );
    }
}
