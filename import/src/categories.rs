//! Argoverse 2 object categories → the scenes' agent classes.
//!
//! NAVSIM's classes are vehicles, pedestrians, bicycles and static objects. Motorcycles,
//! e-scooters and other wheeled riders move like cyclists and are cyclists here; cones,
//! bollards, barrels, signs and sign trailers are static objects (hitting one scores ½).

use tisa_scenes::AgentClass;

/// What an annotated object is in a scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The recording vehicle itself (`EGO_VEHICLE`, the forecasting track `AV`): not an agent.
    Ego,
    Agent(AgentClass),
}

/// A sensor-dataset annotation category (`AnnotationCategories`); `None` for one this
/// importer does not know.
pub fn sensor_category(name: &str) -> Option<Role> {
    use AgentClass::*;
    Some(match name {
        "EGO_VEHICLE" => Role::Ego,
        "REGULAR_VEHICLE" | "LARGE_VEHICLE" | "BUS" | "ARTICULATED_BUS" | "SCHOOL_BUS" | "BOX_TRUCK" | "TRUCK"
        | "TRUCK_CAB" | "VEHICULAR_TRAILER" | "RAILED_VEHICLE" => Role::Agent(Vehicle),
        "PEDESTRIAN" | "OFFICIAL_SIGNALER" | "STROLLER" | "WHEELCHAIR" | "DOG" | "ANIMAL" => Role::Agent(Pedestrian),
        "BICYCLE" | "BICYCLIST" | "MOTORCYCLE" | "MOTORCYCLIST" | "WHEELED_DEVICE" | "WHEELED_RIDER" => {
            Role::Agent(Cyclist)
        }
        "BOLLARD"
        | "CONSTRUCTION_BARREL"
        | "CONSTRUCTION_CONE"
        | "SIGN"
        | "STOP_SIGN"
        | "MOBILE_PEDESTRIAN_CROSSING_SIGN"
        | "MESSAGE_BOARD_TRAILER"
        | "TRAFFIC_LIGHT_TRAILER" => Role::Agent(StaticObject),
        _ => return None,
    })
}

/// A forecasting `object_type`, with the box (length, width, height) it gets: forecasting
/// tracks carry no sizes, so each type has the typical size of its sensor-dataset category.
pub fn forecasting_type(name: &str) -> Option<(AgentClass, [f64; 3])> {
    use AgentClass::*;
    Some(match name {
        "vehicle" => (Vehicle, [4.4, 1.9, 1.6]),
        "bus" => (Vehicle, [11.6, 2.9, 3.0]),
        "pedestrian" => (Pedestrian, [0.7, 0.7, 1.8]),
        "cyclist" | "motorcyclist" => (Cyclist, [1.8, 0.7, 1.7]),
        "riderless_bicycle" => (StaticObject, [1.7, 0.6, 1.2]),
        "static" | "background" | "construction" => (StaticObject, [1.0, 1.0, 1.0]),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_av2_category_has_a_role() {
        // The sensor dataset's categories (av2/datasets/sensor/constants.py) and the ego.
        for c in [
            "ANIMAL",
            "ARTICULATED_BUS",
            "BICYCLE",
            "BICYCLIST",
            "BOLLARD",
            "BOX_TRUCK",
            "BUS",
            "CONSTRUCTION_BARREL",
            "CONSTRUCTION_CONE",
            "DOG",
            "LARGE_VEHICLE",
            "MESSAGE_BOARD_TRAILER",
            "MOBILE_PEDESTRIAN_CROSSING_SIGN",
            "MOTORCYCLE",
            "MOTORCYCLIST",
            "OFFICIAL_SIGNALER",
            "PEDESTRIAN",
            "RAILED_VEHICLE",
            "REGULAR_VEHICLE",
            "SCHOOL_BUS",
            "SIGN",
            "STOP_SIGN",
            "STROLLER",
            "TRAFFIC_LIGHT_TRAILER",
            "TRUCK",
            "TRUCK_CAB",
            "VEHICULAR_TRAILER",
            "WHEELCHAIR",
            "WHEELED_DEVICE",
            "WHEELED_RIDER",
            "EGO_VEHICLE",
        ] {
            assert!(sensor_category(c).is_some(), "{c}");
        }
        assert_eq!(sensor_category("BOLLARD"), Some(Role::Agent(AgentClass::StaticObject)));
        assert_eq!(sensor_category("UFO"), None);
        for t in [
            "vehicle",
            "pedestrian",
            "motorcyclist",
            "cyclist",
            "bus",
            "static",
            "background",
            "construction",
            "riderless_bicycle",
        ] {
            assert!(forecasting_type(t).is_some(), "{t}");
        }
        assert_eq!(forecasting_type("unknown"), None);
    }
}
