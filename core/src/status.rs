//! The driving command and the status vector: command one-hot (4) + velocity (2) + acceleration (2).

use serde::{Deserialize, Serialize};

pub const STATUS_DIM: usize = 8;

/// The NAVSIM driving command, in NAVSIM's one-hot order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "lowercase")]
pub enum Command {
    Left,
    #[default]
    Straight,
    Right,
    Unknown,
}

impl Command {
    pub const ALL: [Command; 4] = [Command::Left, Command::Straight, Command::Right, Command::Unknown];

    pub fn index(self) -> usize {
        match self {
            Command::Left => 0,
            Command::Straight => 1,
            Command::Right => 2,
            Command::Unknown => 3,
        }
    }

    pub fn from_index(i: usize) -> Option<Command> {
        Command::ALL.get(i).copied()
    }

    pub fn one_hot(self) -> [f32; 4] {
        let mut v = [0.0; 4];
        v[self.index()] = 1.0;
        v
    }

    pub fn name(self) -> &'static str {
        match self {
            Command::Left => "left",
            Command::Straight => "straight",
            Command::Right => "right",
            Command::Unknown => "unknown",
        }
    }
}

/// The ego status at t, in the ego frame: the model's `status` input.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct StatusVector {
    pub command: Command,
    /// (vx, vy) in m/s.
    pub velocity: [f64; 2],
    /// (ax, ay) in m/s².
    pub acceleration: [f64; 2],
}

impl StatusVector {
    pub fn to_array(&self) -> [f32; STATUS_DIM] {
        let c = self.command.one_hot();
        [
            c[0],
            c[1],
            c[2],
            c[3],
            self.velocity[0] as f32,
            self.velocity[1] as f32,
            self.acceleration[0] as f32,
            self.acceleration[1] as f32,
        ]
    }

    /// The speed that starts the kinematic rollout: the longitudinal velocity, never negative.
    pub fn speed(&self) -> f64 {
        self.velocity[0].max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout() {
        let s = StatusVector {
            command: Command::Right,
            velocity: [5.0, 0.5],
            acceleration: [-1.0, 0.25],
        };
        assert_eq!(s.to_array(), [0.0, 0.0, 1.0, 0.0, 5.0, 0.5, -1.0, 0.25]);
        for c in Command::ALL {
            assert_eq!(Command::from_index(c.index()), Some(c));
        }
        assert_eq!(serde_json::to_string(&Command::Left).unwrap(), "\"left\"");
    }
}
