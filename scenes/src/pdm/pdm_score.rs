//! The PDM score with its EP normaliser: PDM-Closed plans the scene (`pdm_closed`, with the
//! forecast the config names), and the scorer (`score`) takes that plan as its reference, as
//! NAVSIM passes PDM-Closed's proposals in. The scorer does not reach for PDM-Closed; this
//! composes them.

use crate::error::SceneError;
use crate::pdm_closed::plan;
use crate::scene::Scene;
use crate::score::{PdmConfig, PdmResult, SceneScorer};
use tisa_core::Trajectory;

/// The scorer's entry point: prepares a scene (with PDM-Closed) and scores plans against it.
#[derive(Debug, Clone, Default)]
pub struct PdmScorer {
    pub config: PdmConfig,
}

impl PdmScorer {
    pub fn new(config: PdmConfig) -> PdmScorer {
        PdmScorer { config }
    }

    /// Prepares a scene for repeated scoring (builds PDM-Closed with `config.reference` once;
    /// its progress counts as the scorer measures it against the true futures).
    pub fn prepare(&self, scene: &Scene) -> Result<SceneScorer, SceneError> {
        let scorer = SceneScorer::without_reference(scene, &self.config)?;
        let reference = plan(scene, self.config.reference)?;
        scorer.with_reference(reference)
    }

    pub fn score(&self, scene: &Scene, traj: &Trajectory) -> Result<PdmResult, SceneError> {
        self.prepare(scene)?.score(traj)
    }

    /// Scores many candidates of one scene (DPO's 128, the server's samples).
    pub fn score_batch(&self, scene: &Scene, trajs: &[Trajectory]) -> Result<Vec<PdmResult>, SceneError> {
        self.prepare(scene)?.score_batch(trajs)
    }
}
