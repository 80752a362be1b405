//! Where an episode starts: the world's simulation at a scene's t, with every road user's
//! behaviour (IDM and MOBIL parameters, scripted cut-ins and stops, walks, what each driver
//! has not noticed yet) and what each did before, re-simulated from the generator's seed.

use super::error::ClosedLoopError;
use crate::generate::{world_at_t, GenConfig, WorldAtT};
use crate::geometry::Path;
use crate::scene::{Scene, TrackState};
use crate::shard::Dataset;
use crate::traffic::Simulation;
use tisa_core::Command;

/// The world at the start of an episode.
#[derive(Clone)]
pub struct EpisodeStart {
    /// The scene of the start: map, route, layout and tags; its id names the episode. For a
    /// generated start it is the stored scene, futures and all (the open-loop PDMS reads them).
    pub scene: Scene,
    /// The simulation at the start; the ego is `vehicles[0]`, on the route it drives.
    pub sim: Simulation,
    /// Each vehicle's states up to the start (the last is its state now), in `sim.vehicles`
    /// order: the ego's at its rear axle, the others' at their box centres.
    pub past: Vec<Vec<TrackState>>,
    /// The turn the ego's route takes, for the driving command (`generate::command_at`).
    pub route_command: Command,
    /// The route's centreline, along which progress is measured.
    pub route: Path,
}

impl EpisodeStart {
    /// The generated scene of `seed`, as `cfg` makes it, at its t.
    pub fn generated(seed: u64, cfg: &GenConfig) -> EpisodeStart {
        let WorldAtT {
            scene,
            sim,
            past,
            route_command,
        } = world_at_t(seed, cfg);
        let route = Path::new(&scene.route_centerline());
        EpisodeStart {
            scene,
            sim,
            past,
            route_command,
            route,
        }
    }

    /// Scene `index` of a dataset, re-simulated from its seed (the scene's id) with the
    /// dataset's world version; refused when the stored scene is not what that generates
    /// (imported scenes, or shards of another build).
    pub fn from_dataset(data: &Dataset, index: usize) -> Result<EpisodeStart, ClosedLoopError> {
        let stored = data.get(index)?;
        let not_generated = |reason: String| ClosedLoopError::NotResimulable {
            dir: data.dir().to_path_buf(),
            index,
            id: stored.id,
            reason,
        };
        let cfg = match data.world() {
            0 => return Err(not_generated("its shards do not record the world version".into())),
            w => GenConfig::for_version(w).map_err(not_generated)?,
        };
        let start = EpisodeStart::generated(stored.id, &cfg);
        if start.scene != stored {
            return Err(not_generated(format!(
                "world {} generates another scene from seed {}",
                cfg.world, stored.id
            )));
        }
        Ok(start)
    }

    /// A hand-built start: `sim`'s vehicles as they are now (no past), the ego `vehicles[0]`
    /// on the route of `scene`.
    pub fn new(scene: Scene, sim: Simulation, route_command: Command) -> Result<EpisodeStart, ClosedLoopError> {
        scene.validate()?;
        match sim.vehicles.first() {
            Some(v) if v.is_ego && v.drives() => {}
            _ => {
                return Err(ClosedLoopError::Setup(
                    "the simulation's first vehicle must be the ego (is_ego, and driving: not a walker, a standing or a replayed road user)".into(),
                ))
            }
        }
        let route = scene.route_centerline();
        if route.len() < 2 {
            return Err(ClosedLoopError::Setup(
                "the scene needs a route of at least one lane".into(),
            ));
        }
        let past = sim
            .vehicles
            .iter()
            .map(|v| vec![if v.is_ego { v.track_state() } else { v.center_state() }])
            .collect();
        Ok(EpisodeStart {
            route: Path::new(&route),
            scene,
            sim,
            past,
            route_command,
        })
    }
}
