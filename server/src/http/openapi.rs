//! The OpenAPI 3 description of the API, served at `GET /openapi.json`.

use serde_json::{json, Value};

fn error_response(description: &str) -> Value {
    json!({"description": description, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}})
}

pub fn document() -> Value {
    let tensor = json!({
        "type": "object", "required": ["shape", "data"],
        "properties": {
            "shape": {"type": "array", "items": {"type": "integer", "minimum": 1}, "description": "[C, H, W] or [1, C, H, W], as the model's manifest gives"},
            "data": {"type": "string", "format": "byte", "description": "base64 of little-endian f32, row-major; every value in [0, 1], the range of the BEV raster (and of a camera image's RGB ÷ 255)"},
            "dtype": {"type": "string", "enum": ["f32", "float32"]}
        }
    });
    let trajectory = json!({
        "type": "object",
        "properties": {
            "poses": {"type": "array", "items": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}, "description": "[x, y, heading] after each step, ego frame at t"},
            "speeds": {"type": "array", "items": {"type": "number"}},
            "actions": {"type": "array", "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}, "description": "[acceleration, yaw rate]"},
            "action_indices": {"type": "array", "items": {"type": "integer"}},
            "log_prob": {"type": "number"}
        }
    });
    let plan = json!({
        "post": {
            "summary": "Plan T steps: the encoder once, then single decoder steps with the KV cache",
            "requestBody": {"required": true, "content": {"application/json": {"schema": {"$ref": "#/components/schemas/PlanRequest"}}}},
            "responses": {
                "200": {"description": "The plan", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/PlanReply"}}}},
                "400": error_response("Not JSON"),
                "413": error_response("Body over the size limit (refused by its Content-Length before it is read)"),
                "414": error_response("URI over 8 KiB"),
                "415": error_response("Content-Type is not application/json"),
                "422": error_response("A field is missing, unknown, of the wrong type, shape or range, or over a limit of server/src/limits.rs (named in the message)"),
                "431": error_response("More than 64 headers, or over 16 KiB of them"),
                "500": error_response("The model failed"),
                "503": error_response("Too many requests in flight; see Retry-After"),
                "504": error_response("The plan took longer than the request timeout")
            }
        }
    });
    json!({
        "openapi": "3.0.3",
        "info": {"title": "TISA planner", "version": env!("CARGO_PKG_VERSION"),
                 "description": "Autoregressive end-to-end planning with time-invariant spatial alignment. Frame: ego rear axle at t, x forward, y left; metres, seconds, radians."},
        "paths": {
            "/v1/plan": plan.clone(),
            "/plan": plan,
            "/healthz": {"get": {"summary": "Liveness", "responses": {"200": {"description": "ok"}}}},
            "/v1/model": {"get": {"summary": "The model's manifest", "responses": {"200": {"description": "manifest.json"}}}},
            "/metrics": {"get": {"summary": "Prometheus metrics", "responses": {"200": {"description": "text/plain; version=0.0.4"}}}},
            "/openapi.json": {"get": {"summary": "This document", "responses": {"200": {"description": "OpenAPI 3"}}}}
        },
        "components": {"schemas": {
            "Tensor": tensor,
            "Ego": {"type": "object", "required": ["velocity"], "properties": {
                "velocity": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2, "description": "(vx, vy) m/s, ego frame"},
                "acceleration": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2, "description": "(ax, ay) m/s², default 0"},
                "command": {"type": "string", "enum": ["left", "straight", "right", "unknown"], "default": "unknown"}
            }},
            "PlanRequest": {
                "type": "object",
                "description": "Exactly one of features, sensors, scene as the model's input; with \"select\": \"score\", a scene may also come beside features or sensors, as the scene the candidates are scored against. ego is required with features and sensors, refused with scene alone.",
                "properties": {
                    "features": {"type": "object", "properties": {"lidar_bev": {"$ref": "#/components/schemas/Tensor"}, "camera": {"$ref": "#/components/schemas/Tensor"}}},
                    "sensors": {"type": "object", "properties": {
                        "lidar": {"type": "object", "required": ["shape", "points"], "properties": {
                            "shape": {"type": "array", "items": {"type": "integer"}, "description": "[N, 3] (x, y, z) or [N, 4] (+ intensity), N ≤ 500,000"},
                            "points": {"type": "string", "format": "byte", "description": "base64 little-endian f32, ego frame; |x|, |y|, |z| ≤ 100 km, intensity in [0, 1]"}}},
                        "past_lidar": {"type": "object", "required": ["shape", "points"], "description": "Models whose BEV has a past-sweep channel (manifest config.bev.past_sweep): the sweep that many seconds before t, its points moved into the ego frame at t; refused by other models", "properties": {
                            "shape": {"type": "array", "items": {"type": "integer"}, "description": "[N, 3] (x, y, z) or [N, 4] (+ intensity)"},
                            "points": {"type": "string", "format": "byte", "description": "base64 little-endian f32, ego frame at t"}}},
                        "camera": {"type": "string", "format": "byte", "description": "PNG or JPEG, base64 (models with a camera)"}
                    }},
                    "scene": {"type": "object", "description": "A tisa-scenes Scene (ego, agents, lanes, drivable polygons; docs/scene-format.md), rendered with the training sensor model. Unknown fields are refused at every depth. Limits: |velocity| ≤ 70 m/s, |acceleration| ≤ 30 m/s², |x|, |y| ≤ 100 km, |heading| ≤ 1000 rad, object sizes in (0, 50] m, lane widths in (0, 20] m, at most 256 agents, 1024 lanes, 1024 polygons, 50,000 map vertices, 100 states per history or future"},
                    "ego": {"$ref": "#/components/schemas/Ego"},
                    "samples": {"type": "integer", "minimum": 1, "default": 1, "description": "Trajectories sampled in one batch"},
                    "temperature": {"type": "number", "minimum": 0, "description": "0: greedy; default 1 when sampling"},
                    "top_k": {"type": "integer", "minimum": 0, "maximum": 8192, "description": "0: all actions"},
                    "seed": {"type": "integer", "minimum": 0, "default": 0},
                    "select": {"type": "string", "enum": ["likelihood", "score"], "default": "likelihood", "description": "How the plan is chosen among the samples. likelihood: the most likely. score: candidate 0 is decoded greedily, and the plan is the candidate of the best PDM score (NAVSIM's sub-metrics and aggregation) against the scene at t: each candidate's lower score with the agents forecast at constant velocity and at constant acceleration (measured over their last 0.5 s of history), the drivable area, lanes and route; ties go to the greedy plan. Needs a scene (the input, or beside features or sensors, in the same ego frame)."}
                }
            },
            "Trajectory": trajectory,
            "CandidateScore": {"type": "object", "description": "PDM score and sub-metrics, each in [0, 1]", "properties": {
                "pdms": {"type": "number"}, "nc": {"type": "number", "description": "no at-fault collision"},
                "dac": {"type": "number", "description": "drivable-area compliance"}, "ttc": {"type": "number", "description": "time to collision"},
                "ep": {"type": "number", "description": "ego progress relative to the best candidate's"}, "comfort": {"type": "number"}}},
            "PlanReply": {"type": "object", "allOf": [{"$ref": "#/components/schemas/Trajectory"}], "properties": {
                "model_id": {"type": "string"}, "runtime": {"type": "string", "enum": ["tract", "ort"]},
                "input": {"type": "string", "enum": ["features", "sensors", "scene"]},
                "horizon": {"type": "object", "properties": {"steps": {"type": "integer"}, "dt": {"type": "number"}}},
                "candidates": {"type": "array", "items": {"$ref": "#/components/schemas/Trajectory"}, "description": "When samples > 1"},
                "best": {"type": "integer"},
                "sampling": {"type": "object"},
                "selection": {"type": "object", "required": ["rule"], "properties": {
                    "rule": {"type": "string", "enum": ["likelihood", "score"]},
                    "scores": {"type": "array", "description": "With score: each candidate's score against the scene, in candidate order; best is the chosen one", "items": {"$ref": "#/components/schemas/CandidateScore"}}}},
                "timing_ms": {"type": "object", "description": "decode, features, queue, encoder, steps[], steps_total, sampling, plan, scoring (select: score), total"},
                "batch": {"type": "object", "description": "With dynamic batching on: requests and rows planned together (encoder and steps in timing_ms are the batch's), window_ms waited for the batch to close", "properties": {
                    "requests": {"type": "integer"}, "rows": {"type": "integer"}, "window_ms": {"type": "number"}}}
            }},
            "Error": {"type": "object", "properties": {"error": {"type": "object", "properties": {
                "field": {"type": "string", "description": "Dotted path of the field at fault"}, "message": {"type": "string"}}}}}
        }}
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn lists_every_route() {
        let d = super::document();
        for p in [
            "/v1/plan",
            "/plan",
            "/healthz",
            "/v1/model",
            "/metrics",
            "/openapi.json",
        ] {
            assert!(d["paths"].get(p).is_some(), "{p}");
        }
        assert_eq!(d["openapi"], "3.0.3");
    }
}
