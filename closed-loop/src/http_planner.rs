//! The model driving over HTTP: each call posts the scene of the present to a running
//! `tisa-server` (`POST /v1/plan` with the `scene` input), so that what drives is the serving
//! path itself — scene rendering, the runtime, the plan loop, and the server's scored
//! selection among its candidates — greedy, sampled or scored.

use crate::model_sampling::{call_seed, Sampling};
use serde_json::{json, Value};
use std::net::{SocketAddr, ToSocketAddrs};
use tisa_core::kinematics::Action;
use tisa_core::Trajectory;
use tisa_scenes::closed_loop::{PlanCall, PlanError, Planner};
use tisa_scenes::Scene;
use tisa_server::http::client;
use tisa_server::http::response::{PlanReply, TrajectoryReply};

/// A planner that asks a loopback `tisa-server`.
#[derive(Debug, Clone)]
pub struct HttpPlanner {
    addr: SocketAddr,
    sampling: Sampling,
    seed: u64,
    model_id: String,
    runtime: String,
}

/// `http://host:port` (or `host:port`) as a socket address.
pub fn parse_url(url: &str) -> Result<SocketAddr, String> {
    let rest = url.strip_prefix("http://").unwrap_or(url);
    if rest.starts_with("https://") || url.starts_with("https://") {
        return Err(format!("{url}: the loopback client speaks plain HTTP only"));
    }
    let host_port = rest.trim_end_matches('/');
    if host_port.contains('/') {
        return Err(format!("{url}: give the server's address, without a path"));
    }
    host_port
        .to_socket_addrs()
        .map_err(|e| format!("{url}: {e}"))?
        .find(|a| a.ip().is_loopback())
        .ok_or_else(|| format!("{url} is not a loopback address: the client talks to local servers only"))
}

impl HttpPlanner {
    /// Connects to the server at `url` (asking `/healthz`, so that a missing server is
    /// reported before any episode runs).
    pub fn connect(url: &str, sampling: Sampling, seed: u64) -> Result<HttpPlanner, String> {
        let addr = parse_url(url)?;
        let r = client::get(addr, "/healthz").map_err(|e| format!("{url}/healthz: {e} (is tisa-server running?)"))?;
        if r.status != 200 {
            return Err(format!("{url}/healthz answered {}: {}", r.status, r.text()));
        }
        let health = r.json().map_err(|e| format!("{url}/healthz: {e}"))?;
        let text = |k: &str| health[k].as_str().unwrap_or("unknown").to_string();
        Ok(HttpPlanner {
            addr,
            sampling,
            seed,
            model_id: text("model_id"),
            runtime: text("runtime"),
        })
    }

    /// The same server, asked with `sampling`.
    pub fn with_sampling(&self, sampling: Sampling) -> HttpPlanner {
        HttpPlanner {
            sampling,
            ..self.clone()
        }
    }

    /// The served model's id and runtime, as `/healthz` gave them.
    pub fn model(&self) -> (&str, &str) {
        (&self.model_id, &self.runtime)
    }

    /// The request body for `scene` at `call`.
    pub fn request(&self, scene: &Scene, call: PlanCall) -> Result<Value, String> {
        let mut body = json!({ "scene": serde_json::to_value(scene).map_err(|e| e.to_string())? });
        if let Sampling::Sampled {
            samples,
            temperature,
            top_k,
            scored,
        } = self.sampling
        {
            if scored {
                body["select"] = json!("score");
            }
            body["samples"] = json!(samples);
            body["temperature"] = json!(temperature);
            if let Some(k) = top_k {
                body["top_k"] = json!(k);
            }
            body["seed"] = json!(call_seed(self.seed, call));
        }
        Ok(body)
    }

    /// The server's whole reply for `scene` at `call`: the plan, and every candidate when
    /// sampled.
    pub fn reply(&self, scene: &Scene, call: PlanCall) -> Result<PlanReply, String> {
        let body = self.request(scene, call)?;
        let r = client::post_json(self.addr, "/v1/plan", body.to_string().as_bytes())
            .map_err(|e| format!("POST /v1/plan: {e}"))?;
        if r.status != 200 {
            return Err(format!("POST /v1/plan answered {}: {}", r.status, r.text()));
        }
        serde_json::from_slice(&r.body).map_err(|e| format!("the plan reply: {e}"))
    }
}

/// A trajectory of a reply in the frame of t, with the actions the simulator executes: the
/// ego's state at t, speed `ego_speed` (the model's initial state: the forward speed, not below
/// 0), then the T states after each step of `dt` (`TrajectoryReply::trajectory`, the plan as the
/// PDM scorer reads it), and the actions between them.
pub fn trajectory(reply: &TrajectoryReply, dt: f64, ego_speed: f64) -> Result<Trajectory, String> {
    let n = reply.poses.len();
    if n == 0 || reply.speeds.len() != n || reply.actions.len() != n {
        return Err(format!(
            "the reply has {n} poses, {} speeds and {} actions: equal and at least one needed",
            reply.speeds.len(),
            reply.actions.len()
        ));
    }
    let mut t = reply.trajectory(dt, ego_speed);
    t.actions = reply
        .actions
        .iter()
        .map(|a| Action {
            accel: a[0],
            yaw_rate: a[1],
        })
        .collect();
    t.validate()?;
    Ok(t)
}

impl Planner for HttpPlanner {
    fn name(&self) -> String {
        self.sampling.name()
    }

    fn plan(&mut self, scene: &Scene, call: PlanCall) -> Result<Trajectory, PlanError> {
        let reply = self.reply(scene, call)?;
        Ok(trajectory(&reply.plan, reply.horizon.dt, scene.ego.velocity[0])?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_must_be_loopback_http_addresses() {
        assert_eq!(
            parse_url("http://127.0.0.1:8080").unwrap(),
            "127.0.0.1:8080".parse().unwrap()
        );
        assert_eq!(parse_url("127.0.0.1:9000/").unwrap(), "127.0.0.1:9000".parse().unwrap());
        assert!(parse_url("https://127.0.0.1:8080").unwrap_err().contains("plain HTTP"));
        assert!(parse_url("http://10.1.2.3:80").unwrap_err().contains("loopback"));
        assert!(parse_url("http://127.0.0.1:8080/v1/plan")
            .unwrap_err()
            .contains("without a path"));
    }

    #[test]
    fn sampled_requests_seed_each_call_apart_and_greedy_ones_carry_no_sampling() {
        let p = |sampling| HttpPlanner {
            addr: "127.0.0.1:1".parse().unwrap(),
            sampling,
            seed: 5,
            model_id: String::new(),
            runtime: String::new(),
        };
        let scene = Scene::default();
        let call = |index| PlanCall {
            episode: 9,
            index,
            tick: 5 * index,
        };
        let greedy = p(Sampling::Greedy).request(&scene, call(0)).unwrap();
        assert!(greedy.get("samples").is_none() && greedy.get("seed").is_none());
        let sampled = p(Sampling::Sampled {
            samples: 4,
            temperature: 1.0,
            top_k: Some(16),
            scored: false,
        });
        let (a, b) = (
            sampled.request(&scene, call(0)).unwrap(),
            sampled.request(&scene, call(1)).unwrap(),
        );
        assert_eq!((a["samples"].as_u64(), a["top_k"].as_u64()), (Some(4), Some(16)));
        assert_ne!(a["seed"], b["seed"]);
        assert_eq!(a["seed"], sampled.request(&scene, call(0)).unwrap()["seed"]);
    }
}
