//! Dataset statistics: counts by layout, command, speed, agent count and class, scene tags, and
//! how many expert segments label inference filters.

use crate::example::gt_future;
use crate::scene::{AgentClass, Scene};
use serde::Serialize;
use std::collections::BTreeMap;
use tisa_core::{infer_labels, ActionBins, Horizon, LabelConfig};

#[derive(Debug, Clone, Default, Serialize)]
pub struct Stats {
    pub scenes: usize,
    pub layouts: BTreeMap<String, usize>,
    pub commands: BTreeMap<String, usize>,
    /// Ego speed at t, 5 m/s bins ("0-5", "5-10", …).
    pub speeds: BTreeMap<String, usize>,
    /// Agents per scene, bins of 5.
    pub agents: BTreeMap<String, usize>,
    pub mean_agents: f64,
    pub mean_speed: f64,
    /// Segments label inference filtered, by reason, and their share.
    pub label_filtered: usize,
    pub label_filtered_reasons: BTreeMap<String, usize>,
    pub label_filtered_fraction: f64,
    pub mean_label_error: f64,
    pub max_label_error: f64,
    /// Scenes without a usable GT future.
    pub unusable: usize,
    /// Scenes carrying each tag (cut-ins, lane changes, pedestrian crossings, …).
    pub tags: BTreeMap<String, usize>,
    /// Agents of each class, over all scenes.
    pub classes: BTreeMap<String, usize>,
}

impl Stats {
    pub fn add(&mut self, scene: &Scene, horizon: &Horizon, labels: &LabelConfig, bins: &ActionBins) {
        self.scenes += 1;
        *self.layouts.entry(scene.layout.name().into()).or_default() += 1;
        *self.commands.entry(scene.ego.command.name().into()).or_default() += 1;
        let v = scene.ego.velocity[0];
        let b = (v / 5.0).floor().max(0.0) as usize * 5;
        *self.speeds.entry(format!("{:02}-{:02}", b, b + 5)).or_default() += 1;
        let n = scene.agents.len();
        *self
            .agents
            .entry(format!("{:02}-{:02}", n / 5 * 5, n / 5 * 5 + 4))
            .or_default() += 1;
        self.mean_agents += n as f64;
        for t in &scene.tags {
            *self.tags.entry(t.name().into()).or_default() += 1;
        }
        for a in &scene.agents {
            let name = match a.class {
                AgentClass::Vehicle if a.is_static => "parked_vehicle",
                AgentClass::Vehicle => "vehicle",
                AgentClass::Pedestrian => "pedestrian",
                AgentClass::Cyclist => "cyclist",
                AgentClass::StaticObject => "static_object",
            };
            *self.classes.entry(name.into()).or_default() += 1;
        }
        self.mean_speed += v;
        match gt_future(scene, horizon) {
            Ok(gt) => {
                let r = infer_labels(&gt, v.max(0.0), bins, labels);
                self.mean_label_error += r.mean_error;
                self.max_label_error = self.max_label_error.max(r.max_error);
                if let Some(reason) = r.filtered {
                    self.label_filtered += 1;
                    let name = serde_json::to_value(reason)
                        .ok()
                        .and_then(|v| v.as_str().map(String::from))
                        .unwrap_or_default();
                    *self.label_filtered_reasons.entry(name).or_default() += 1;
                }
            }
            Err(_) => self.unusable += 1,
        }
    }

    /// Turns the sums into means.
    pub fn finish(&mut self) {
        let n = self.scenes.max(1) as f64;
        self.mean_agents /= n;
        self.mean_speed /= n;
        let labelled = (self.scenes - self.unusable).max(1) as f64;
        self.mean_label_error /= labelled;
        self.label_filtered_fraction = self.label_filtered as f64 / labelled;
    }
}
