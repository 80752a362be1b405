//! The PDM score with its EP normaliser: PDM-Closed plans the scene (`pdm_closed`), and the scorer
//! (`score`) takes that plan as its reference, as NAVSIM passes PDM-Closed's proposals in. Neither
//! of the two reaches for the other; this composes them.

use crate::error::SceneError;
use crate::pdm_closed::{plan_with, PdmClosedConfig};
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

    /// Prepares a scene for repeated scoring (builds PDM-Closed once).
    pub fn prepare(&self, scene: &Scene) -> Result<SceneScorer, SceneError> {
        let scorer = SceneScorer::without_reference(scene, &self.config)?;
        let reference = plan_with(scene, &scorer, &PdmClosedConfig::default());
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
