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
            "data": {"type": "string", "format": "byte", "description": "base64 of little-endian f32, row-major"},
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
                "413": error_response("Body over the size limit"),
                "415": error_response("Content-Type is not application/json"),
                "422": error_response("A field is missing, of the wrong type, shape or range"),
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
                "description": "Exactly one of features, sensors, scene. ego is required with features and sensors, refused with scene.",
                "properties": {
                    "features": {"type": "object", "properties": {"lidar_bev": {"$ref": "#/components/schemas/Tensor"}, "camera": {"$ref": "#/components/schemas/Tensor"}}},
                    "sensors": {"type": "object", "properties": {
                        "lidar": {"type": "object", "required": ["shape", "points"], "properties": {
                            "shape": {"type": "array", "items": {"type": "integer"}, "description": "[N, 3] (x, y, z) or [N, 4] (+ intensity)"},
                            "points": {"type": "string", "format": "byte", "description": "base64 little-endian f32, ego frame"}}},
                        "past_lidar": {"type": "object", "required": ["shape", "points"], "description": "Models whose BEV has a past-sweep channel (manifest config.bev.past_sweep): the sweep that many seconds before t, its points moved into the ego frame at t; refused by other models", "properties": {
                            "shape": {"type": "array", "items": {"type": "integer"}, "description": "[N, 3] (x, y, z) or [N, 4] (+ intensity)"},
                            "points": {"type": "string", "format": "byte", "description": "base64 little-endian f32, ego frame at t"}}},
                        "camera": {"type": "string", "format": "byte", "description": "PNG or JPEG, base64 (models with a camera)"}
                    }},
                    "scene": {"type": "object", "description": "A tisa-scenes Scene (ego, agents, lanes, drivable polygons), rendered with the training sensor model"},
                    "ego": {"$ref": "#/components/schemas/Ego"},
                    "samples": {"type": "integer", "minimum": 1, "default": 1, "description": "Trajectories sampled in one batch"},
                    "temperature": {"type": "number", "minimum": 0, "description": "0: greedy; default 1 when sampling"},
                    "top_k": {"type": "integer", "minimum": 0, "maximum": 8192, "description": "0: all actions"},
                    "seed": {"type": "integer", "minimum": 0, "default": 0}
                }
            },
            "Trajectory": trajectory,
            "PlanReply": {"type": "object", "allOf": [{"$ref": "#/components/schemas/Trajectory"}], "properties": {
                "model_id": {"type": "string"}, "runtime": {"type": "string", "enum": ["tract", "ort"]},
                "input": {"type": "string", "enum": ["features", "sensors", "scene"]},
                "horizon": {"type": "object", "properties": {"steps": {"type": "integer"}, "dt": {"type": "number"}}},
                "candidates": {"type": "array", "items": {"$ref": "#/components/schemas/Trajectory"}, "description": "When samples > 1"},
                "best": {"type": "integer"},
                "sampling": {"type": "object"},
                "timing_ms": {"type": "object", "description": "decode, features, queue, encoder, steps[], steps_total, sampling, plan, total"},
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
