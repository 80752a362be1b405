//! The ONNX opset a graph is written for, and the rule by which an operator refuses an opset it
//! cannot honour.
//!
//! Every operator emitter asks [`Opset::require`] for the version its signature needs; an opset
//! outside what this exporter knows is refused up front by [`Opset::new`].

use super::error::BuildError;

/// The lowest opset the exporter writes: `Range` (the causal mask) appeared in opset 11.
pub const MIN_OPSET: i64 = 11;
/// The highest opset whose operator signatures this exporter has been checked against.
pub const MAX_OPSET: i64 = 21;
/// The default: LayerNormalization is a native operator from 17 on.
pub const DEFAULT_OPSET: i64 = 17;

/// An opset of the default (`ai.onnx`) domain that this exporter can write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Opset(i64);

impl Opset {
    /// Accepts `version` when it lies in [`MIN_OPSET`]..=[`MAX_OPSET`].
    pub fn new(version: i64) -> Result<Opset, BuildError> {
        if version < MIN_OPSET {
            // Name the operator that rules it out, as a user would need to know.
            return Err(BuildError::OpsetTooLow {
                op: "Range".into(),
                needed: MIN_OPSET,
                opset: version,
                context: "the causal self-attention mask is built with Range".into(),
            });
        }
        if version > MAX_OPSET {
            return Err(BuildError::OpsetUnknown {
                opset: version,
                min: MIN_OPSET,
                max: MAX_OPSET,
            });
        }
        Ok(Opset(version))
    }

    pub fn version(self) -> i64 {
        self.0
    }

    /// The ONNX IR version that goes with this opset (the one the ONNX release that introduced
    /// the opset wrote), so that `onnx.checker` accepts the pair.
    pub fn ir_version(self) -> i64 {
        match self.0 {
            ..=14 => 7,
            15..=18 => 8,
            19..=20 => 9,
            _ => 10,
        }
    }

    /// Fails, naming `op`, unless this opset is at least `needed`.
    pub fn require(self, op: &str, needed: i64) -> Result<(), BuildError> {
        if self.0 < needed {
            return Err(BuildError::OpsetTooLow {
                op: op.into(),
                needed,
                opset: self.0,
                context: String::new(),
            });
        }
        Ok(())
    }

    /// Whether `LayerNormalization` exists as an operator (opset 17).
    pub fn has_layer_normalization(self) -> bool {
        self.0 >= 17
    }

    /// Whether `Unsqueeze`/`Squeeze`/`ReduceSum` take their axes as an input (opset 13) rather
    /// than as an attribute.
    pub fn axes_as_input(self) -> bool {
        self.0 >= 13
    }

    /// Whether `ReduceMean` takes its axes as an input (opset 18) rather than as an attribute.
    pub fn reduce_axes_as_input(self) -> bool {
        self.0 >= 18
    }
}

impl Default for Opset {
    fn default() -> Self {
        Opset(DEFAULT_OPSET)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_of_opsets() {
        assert!(Opset::new(17).is_ok());
        assert!(Opset::new(13).is_ok());
        let low = Opset::new(10).unwrap_err().to_string();
        assert!(low.contains("Range") && low.contains("10"), "{low}");
        let high = Opset::new(30).unwrap_err().to_string();
        assert!(high.contains("30"), "{high}");
    }

    #[test]
    fn require_names_the_operator() {
        let e = Opset::new(14)
            .unwrap()
            .require("LayerNormalization", 17)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("LayerNormalization") && e.contains("17") && e.contains("14"),
            "{e}"
        );
    }

    #[test]
    fn ir_versions_follow_the_onnx_releases() {
        assert_eq!(Opset::new(13).unwrap().ir_version(), 7);
        assert_eq!(Opset::new(17).unwrap().ir_version(), 8);
        assert_eq!(Opset::new(21).unwrap().ir_version(), 10);
    }
}
