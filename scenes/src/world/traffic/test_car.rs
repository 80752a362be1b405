//! The car most traffic tests start from.

use super::driver::Idm;
use super::vehicle::Vehicle;
use crate::geometry::Path;
use crate::scene::AgentClass;

/// A car on a straight 1 km road along +x, at arc length `s` and speed `v`, wanting
/// `speed_factor` of the 15 m/s limit.
pub(super) fn car(id: u32, s: f64, v: f64, speed_factor: f64) -> Vehicle {
    let path = Path::new(&[[0.0, 0.0], [1000.0, 0.0]]);
    let idm = Idm {
        speed_factor,
        ..Idm::default()
    };
    Vehicle::on_path(
        id,
        AgentClass::Vehicle,
        (4.5, 1.9, 1.5),
        path,
        &[15.0, 15.0],
        vec![],
        s,
        v,
        idm,
    )
}
