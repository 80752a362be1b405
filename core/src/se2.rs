//! SE(2) poses and frame changes.

use nalgebra::{Isometry2, Point2, Vector2};
use serde::{Deserialize, Serialize};

/// A planar pose: position (x, y) in metres and heading in radians, counter-clockwise from +x.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Pose2 {
    /// m, along +x of the frame.
    pub x: f64,
    /// m, along +y of the frame (90° counter-clockwise from +x: left when x points forward).
    pub y: f64,
    /// rad, counter-clockwise from +x; need not be wrapped.
    pub heading: f64,
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a.rem_euclid(two_pi);
    if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

impl Pose2 {
    pub const fn new(x: f64, y: f64, heading: f64) -> Self {
        Self { x, y, heading }
    }

    pub fn isometry(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x, self.y), self.heading)
    }

    pub fn from_isometry(iso: &Isometry2<f64>) -> Self {
        Self::new(iso.translation.x, iso.translation.y, wrap_angle(iso.rotation.angle()))
    }

    /// `self ∘ other`: `other` is expressed in the frame of `self`; the result in `self`'s parent frame.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (s, c) = self.heading.sin_cos();
        Pose2::new(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            wrap_angle(self.heading + other.heading),
        )
    }

    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.heading.sin_cos();
        Pose2::new(
            -(c * self.x + s * self.y),
            s * self.x - c * self.y,
            wrap_angle(-self.heading),
        )
    }

    /// Expresses `other` (given in the same parent frame as `self`) in the frame of `self`.
    pub fn relative(&self, other: &Pose2) -> Pose2 {
        self.inverse().compose(other)
    }

    /// Maps a point given in this pose's frame into the parent frame.
    pub fn transform_point(&self, p: Point2<f64>) -> Point2<f64> {
        let (s, c) = self.heading.sin_cos();
        Point2::new(self.x + c * p.x - s * p.y, self.y + s * p.x + c * p.y)
    }

    /// Maps a point given in the parent frame into this pose's frame.
    pub fn inverse_transform_point(&self, p: Point2<f64>) -> Point2<f64> {
        let (s, c) = self.heading.sin_cos();
        let (dx, dy) = (p.x - self.x, p.y - self.y);
        Point2::new(c * dx + s * dy, -s * dx + c * dy)
    }

    pub fn position(&self) -> Point2<f64> {
        Point2::new(self.x, self.y)
    }

    pub fn distance(&self, other: &Pose2) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn frame_change_then_inverse_is_identity(
            x in -100.0..100.0f64, y in -100.0..100.0f64, h in -3.2..3.2f64,
            px in -50.0..50.0f64, py in -50.0..50.0f64, ph in -3.2..3.2f64,
        ) {
            let frame = Pose2::new(x, y, h);
            let p = Pose2::new(px, py, ph);
            let back = frame.compose(&frame.relative(&p));
            prop_assert!((back.x - p.x).abs() < 1e-9);
            prop_assert!((back.y - p.y).abs() < 1e-9);
            prop_assert!(wrap_angle(back.heading - p.heading).abs() < 1e-9);
            let q = frame.inverse_transform_point(frame.transform_point(Point2::new(px, py)));
            prop_assert!((q.x - px).abs() < 1e-9 && (q.y - py).abs() < 1e-9);
            let iso = Pose2::from_isometry(&frame.isometry());
            prop_assert!((iso.x - frame.x).abs() < 1e-12 && wrap_angle(iso.heading - frame.heading).abs() < 1e-12);
        }
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
    }
}
