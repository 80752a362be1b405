//! Reading fields out of a JSON request, each failure a 422 that names the field's path, and
//! the wire encodings of f32 arrays and sweeps for the clients.

use super::error::ApiError;
use base64::Engine;
use serde_json::{Map, Value};
use tisa_core::bev::LidarPoint;

pub type Obj = Map<String, Value>;

/// The dotted path of `key` under `parent` (`""` is the top level).
pub fn path(parent: &str, key: &str) -> String {
    if parent.is_empty() {
        key.to_string()
    } else {
        format!("{parent}.{key}")
    }
}

pub fn object<'v>(v: &'v Value, field: &str) -> Result<&'v Obj, ApiError> {
    v.as_object()
        .ok_or_else(|| ApiError::invalid(field, format!("must be an object, got {}", kind(v))))
}

/// Refuses keys outside `allowed`, naming the first unknown one.
pub fn only_keys(o: &Obj, allowed: &[&str], field: &str) -> Result<(), ApiError> {
    for k in o.keys() {
        if !allowed.contains(&k.as_str()) {
            return Err(ApiError::invalid(
                path(field, k),
                format!("unknown field; expected one of: {}", allowed.join(", ")),
            ));
        }
    }
    Ok(())
}

pub fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// An integer in `min..=max`.
pub fn uint(v: &Value, field: &str, min: u64, max: u64) -> Result<u64, ApiError> {
    let n = v
        .as_u64()
        .ok_or_else(|| ApiError::invalid(field, format!("must be a non-negative integer, got {}", describe(v))))?;
    if n < min || n > max {
        return Err(ApiError::invalid(field, format!("must be in {min}..={max}, got {n}")));
    }
    Ok(n)
}

/// A finite number in `[min, max]`.
pub fn number(v: &Value, field: &str, min: f64, max: f64) -> Result<f64, ApiError> {
    let x = v
        .as_f64()
        .ok_or_else(|| ApiError::invalid(field, format!("must be a number, got {}", describe(v))))?;
    if !x.is_finite() || x < min || x > max {
        return Err(ApiError::invalid(field, format!("must be in [{min}, {max}], got {x}")));
    }
    Ok(x)
}

/// Exactly `N` finite numbers, each within ±`bound`.
pub fn numbers<const N: usize>(v: &Value, field: &str, bound: f64) -> Result<[f64; N], ApiError> {
    let a = v
        .as_array()
        .filter(|a| a.len() == N)
        .ok_or_else(|| ApiError::invalid(field, format!("must be an array of {N} numbers")))?;
    let mut out = [0.0; N];
    for (i, x) in a.iter().enumerate() {
        out[i] = number(x, field, -bound, bound)?;
    }
    Ok(out)
}

pub fn string<'v>(v: &'v Value, field: &str) -> Result<&'v str, ApiError> {
    v.as_str()
        .ok_or_else(|| ApiError::invalid(field, format!("must be a string, got {}", kind(v))))
}

/// A shape: a non-empty array of positive integers, each at most `max_dim`.
pub fn shape(v: &Value, field: &str, max_dim: u64) -> Result<Vec<usize>, ApiError> {
    let a = v
        .as_array()
        .filter(|a| !a.is_empty() && a.len() <= 8)
        .ok_or_else(|| ApiError::invalid(field, "must be an array of 1 to 8 integers"))?;
    a.iter()
        .map(|d| uint(d, field, 1, max_dim).map(|d| d as usize))
        .collect()
}

/// Standard base64 (with padding) → bytes; `max_bytes` bounds the decoded size.
pub fn base64_bytes(v: &Value, field: &str, max_bytes: usize) -> Result<Vec<u8>, ApiError> {
    let s = string(v, field)?;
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
pub fn base64_f32(v: &Value, field: &str, count: usize) -> Result<Vec<f32>, ApiError> {
    let bytes = base64_bytes(v, field, count.saturating_mul(4))?;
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

fn describe(v: &Value) -> String {
    match v {
        Value::Number(n) => n.to_string(),
        other => kind(other).to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn numbers_and_ranges() {
        assert_eq!(uint(&json!(3), "samples", 1, 8), Ok(3));
        assert_eq!(uint(&json!(0), "samples", 1, 8).unwrap_err().field, "samples");
        assert!(uint(&json!(-1), "seed", 0, u64::MAX).is_err());
        assert!(uint(&json!(1.5), "seed", 0, u64::MAX).is_err());
        assert!(uint(&json!("3"), "seed", 0, u64::MAX).is_err());
        assert_eq!(number(&json!(0.5), "t", 0.0, 1.0), Ok(0.5));
        assert!(number(&json!(2), "t", 0.0, 1.0).is_err());
        assert_eq!(numbers::<2>(&json!([1, -2.5]), "v", 10.0), Ok([1.0, -2.5]));
        assert!(numbers::<2>(&json!([1]), "v", 10.0).is_err());
        assert!(numbers::<2>(&json!([1, 11]), "v", 10.0).is_err());
        assert!(numbers::<2>(&json!([1, "x"]), "v", 10.0).is_err());
    }

    #[test]
    fn base64_round_trip_and_checks() {
        let vals = [1.0f32, -2.5, 3.25];
        let enc = encode_f32(&vals);
        assert_eq!(base64_f32(&json!(enc), "d", 3).unwrap(), vals);
        assert!(base64_f32(&json!(enc), "d", 4)
            .unwrap_err()
            .message
            .contains("16 bytes"));
        assert!(base64_f32(&json!("!!!"), "d", 1)
            .unwrap_err()
            .message
            .contains("base64"));
        let nan = encode_f32(&[f32::NAN]);
        assert!(base64_f32(&json!(nan), "d", 1)
            .unwrap_err()
            .message
            .contains("not finite"));
        let big = encode_f32(&[0.0; 100]);
        assert!(base64_bytes(&json!(big), "d", 16)
            .unwrap_err()
            .message
            .contains("more than"));
    }

    #[test]
    fn keys_and_shapes() {
        let o = json!({"a": 1, "zz": 2});
        let e = only_keys(object(&o, "x").unwrap(), &["a"], "x").unwrap_err();
        assert_eq!(e.field, "x.zz");
        assert_eq!(path("", "seed"), "seed");
        assert_eq!(shape(&json!([2, 3]), "s", 10).unwrap(), vec![2, 3]);
        assert!(shape(&json!([]), "s", 10).is_err());
        assert!(shape(&json!([0, 3]), "s", 10).is_err());
        assert!(shape(&json!([2, 30]), "s", 10).is_err());
        assert_eq!(
            object(&json!([1]), "f").unwrap_err().message,
            "must be an object, got an array"
        );
    }
}
