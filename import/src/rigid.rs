//! Rigid 3-D transforms as Argoverse 2 stores them (unit quaternion qw, qx, qy, qz and a
//! translation), and their shadow on the ground plane: the planar pose the scenes use.

use tisa_core::Pose2;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid3 {
    /// Row-major rotation matrix.
    pub rotation: [[f64; 3]; 3],
    pub translation: [f64; 3],
}

/// How far from 1 a stored quaternion's norm may be: AV2 writes unit quaternions in f64, so a
/// larger error means damaged data rather than rounding.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

impl Rigid3 {
    /// From a quaternion (w, x, y, z) and a translation; the quaternion must be of unit norm.
    pub fn from_quaternion(q: [f64; 4], translation: [f64; 3]) -> Result<Rigid3, String> {
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(n.is_finite() && (n - 1.0).abs() <= QUATERNION_NORM_TOLERANCE)
            || translation.iter().any(|v| !v.is_finite())
        {
            return Err(format!(
                "not a rigid transform: quaternion {q:?} (norm {n}), translation {translation:?}"
            ));
        }
        let [w, x, y, z] = q.map(|v| v / n);
        let rotation = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        Ok(Rigid3 { rotation, translation })
    }

    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        [0, 1, 2].map(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + self.translation[i])
    }

    /// `self ∘ other`: `other` given in the frame of `self`, the result in `self`'s parent.
    pub fn compose(&self, other: &Rigid3) -> Rigid3 {
        let (a, b) = (&self.rotation, &other.rotation);
        let rotation = [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()));
        Rigid3 {
            rotation,
            translation: self.apply(other.translation),
        }
    }

    /// The heading of the frame's x axis projected onto the ground plane.
    pub fn yaw(&self) -> f64 {
        self.rotation[1][0].atan2(self.rotation[0][0])
    }

    /// The planar pose: the origin's (x, y) and the yaw.
    pub fn ground_pose(&self) -> Pose2 {
        Pose2::new(self.translation[0], self.translation[1], self.yaw())
    }

    /// Between `self` (u = 0) and `other` (u = 1): translation linear, rotation by the
    /// normalised linear blend of the two matrices' quaternions, which for the few degrees
    /// between neighbouring poses is a rotation within rounding.
    pub fn lerp(&self, other: &Rigid3, u: f64) -> Rigid3 {
        let (qa, qb) = (self.quaternion(), other.quaternion());
        let sign = if qa.iter().zip(&qb).map(|(a, b)| a * b).sum::<f64>() < 0.0 {
            -1.0
        } else {
            1.0
        };
        let q: [f64; 4] = [0, 1, 2, 3].map(|i| (1.0 - u) * qa[i] + u * sign * qb[i]);
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let t = [0, 1, 2].map(|i| (1.0 - u) * self.translation[i] + u * other.translation[i]);
        Rigid3::from_quaternion(q.map(|v| v / n), t).unwrap_or(*self)
    }

    /// The unit quaternion (w, x, y, z) of the rotation.
    pub fn quaternion(&self) -> [f64; 4] {
        let r = &self.rotation;
        let trace = r[0][0] + r[1][1] + r[2][2];
        // Shepperd's method: divide by the largest of the four candidate components.
        if trace > 0.0 {
            let s = 2.0 * (trace + 1.0).sqrt();
            [
                0.25 * s,
                (r[2][1] - r[1][2]) / s,
                (r[0][2] - r[2][0]) / s,
                (r[1][0] - r[0][1]) / s,
            ]
        } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
            let s = 2.0 * (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt();
            [
                (r[2][1] - r[1][2]) / s,
                0.25 * s,
                (r[0][1] + r[1][0]) / s,
                (r[0][2] + r[2][0]) / s,
            ]
        } else if r[1][1] > r[2][2] {
            let s = 2.0 * (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt();
            [
                (r[0][2] - r[2][0]) / s,
                (r[0][1] + r[1][0]) / s,
                0.25 * s,
                (r[1][2] + r[2][1]) / s,
            ]
        } else {
            let s = 2.0 * (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt();
            [
                (r[1][0] - r[0][1]) / s,
                (r[0][2] + r[2][0]) / s,
                (r[1][2] + r[2][1]) / s,
                0.25 * s,
            ]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn yaw_quaternion(yaw: f64) -> [f64; 4] {
        [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
    }

    #[test]
    fn yaw_rotation_maps_x_to_y_and_composes() {
        let a = Rigid3::from_quaternion(yaw_quaternion(FRAC_PI_2), [10.0, 0.0, 1.0]).unwrap();
        let p = a.apply([1.0, 0.0, 0.0]);
        assert!((p[0] - 10.0).abs() < 1e-12 && (p[1] - 1.0).abs() < 1e-12 && (p[2] - 1.0).abs() < 1e-12);
        assert!((a.yaw() - FRAC_PI_2).abs() < 1e-12);
        let b = Rigid3::from_quaternion(yaw_quaternion(FRAC_PI_2), [2.0, 0.0, 0.0]).unwrap();
        let c = a.compose(&b);
        assert!((c.translation[0] - 10.0).abs() < 1e-12 && (c.translation[1] - 2.0).abs() < 1e-12);
        assert!((c.yaw().abs() - std::f64::consts::PI).abs() < 1e-12);
        let q = c.quaternion();
        let back = Rigid3::from_quaternion(q, c.translation).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                assert!((back.rotation[i][j] - c.rotation[i][j]).abs() < 1e-12);
            }
        }
        let half = a.lerp(
            &Rigid3::from_quaternion(yaw_quaternion(FRAC_PI_2 + 0.2), [12.0, 0.0, 1.0]).unwrap(),
            0.5,
        );
        assert!((half.yaw() - (FRAC_PI_2 + 0.1)).abs() < 1e-4 && (half.translation[0] - 11.0).abs() < 1e-12);
    }

    #[test]
    fn a_damaged_quaternion_is_refused() {
        let e = Rigid3::from_quaternion([1.0, 0.0, 0.0, 0.3], [0.0; 3]).unwrap_err();
        assert!(e.contains("not a rigid transform"), "{e}");
        assert!(Rigid3::from_quaternion([f64::NAN, 0.0, 0.0, 0.0], [0.0; 3]).is_err());
    }
}
