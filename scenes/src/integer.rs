//! Integers in JSON as JSON Schema counts them: `3` and `3.0` alike. JSON has one number type
//! and JSON Schema's `integer` is any number without a fraction, so a document that says
//! `integer` promises that `3.0` is accepted; serde alone refuses it. Used with
//! `#[serde(deserialize_with = …)]` on the integer fields of the scene and of the server's
//! request. A fraction, a negative number or one out of the type's range is refused, naming
//! the value.

use serde::de::{self, Deserializer, Unexpected, Visitor};
use serde::Deserialize;
use std::marker::PhantomData;

/// An unsigned integer written as a JSON integer or as a float without a fraction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Integer<T>(pub T);

struct IntegerVisitor<T>(PhantomData<T>);

impl<T: TryFrom<u64>> Visitor<'_> for IntegerVisitor<T> {
    type Value = Integer<T>;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "an integer in 0..={}", max_of::<T>())
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<Self::Value, E> {
        T::try_from(v)
            .map(Integer)
            .map_err(|_| E::invalid_value(Unexpected::Unsigned(v), &self))
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<Self::Value, E> {
        u64::try_from(v)
            .map_err(|_| E::invalid_value(Unexpected::Signed(v), &self))
            .and_then(|v| self.visit_u64(v))
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Self::Value, E> {
        // Exactly integral and within u64 (2^64 itself is not).
        if v.fract() == 0.0 && (0.0..18_446_744_073_709_551_616.0).contains(&v) {
            T::try_from(v as u64)
                .map(Integer)
                .map_err(|_| E::invalid_value(Unexpected::Float(v), &self))
        } else {
            Err(E::invalid_type(Unexpected::Float(v), &self))
        }
    }
}

/// The largest value of `T`, for messages.
fn max_of<T: TryFrom<u64>>() -> u64 {
    // The largest u64 that converts: T is u8..=u64 here, so one of the powers of two minus one.
    [u64::MAX, u32::MAX as u64, u16::MAX as u64, u8::MAX as u64]
        .into_iter()
        .find(|&m| T::try_from(m).is_ok())
        .unwrap_or(0)
}

impl<'de, T: TryFrom<u64>> Deserialize<'de> for Integer<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(IntegerVisitor(PhantomData))
    }
}

/// For a `u32` / `u64` field.
pub fn one<'de, D: Deserializer<'de>, T: TryFrom<u64>>(d: D) -> Result<T, D::Error> {
    Integer::<T>::deserialize(d).map(|i| i.0)
}

/// For a `Vec<u32>` / `Vec<u64>` field.
pub fn many<'de, D: Deserializer<'de>, T: TryFrom<u64>>(d: D) -> Result<Vec<T>, D::Error> {
    Vec::<Integer<T>>::deserialize(d).map(|v| v.into_iter().map(|i| i.0).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse<T: TryFrom<u64>>(json: &str) -> Result<T, String> {
        let mut de = serde_json::Deserializer::from_str(json);
        one::<_, T>(&mut de).map_err(|e| e.to_string())
    }

    #[test]
    fn integral_floats_are_integers_and_nothing_else_is() {
        assert_eq!(parse::<u32>("3"), Ok(3));
        assert_eq!(parse::<u32>("3.0"), Ok(3));
        assert_eq!(parse::<u64>("1e3"), Ok(1000));
        assert_eq!(parse::<u64>("-0.0"), Ok(0));
        assert_eq!(parse::<u64>("18446744073709551615"), Ok(u64::MAX));
        for (json, why) in [
            ("3.5", "floating point `3.5`"),
            ("-1", "integer `-1`"),
            ("4294967296", "integer `4294967296`"),
            ("4294967296.0", "floating point `4294967296.0`"),
            ("1e300", "floating point"),
            ("\"3\"", "string \"3\""),
            ("null", "null"),
        ] {
            let e = parse::<u32>(json).expect_err(json);
            assert!(e.contains(why) && e.contains("0..=4294967295"), "{json}: {e}");
        }
        let mut de = serde_json::Deserializer::from_str("[1, 2.0, 3]");
        assert_eq!(many::<_, u32>(&mut de).map_err(|e| e.to_string()), Ok(vec![1, 2, 3]));
    }
}
