//! The wire encodings of a request's binary fields: base64 bytes and base64 little-endian f32
//! (tensors, LiDAR sweeps), decoded with their checks (each failure a 422 naming the field), and
//! encoded for the clients.

use super::error::ApiError;
use base64::engine::{general_purpose, Simd};
use base64::Engine;
use serde_json::Value;
use std::sync::LazyLock;
use tisa_core::bev::LidarPoint;

/// Standard base64 with canonical padding, decoded with AVX2 or NEON where the CPU has it (found
/// once) and the scalar decoder elsewhere: a request's tensors are most of its bytes.
static STANDARD: LazyLock<Simd> = LazyLock::new(|| Simd::standard(general_purpose::PAD));

/// Refuses, before decoding it, base64 text that would decode to more than `max_bytes`.
fn check_decoded_size(s: &str, field: &str, max_bytes: usize) -> Result<(), ApiError> {
    if s.len() / 4 * 3 > max_bytes + 3 {
        return Err(ApiError::invalid(
            field,
            format!("decodes to more than {max_bytes} bytes"),
        ));
    }
    Ok(())
}

/// Standard base64 (with padding) → bytes; `max_bytes` bounds the decoded size.
pub fn base64_bytes(s: &str, field: &str, max_bytes: usize) -> Result<Vec<u8>, ApiError> {
    check_decoded_size(s, field, max_bytes)?;
    STANDARD
        .decode(s)
        .map_err(|e| ApiError::invalid(field, format!("is not standard base64: {e}")))
}

/// Base64 of little-endian f32 → exactly `count` values, each one `admits` (a value it refuses is
/// a 422 naming the field, worded by `refused` from its index and value), decoded straight into
/// the values' buffer: one pass over the text, one over the values. Never inlined, so that a
/// profile shows it as a function of its own (`scripts/profile-request` measures it).
#[inline(never)]
pub fn base64_f32_admitted(
    s: &str,
    field: &str,
    count: usize,
    admits: impl Fn(f32) -> bool,
    refused: impl Fn(usize, f32) -> String,
) -> Result<Vec<f32>, ApiError> {
    let want = count.saturating_mul(4);
    check_decoded_size(s, field, want)?;
    // Two values more than asked: the decoder wants room for its estimate of the length (up to
    // six bytes past what the check above lets through); the length check below refuses anything
    // but `count` values.
    let mut values = vec![0f32; count + 2];
    let got = STANDARD
        .decode_slice(s, bytemuck::cast_slice_mut::<f32, u8>(&mut values))
        .map_err(|e| ApiError::invalid(field, format!("is not standard base64: {e}")))?;
    if got != want {
        return Err(ApiError::invalid(
            field,
            format!("must hold {count} f32 values ({want} bytes), got {got} bytes"),
        ));
    }
    values.truncate(count);
    if cfg!(target_endian = "big") {
        for v in &mut values {
            *v = f32::from_bits(u32::from_le(v.to_bits()));
        }
    }
    if let Some(i) = first_failing(&values, admits) {
        return Err(ApiError::invalid(field, refused(i, values[i])));
    }
    Ok(values)
}

/// Base64 of little-endian f32 → exactly `count` finite values ([`base64_f32_admitted`]).
pub fn base64_f32(s: &str, field: &str, count: usize) -> Result<Vec<f32>, ApiError> {
    base64_f32_admitted(s, field, count, f32::is_finite, |i, _| {
        format!("value {i} is not finite")
    })
}

/// The index of the first value for which `ok` is false. Whole chunks are checked without a
/// branch per value (which the compiler vectorises; a tensor is checked on every request), and
/// only a failing chunk is searched value by value.
pub fn first_failing(values: &[f32], ok: impl Fn(f32) -> bool) -> Option<usize> {
    const CHUNK: usize = 64;
    values.chunks(CHUNK).enumerate().find_map(|(c, chunk)| {
        if chunk.iter().fold(true, |all, &x| all & ok(x)) {
            None
        } else {
            chunk.iter().position(|&x| !ok(x)).map(|i| c * CHUNK + i)
        }
    })
}

/// Bytes of little-endian f32, base64: the inverse of [`base64_f32`], for clients and tests.
pub fn encode_f32(values: &[f32]) -> String {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    STANDARD.encode(bytes)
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
        assert!(base64_f32(&enc, "d", 2)
            .unwrap_err()
            .message
            .contains("more than 8 bytes"));
        assert!(base64_f32(&encode_f32(&[1.0]), "d", 2)
            .unwrap_err()
            .message
            .contains("got 4 bytes"));
        // Every length the size check lets through, padded or not, into a buffer of `count`.
        for n in 0..12 {
            let e = base64::engine::general_purpose::STANDARD.encode(vec![7u8; n]);
            let r = base64_f32(&e, "d", 2);
            assert_eq!(r.is_ok(), n == 8, "{n} bytes: {r:?}");
        }
        assert!(base64_f32("!!!", "d", 1).unwrap_err().message.contains("base64"));
        let nan = encode_f32(&[f32::NAN]);
        assert!(base64_f32(&nan, "d", 1).unwrap_err().message.contains("not finite"));
        assert_eq!(first_failing(&[0.5; 200], f32::is_finite), None);
        for i in [0, 63, 64, 199] {
            let mut many = vec![0.5f32; 200];
            many[i] = f32::INFINITY;
            many[199] = f32::NAN;
            assert_eq!(first_failing(&many, f32::is_finite), Some(i), "the first of two");
            let e = base64_f32(&encode_f32(&many), "d", 200).unwrap_err();
            assert!(e.message.contains(&format!("value {i} is not finite")), "{e}");
        }
        // Long enough for the SIMD decoder's blocks: the scalar engine's text decodes the same,
        // and a bad symbol inside a block is refused.
        let long: Vec<f32> = (0..1000).map(|i| i as f32 * 0.37 - 50.0).collect();
        let bytes: Vec<u8> = long.iter().flat_map(|v| v.to_le_bytes()).collect();
        let text = base64::engine::general_purpose::STANDARD.encode(bytes);
        assert_eq!(text, encode_f32(&long));
        assert_eq!(base64_f32(&text, "d", 1000).unwrap(), long);
        for at in [0, 31, 500, text.len() - 3] {
            let mut bad = text.clone().into_bytes();
            bad[at] = b'*';
            let bad = String::from_utf8(bad).unwrap();
            assert!(
                base64_f32(&bad, "d", 1000).unwrap_err().message.contains("base64"),
                "{at}"
            );
        }
        let big = encode_f32(&[0.0; 100]);
        assert!(base64_bytes(&big, "d", 16).unwrap_err().message.contains("more than"));
    }
}
