//! The ego vehicle's dimensions and its footprint.

use crate::se2::Pose2;
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// Vehicle geometry relative to the rear axle (NAVSIM's Pacifica parameters by default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Rear axle to front axle, m.
    pub wheelbase: f64,
    /// Across the body, m.
    pub width: f64,
    /// Rear axle to the front bumper, m.
    pub front_length: f64,
    /// Rear axle to the rear bumper, m (0: the bumper at the axle).
    pub rear_length: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            wheelbase: 3.089,
            width: 2.297,
            front_length: 4.049,
            rear_length: 1.127,
        }
    }
}

impl VehicleParams {
    pub fn length(&self) -> f64 {
        self.front_length + self.rear_length
    }

    /// Footprint corners in the parent frame, for a rear-axle pose, counter-clockwise starting
    /// at the front left: front-left, rear-left, rear-right, front-right.
    pub fn corners(&self, rear_axle: &Pose2) -> [Point2<f64>; 4] {
        let hw = self.width / 2.0;
        [
            Point2::new(self.front_length, hw),
            Point2::new(-self.rear_length, hw),
            Point2::new(-self.rear_length, -hw),
            Point2::new(self.front_length, -hw),
        ]
        .map(|p| rear_axle.transform_point(p))
    }

    /// The centre of the footprint box, as a pose in the parent frame.
    pub fn center(&self, rear_axle: &Pose2) -> Pose2 {
        let offset = (self.front_length - self.rear_length) / 2.0;
        rear_axle.compose(&Pose2::new(offset, 0.0, 0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_of_identity_pose() {
        let v = VehicleParams::default();
        let c = v.corners(&Pose2::default());
        assert_eq!(c[0], Point2::new(4.049, 1.1485));
        assert_eq!(c[2], Point2::new(-1.127, -1.1485));
        assert!((v.length() - 5.176).abs() < 1e-12);
    }

    #[test]
    fn corners_rotate_with_heading() {
        let v = VehicleParams::default();
        let c = v.corners(&Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2));
        // Front-left corner: forward is +y, left is -x.
        assert!((c[0].x - (1.0 - 1.1485)).abs() < 1e-9);
        assert!((c[0].y - (2.0 + 4.049)).abs() < 1e-9);
    }
}
