//! The wire encodings of a request's binary fields: base64 bytes and base64 little-endian f32
//! (tensors, LiDAR sweeps), decoded with their checks (each failure a 422 naming the field), and
//! encoded for the clients.

use super::error::ApiError;
use base64::Engine;
use serde_json::Value;
use tisa_core::bev::LidarPoint;

/// Standard base64 (with padding) → bytes; `max_bytes` bounds the decoded size.
pub fn base64_bytes(s: &str, field: &str, max_bytes: usize) -> Result<Vec<u8>, ApiError> {
    if s.len() / 4 * 3 > max_bytes + 3 {
        return Err(ApiError::invalid(
            field,
            format!("decodes to more than {max_bytes} bytes"),
        ));
    }
    base64::engine::general_purpose::STANDARD
        .decode(s)
        .map_err(|e| ApiError::invalid(field, format!("is not standard base64: {e}")))
}

/// Base64 of little-endian f32 → exactly `count` finite values.
pub fn base64_f32(s: &str, field: &str, count: usize) -> Result<Vec<f32>, ApiError> {
    let bytes = base64_bytes(s, field, count.saturating_mul(4))?;
    if bytes.len() != count * 4 {
        return Err(ApiError::invalid(
            field,
            format!(
                "must hold {count} f32 values ({} bytes), got {} bytes",
                count * 4,
                bytes.len()
            ),
        ));
    }
    let values: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    if let Some(i) = values.iter().position(|x| !x.is_finite()) {
        return Err(ApiError::invalid(field, format!("value {i} is not finite")));
    }
    Ok(values)
}

/// Bytes of little-endian f32, base64: the inverse of [`base64_f32`], for clients and tests.
pub fn encode_f32(values: &[f32]) -> String {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

/// A sweep as a request carries it (`sensors.lidar`, `sensors.past_lidar`): `{shape: [N, 4],
/// points}`, x, y, z and intensity as [`encode_f32`], for clients and tests.
pub fn encode_points(points: &[LidarPoint]) -> Value {
    let flat: Vec<f32> = points.iter().flat_map(|p| [p.x, p.y, p.z, p.intensity]).collect();
    serde_json::json!({"shape": [points.len(), 4], "points": encode_f32(&flat)})
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_round_trip_and_checks() {
        let vals = [1.0f32, -2.5, 3.25];
        let enc = encode_f32(&vals);
        assert_eq!(base64_f32(&enc, "d", 3).unwrap(), vals);
        assert!(base64_f32(&enc, "d", 4).unwrap_err().message.contains("16 bytes"));
        assert!(base64_f32("!!!", "d", 1).unwrap_err().message.contains("base64"));
        let nan = encode_f32(&[f32::NAN]);
        assert!(base64_f32(&nan, "d", 1).unwrap_err().message.contains("not finite"));
        let big = encode_f32(&[0.0; 100]);
        assert!(base64_bytes(&big, "d", 16).unwrap_err().message.contains("more than"));
    }
}
