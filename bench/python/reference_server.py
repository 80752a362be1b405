#!/usr/bin/env python3
"""The Python reference server: what a user would write instead of `tisa-server`.

A small HTTP server on the standard library (`http.server.ThreadingHTTPServer`), numpy and
onnxruntime that serves `POST /v1/plan` for the `features` input of a model directory as
`tisa-server` does (issue #21): the encoder once, then `step.onnx` once per horizon step with the
KV cache (`present.*` fed back as `past_key_values.*`), the first maximum of the logits as the
action (joint index i_accel * 64 + i_yaw, bins from the manifest), and the kinematic model of
`tisa_core::kinematics` in float64 between steps. It exists as the baseline of the
serving-efficiency comparison; `bench/python/check_reference.py` checks that it answers the same
plans as `tisa-server`.

    .venv/bin/python bench/python/reference_server.py [--model models/default]
        [--addr 127.0.0.1:8090] [--threads 1]

`--threads` is onnxruntime's intra-op thread count per graph run (1, like `tisa-server
--intra-threads`); port 0 picks a free port. It prints `listening on http://HOST:PORT` once ready.

The body is `tisa-server`'s: `features.lidar_bev` ({shape: [C, H, W] or [1, C, H, W], data:
base64 little-endian f32 in [0, 1], dtype f32}) and `ego` ({velocity, acceleration, command}).
Only one greedy plan is served: `sensors`, `scene`, `samples` > 1, `temperature` > 0, `top_k`
(but with temperature 0) and `select: "score"` are refused with 422 naming the field, as
`tisa-server` refuses a field it cannot take. Other refusals follow `tisa-server`: 400 for a body
that is not JSON, 422 for a field of the wrong type, shape or range, 415 for a content type other
than JSON; each `{"error": {"field",
"message"}}`, never a traceback. The reply has `tisa-server`'s field names for what this server
computes; it leaves out what it does not (`timing_ms.features`, `queue`, `scoring`; `batch`).
"""

import argparse
import base64
import binascii
import json
import math
import os
import sys
import time
import traceback
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import onnxruntime as ort

# The kinematic model, shared with the exporter's model check.
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "exporter", "python"))
from kinematics import kinematic_step  # noqa: E402

COMMANDS = ("left", "straight", "right", "unknown")  # NAVSIM's one-hot order
MAX_SPEED, MAX_ACCEL = 70.0, 30.0  # server/src/limits.rs
MAX_BODY_BYTES = 48 << 20
TOP_LEVEL = {"features", "sensors", "scene", "ego", "samples", "temperature", "top_k", "seed", "select"}
UNSUPPORTED = {"sensors": "the sensors input", "scene": "the scene input"}


class ApiError(Exception):
    """A refusal: HTTP status, the field at fault, what is wrong."""

    def __init__(self, status, field, message):
        super().__init__(message)
        self.status, self.field, self.message = status, field, message


def invalid(field, message):
    return ApiError(422, field, message)


def unsupported(field, message):
    return ApiError(422, field, f"{message}: the reference server plans one greedy plan from features")


def ms_since(t0):
    return (time.perf_counter() - t0) * 1e3


class Server(ThreadingHTTPServer):
    """The standard library's threading server with a listen queue of 128 instead of 5: with a
    new connection per request, 16 clients overflow 5 and connections are reset, which would
    measure the queue rather than the server."""

    request_queue_size = 128


# --- the model ------------------------------------------------------------------------------


class Model:
    """The manifest and the encoder and step sessions of a model directory."""

    def __init__(self, model_dir, threads):
        with open(os.path.join(model_dir, "manifest.json")) as f:
            self.manifest = json.load(f)
        cfg = self.manifest["config"]
        if cfg.get("camera") is not None:
            raise SystemExit("this reference server serves models without a camera")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1

        def session(graph):
            path = os.path.join(model_dir, self.manifest["graphs"][graph]["file"])
            return ort.InferenceSession(path, sess_options=opts, providers=["CPUExecutionProvider"])

        self.encoder, self.step = session("encoder"), session("step")
        self.encoder_outputs = [o.name for o in self.encoder.get_outputs()]
        self.step_outputs = [o.name for o in self.step.get_outputs()]
        self.step_inputs = {i.name for i in self.step.get_inputs()}
        bev = [t for t in self.manifest["graphs"]["encoder"]["inputs"] if t["name"] == "lidar_bev"]
        self.bev_shape = list(bev[0]["shape"][1:])  # [C, H, W] after the batch axis
        self.accel_bins = self.manifest["actions"]["accel"]
        self.yaw_bins = self.manifest["actions"]["yaw_rate"]
        self.steps, self.dt = self.manifest["horizon"]["steps"], self.manifest["horizon"]["dt"]
        heads, layers = cfg["n_heads"], cfg["decoder_layers"]
        self.empty_past = {  # the cache before the first step: 0 cached steps
            f"past_key_values.{i}.{kv}": np.zeros((1, heads, 0, cfg["d_model"] // heads), np.float32)
            for i in range(layers)
            for kv in ("key", "value")
        }

    def encode(self, feeds):
        """`ego_token` and the cross-attention memory: what every step takes besides its state."""
        outputs = zip(self.encoder_outputs, self.encoder.run(None, feeds))
        return {name: value for name, value in outputs if name in self.step_inputs}

    def decode_step(self, encoded, past, state):
        """One step.onnx call from the f64 state (x, y, v, heading) as f32, unscaled (the graph
        divides by state_scale itself): the row of logits and the cache for the next step."""
        state_input = np.array([state], dtype=np.float64).astype(np.float32)
        outputs = self.step.run(None, {**encoded, "state": state_input, **past})
        named = dict(zip(self.step_outputs, outputs))
        present = {n.replace("present.", "past_key_values.", 1): v for n, v in named.items() if n.startswith("present.")}
        return named["logits"][0], present

    def action(self, index):
        """(acceleration, yaw rate) of a joint index i_accel * n_yaw + i_yaw."""
        n_yaw = len(self.yaw_bins)
        return self.accel_bins[index // n_yaw], self.yaw_bins[index % n_yaw]


# --- the request ----------------------------------------------------------------------------


def parse_body(raw):
    """The body as a JSON object: 400 when it is not JSON, 422 when it is not an object."""

    def no_constant(name):
        raise ValueError(f"{name} is not JSON")

    try:
        body = json.loads(raw.decode("utf-8"), parse_constant=no_constant)
    except (ValueError, UnicodeDecodeError) as e:
        raise ApiError(400, "body", f"is not valid JSON: {e}") from None
    except RecursionError:
        raise ApiError(400, "body", "is nested too deeply") from None
    if not isinstance(body, dict):
        raise invalid("body", "must be a JSON object")
    return body


def only_keys(obj, field, allowed):
    """An object of the `allowed` keys, none of them null (tisa-server refuses null as absent)."""
    if not isinstance(obj, dict):
        raise invalid(field, "must be an object")
    for key, value in obj.items():
        path = f"{field}.{key}" if field else key
        if key not in allowed:
            raise invalid(path, f"unknown field `{key}`")
        if value is None:
            raise invalid(path, "must not be null")


def is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def pair(obj, key, field, default=None):
    v = obj.get(key, default)
    if v is None:
        raise invalid(field, f"missing field `{key}`")
    if not (isinstance(v, list) and len(v) == 2 and all(is_number(x) for x in v)):
        raise invalid(field, f"must be 2 finite numbers, got {json.dumps(v)[:80]}")
    return [float(x) for x in v]


def integer(body, key, default):
    """A u64, as tisa-server takes `samples`, `top_k` and `seed` (3.0 is 3)."""
    v = body.get(key, default)
    if not (is_number(v) and 0 <= v < 2**64 and v == int(v)):
        raise invalid(key, f"must be an integer ≥ 0, got {json.dumps(v)[:40]}")
    return int(v)


def check_greedy(body):
    """Refuses what asks for anything but one greedy plan chosen by likelihood (422)."""
    for key, what in UNSUPPORTED.items():
        if key in body:
            raise unsupported(key, f"{what} is not served")
    if integer(body, "samples", 1) != 1:
        raise unsupported("samples", "only 1 sample")
    temperature = body.get("temperature", 0.0)
    if not is_number(temperature):
        raise invalid("temperature", f"must be a number, got {json.dumps(temperature)[:40]}")
    if "temperature" in body and temperature != 0:
        raise unsupported("temperature", "sampling (a temperature above 0) is not served")
    if "top_k" in body:
        integer(body, "top_k", 0)
        if "temperature" not in body:  # tisa-server samples then (at temperature 0 it is greedy)
            raise unsupported("top_k", "sampling among the top k is not served")
    select = body.get("select", "likelihood")
    if not isinstance(select, str):
        raise invalid("select", "must be likelihood or score")
    if select != "likelihood":
        raise unsupported("select", "only the likelihood selection")
    return integer(body, "seed", 0)


def parse_ego(body):
    """The status vector [one-hot command, vx, vy, ax, ay] and the speed that starts the rollout."""
    if "ego" not in body:
        raise invalid("ego", "required with features: {velocity, acceleration, command}")
    ego = body["ego"]
    only_keys(ego, "ego", {"velocity", "acceleration", "command"})
    velocity = pair(ego, "velocity", "ego.velocity")
    acceleration = pair(ego, "acceleration", "ego.acceleration", default=[0.0, 0.0])
    if not math.hypot(*velocity) <= MAX_SPEED:
        raise invalid("ego.velocity", f"|velocity| is {math.hypot(*velocity)} m/s, above the limit max_speed = {MAX_SPEED} m/s")
    if not math.hypot(*acceleration) <= MAX_ACCEL:
        raise invalid("ego.acceleration", f"|acceleration| is {math.hypot(*acceleration)} m/s², above the limit max_accel = {MAX_ACCEL} m/s²")
    command = ego.get("command", "unknown")
    if command not in COMMANDS:
        raise invalid("ego.command", f"must be one of {', '.join(COMMANDS)}, got {json.dumps(command)[:40]}")
    one_hot = [1.0 if c == command else 0.0 for c in COMMANDS]
    status = np.array([one_hot + velocity + acceleration], dtype=np.float32)
    return status, max(velocity[0], 0.0)


def lidar_bev_body(body):
    """`features.lidar_bev`, the features' only field for a model without a camera."""
    features = body["features"]
    only_keys(features, "features", {"lidar_bev", "camera", "status"})
    if "camera" in features:
        raise invalid("features.camera", "this model takes no camera")
    if "status" in features:
        raise invalid("features.status", "give the status as `ego` (velocity, acceleration, command)")
    if "lidar_bev" not in features:
        raise invalid("features.lidar_bev", "missing field `lidar_bev`")
    return features["lidar_bev"]


def parse_bev(t, want):
    """The BEV tensor as a [1, C, H, W] float32 array, every value in [0, 1] (so finite)."""
    only_keys(t, "features.lidar_bev", {"shape", "data", "dtype"})
    if t.get("dtype", "f32") not in ("f32", "float32"):
        raise invalid("features.lidar_bev.dtype", "must be f32 (or float32)")
    shape = t.get("shape")
    if not (isinstance(shape, list) and all(is_number(d) and d == int(d) for d in shape)):
        raise invalid("features.lidar_bev.shape", "must be a list of integers")
    shape = [int(d) for d in shape]
    if shape != want and shape != [1] + want:
        raise invalid("features.lidar_bev.shape", f"must be {want} (or [1, …]) for this model, got {str(shape)[:80]}")
    data = t.get("data")
    if not isinstance(data, str):
        raise invalid("features.lidar_bev.data", "must be a base64 string")
    try:
        raw = base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError) as e:
        raise invalid("features.lidar_bev.data", f"is not standard base64: {e}") from None
    count = int(np.prod(want))
    if len(raw) != 4 * count:
        raise invalid("features.lidar_bev.data", f"must hold {count} f32 values ({4 * count} bytes), got {len(raw)} bytes")
    values = np.frombuffer(raw, dtype="<f4")
    bad = np.flatnonzero(~((values >= 0.0) & (values <= 1.0)))
    if bad.size:
        i = int(bad[0])
        raise invalid("features.lidar_bev.data", f"value {i} is {values[i]}, outside [0, 1], the range of the BEV raster")
    return values.astype(np.float32).reshape([1] + want)


def parse_request(raw, model):
    """The encoder's inputs, the initial speed and the seed of a `features` request."""
    body = parse_body(raw)
    only_keys(body, "", TOP_LEVEL)
    seed = check_greedy(body)
    if "features" not in body:
        raise invalid("input", "give features (the reference server serves no other input)")
    bev = parse_bev(lidar_bev_body(body), model.bev_shape)
    status, speed = parse_ego(body)
    return {"lidar_bev": bev, "status": status}, speed, seed


# --- the plan -------------------------------------------------------------------------------


def greedy_choice(logits):
    """The first maximum and its temperature-1 log-probability, log softmax(logits)[index]."""
    index = int(np.argmax(logits))
    row = logits.astype(np.float64)
    return index, float(-math.log(np.exp(row - row[index]).sum()))


def plan(model, feeds, speed):
    """Encoder once, then one step per horizon step with the KV cache; the greedy trajectory."""
    t0 = time.perf_counter()
    encoded = model.encode(feeds)
    timing = {"encoder": ms_since(t0), "steps": [], "sampling": 0.0}
    past, state = model.empty_past, (0.0, 0.0, speed, 0.0)
    out = {"poses": [], "speeds": [], "actions": [], "action_indices": [], "log_prob": 0.0}
    for k in range(model.steps):
        t_step = time.perf_counter()
        logits, past = model.decode_step(encoded, past, state)
        timing["steps"].append(ms_since(t_step))
        t_choose = time.perf_counter()
        if not np.isfinite(logits).all():
            raise ApiError(500, "request", f"the model produced non-finite logits at step {k}")
        index, log_prob = greedy_choice(logits)
        accel, yaw_rate = model.action(index)
        state = kinematic_step(state, accel, yaw_rate, model.dt)
        out["poses"].append([state[0], state[1], state[3]])
        out["speeds"].append(state[2])
        out["actions"].append([accel, yaw_rate])
        out["action_indices"].append(index)
        out["log_prob"] += log_prob
        timing["sampling"] += ms_since(t_choose)
    timing.update(steps_total=sum(timing["steps"]), plan=ms_since(t0))
    return out, timing


def plan_reply(model, raw):
    """The reply to a `POST /v1/plan` body, in tisa-server's field names."""
    t0 = time.perf_counter()
    feeds, speed, seed = parse_request(raw, model)
    decode_ms = ms_since(t0)
    trajectory, timing = plan(model, feeds, speed)
    reply = {
        "model_id": model.manifest["model_id"],
        "runtime": "python-onnxruntime",
        "input": "features",
        "horizon": model.manifest["horizon"],
        **trajectory,
        "best": 0,
        "sampling": {"mode": "greedy", "seed": seed, "samples": 1},
        "selection": {"rule": "likelihood"},
    }
    reply["timing_ms"] = {"decode": decode_ms, **timing, "total": ms_since(t0)}
    return reply


# --- HTTP -----------------------------------------------------------------------------------


class Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    model = None  # set by serve()

    def log_message(self, format, *args):  # quiet: one line per request costs time
        pass

    def send_json(self, status, obj, close=False):
        data = json.dumps(obj).encode()
        self.send_response(status)
        self.send_header("content-type", "application/json")
        self.send_header("content-length", str(len(data)))
        if close:
            self.send_header("connection", "close")
            self.close_connection = True
        self.end_headers()
        self.wfile.write(data)

    def send_error_json(self, e, close=False):
        self.send_json(e.status, {"error": {"field": e.field, "message": e.message}}, close)

    def do_GET(self):
        if self.path == "/healthz":
            self.send_json(200, {"status": "ok", "model_id": self.model.manifest["model_id"]})
        else:
            self.send_error_json(ApiError(404, "path", f"no route {self.path}"))

    def read_body(self):
        length = self.headers.get("content-length")
        if length is None or not length.isdigit():
            raise ApiError(411, "content-length", "required")
        if int(length) > MAX_BODY_BYTES:
            raise ApiError(413, "body", f"larger than {MAX_BODY_BYTES} bytes")
        return self.rfile.read(int(length))

    def do_POST(self):
        if self.path not in ("/v1/plan", "/plan"):
            return self.send_error_json(ApiError(404, "path", f"no route {self.path}"), close=True)
        try:
            raw = self.read_body()
        except ApiError as e:
            return self.send_error_json(e, close=True)
        try:
            kind = self.headers.get("content-type", "").split(";")[0].strip().lower()
            if kind != "application/json":
                raise ApiError(415, "content-type", "must be application/json")
            self.send_json(200, plan_reply(self.model, raw))
        except ApiError as e:
            self.send_error_json(e)
        except Exception:  # never a traceback to the client
            traceback.print_exc(file=sys.stderr)
            self.send_error_json(ApiError(500, "request", "internal error"))


def serve(model_dir, addr, threads):
    host, _, port = addr.rpartition(":")
    Handler.model = Model(model_dir, threads)
    server = Server((host or "127.0.0.1", int(port)), Handler)
    server.daemon_threads = True
    print(f"listening on http://{server.server_address[0]}:{server.server_address[1]}", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=os.path.join(here, "..", "..", "models", "default"), help="the model directory")
    ap.add_argument("--addr", default="127.0.0.1:8090", help="HOST:PORT (port 0: any free port)")
    ap.add_argument("--threads", type=int, default=1, help="onnxruntime intra-op threads per graph run")
    args = ap.parse_args()
    serve(args.model, args.addr, args.threads)


if __name__ == "__main__":
    main()
