//! What the server accepts, in one place: the physical bounds of every number a request carries
//! (speeds, accelerations, positions, headings, sizes, lane widths) and the counts that bound
//! what one request costs (samples, agents, lanes, polygons and their vertices, track states,
//! LiDAR points, image bytes). Every input kind is checked against these; a refusal names the
//! field, the value and the limit. The body limit follows from them (`body_bytes`).

use crate::inputs::InputError;

/// Bounds on what one request may carry and ask for.
#[derive(Debug, Clone, PartialEq)]
pub struct RequestLimits {
    pub max_samples: usize,
    pub max_temperature: f64,
    /// |velocity| of the ego and of every track state, and lanes' speed limits, m/s
    /// (252 km/h: above any road vehicle the model could meet).
    pub max_speed: f64,
    /// |acceleration| of the ego, m/s² (3 g).
    pub max_accel: f64,
    /// |x| and |y| of every position (world frame in a scene, ego frame for LiDAR points), m.
    /// f32 keeps them to a centimetre; the world's scenes stay within a few km of the origin.
    pub max_coordinate: f64,
    /// |heading| of every pose, radians (headings need not be wrapped, but must be angles).
    pub max_heading: f64,
    /// Length, width and height of agents and the ego's vehicle dimensions, m.
    pub max_object_size: f64,
    pub max_lane_width: f64,
    /// Agents of a scene.
    pub max_agents: usize,
    /// Lanes of a scene's map (and lane ids of its route).
    pub max_lanes: usize,
    /// Drivable areas, crosswalks and intersections of a scene's map, together.
    pub max_polygons: usize,
    /// Points of all lane centrelines and polygons of a scene's map, together.
    pub max_vertices: usize,
    /// States of one track's history or future (the world stores 15 and 50).
    pub max_track_states: usize,
    /// Points of one LiDAR sweep (a 128-beam sensor gives about 350,000 at 10 Hz).
    pub max_points: usize,
    /// A camera image, encoded.
    pub max_image_bytes: usize,
}

impl Default for RequestLimits {
    fn default() -> Self {
        RequestLimits {
            max_samples: 256,
            max_temperature: 100.0,
            max_speed: 70.0,
            max_accel: 30.0,
            max_coordinate: 100_000.0,
            max_heading: 1000.0,
            max_object_size: 50.0,
            max_lane_width: 20.0,
            max_agents: 256,
            max_lanes: 1024,
            max_polygons: 1024,
            max_vertices: 50_000,
            max_track_states: 100,
            max_points: 500_000,
            max_image_bytes: 8 << 20,
        }
    }
}

/// Room in a body for everything but the sweeps and the image: the JSON around them, the ego,
/// and a scene beside them for a scored selection.
const BODY_SLACK_BYTES: usize = 8 << 20;

/// Base64 of `bytes` bytes.
fn base64_len(bytes: usize) -> usize {
    bytes.div_ceil(3) * 4
}

impl RequestLimits {
    /// The largest body a legitimate request needs: a `sensors` request with both sweeps at
    /// `max_points` (x, y, z, intensity as f32, base64), a camera image of `max_image_bytes`
    /// (base64), and [`BODY_SLACK_BYTES`] for the rest.
    pub fn body_bytes(&self) -> usize {
        2 * base64_len(self.max_points * 16) + base64_len(self.max_image_bytes) + BODY_SLACK_BYTES
    }

    /// A velocity whose norm is within `max_speed`.
    pub fn velocity(&self, field: &str, v: [f64; 2]) -> Result<(), InputError> {
        within(
            field,
            "|velocity|",
            v[0].hypot(v[1]),
            self.max_speed,
            "max_speed",
            "m/s",
        )
    }

    /// A speed (a lane's limit) in (0, `max_speed`].
    pub fn speed(&self, field: &str, v: f64) -> Result<(), InputError> {
        positive_within(field, v, self.max_speed, "max_speed", "m/s")
    }

    pub fn acceleration(&self, field: &str, a: [f64; 2]) -> Result<(), InputError> {
        within(
            field,
            "|acceleration|",
            a[0].hypot(a[1]),
            self.max_accel,
            "max_accel",
            "m/s²",
        )
    }

    /// A position whose |x| and |y| are within `max_coordinate`.
    pub fn position(&self, field: &str, x: f64, y: f64) -> Result<(), InputError> {
        self.coordinate(field, "|x|", x)?;
        self.coordinate(field, "|y|", y)
    }

    /// One coordinate (`what`: `|x|`, `|y|`, `|z|`) within `max_coordinate`.
    pub fn coordinate(&self, field: &str, what: &str, v: f64) -> Result<(), InputError> {
        within(field, what, v.abs(), self.max_coordinate, "max_coordinate", "m")
    }

    pub fn heading(&self, field: &str, h: f64) -> Result<(), InputError> {
        within(field, "|heading|", h.abs(), self.max_heading, "max_heading", "rad")
    }

    /// A dimension of an object in (0, `max_object_size`].
    pub fn size(&self, field: &str, v: f64) -> Result<(), InputError> {
        positive_within(field, v, self.max_object_size, "max_object_size", "m")
    }

    pub fn lane_width(&self, field: &str, w: f64) -> Result<(), InputError> {
        positive_within(field, w, self.max_lane_width, "max_lane_width", "m")
    }

    /// `n` things of a kind at most `limit`, the limit called `name`.
    pub fn count(field: &str, n: usize, limit: usize, name: &str) -> Result<(), InputError> {
        if n > limit {
            return Err(InputError::invalid(
                field,
                format!("{n} is more than the limit {name} = {limit}"),
            ));
        }
        Ok(())
    }
}

/// `what` (a magnitude, ≥ 0 or NaN) at most `limit`.
fn within(field: &str, what: &str, value: f64, limit: f64, name: &str, unit: &str) -> Result<(), InputError> {
    // Written so that NaN fails too.
    if value <= limit {
        Ok(())
    } else {
        Err(InputError::invalid(
            field,
            format!("{what} is {value} {unit}, above the limit {name} = {limit} {unit}"),
        ))
    }
}

fn positive_within(field: &str, value: f64, limit: f64, name: &str, unit: &str) -> Result<(), InputError> {
    if value > 0.0 && value <= limit {
        Ok(())
    } else {
        Err(InputError::invalid(
            field,
            format!("is {value} {unit}, must be in (0, {limit}] {unit} (the limit {name})"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusals_name_the_limit() {
        let l = RequestLimits::default();
        assert!(l.velocity("ego.velocity", [69.0, 5.0]).is_ok());
        let e = l.velocity("scene.ego.velocity", [1000.0, 0.0]).unwrap_err();
        assert_eq!(e.field(), Some("scene.ego.velocity"));
        assert!(e.to_string().contains("max_speed = 70"), "{e}");
        assert!(l.velocity("v", [f64::NAN, 0.0]).is_err());
        assert!(l.velocity("v", [1e39, 0.0]).is_err());
        assert!(l
            .acceleration("a", [0.0, -31.0])
            .unwrap_err()
            .to_string()
            .contains("max_accel"));
        assert!(l.position("p", 99_999.0, -99_999.0).is_ok());
        assert!(l
            .position("p", 0.0, 3e38)
            .unwrap_err()
            .to_string()
            .contains("max_coordinate"));
        assert!(l.heading("h", -7.0).is_ok());
        assert!(l.heading("h", 1e300).is_err());
        for bad in [0.0, -1.0, 51.0, f64::INFINITY, f64::NAN] {
            assert!(l.size("agents[0].length", bad).is_err(), "{bad}");
        }
        assert!(l.lane_width("w", 3.5).is_ok());
        assert!(l.speed("speed_limit", 0.0).is_err());
        let e = RequestLimits::count("scene.agents", 300, 256, "max_agents").unwrap_err();
        assert!(
            e.to_string().contains("300 is more than the limit max_agents = 256"),
            "{e}"
        );
    }

    #[test]
    fn the_body_limit_holds_the_largest_sensors_request() {
        let l = RequestLimits::default();
        let sweeps = 2 * (l.max_points * 16).div_ceil(3) * 4;
        assert!(l.body_bytes() > sweeps + l.max_image_bytes * 4 / 3);
        assert!(l.body_bytes() < 48 << 20, "{}", l.body_bytes());
    }
}
