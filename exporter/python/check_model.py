#!/usr/bin/env python3
"""Independent check of an exported TISA model with the PyPI `onnx` and `onnxruntime` packages.

    .venv/bin/python exporter/python/check_model.py MODEL_DIR [--scenes 4] [--plans-bin PATH]

1. `onnx.checker.check_model(full_check=True)` on every graph of the manifest (and its SHA-256).
2. The interface of each graph against the manifest (names, element types, axis symbols).
3. The greedy plan loop in Python onnxruntime — encoder once, then T single steps with the KV
   cache, argmax, the kinematic model of `tisa_core::kinematics` in float64 — on real test scenes
   rendered by the Rust side (`exporter-plans`), compared with the Rust plans (tract and ORT).
4. `decoder_full` on the states of those plans against the cached steps' logits.

Exit status 0 when everything agrees; one line per check on stdout, the last a JSON summary.
"""

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import onnx
import onnxruntime as ort

from kinematics import kinematic_step

ELEM = {1: "float32", 7: "int64", 9: "bool"}


def fail(msg):
    print(f"FAIL {msg}")
    print(json.dumps({"ok": False, "error": msg}))
    sys.exit(1)


def shape_of(value_info):
    t = value_info.type.tensor_type
    dims = [d.dim_param if d.HasField("dim_param") else d.dim_value for d in t.shape.dim]
    return ELEM.get(t.elem_type, str(t.elem_type)), dims


def check_graph(model_dir, entry):
    path = os.path.join(model_dir, entry["file"])
    with open(path, "rb") as f:
        data = f.read()
    digest = hashlib.sha256(data).hexdigest()
    if digest != entry["sha256"]:
        fail(f"{entry['file']}: SHA-256 {digest} is not the manifest's {entry['sha256']}")
    model = onnx.load_from_string(data)
    onnx.checker.check_model(model, full_check=True)
    for kind, declared, specs in (("input", model.graph.input, entry["inputs"]), ("output", model.graph.output, entry["outputs"])):
        names = [v.name for v in declared]
        want = [s["name"] for s in specs]
        if names != want:
            fail(f"{entry['file']}: {kind}s {names} differ from the manifest's {want}")
        for v, s in zip(declared, specs):
            elem, dims = shape_of(v)
            if elem != s["dtype"] or dims != s["shape"]:
                fail(f"{entry['file']}: {kind} {v.name} is {elem}{dims}, the manifest says {s['dtype']}{s['shape']}")
    opset = [o.version for o in model.opset_import if o.domain in ("", "ai.onnx")]
    print(f"ok   {entry['file']}: onnx.checker full_check, SHA-256, interface; opset {opset}, {len(model.graph.node)} nodes")
    return data


def session(data):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return ort.InferenceSession(data, sess_options=opts, providers=["CPUExecutionProvider"])


def plan_loop(manifest, enc, step, inputs):
    """Greedy plans in Python onnxruntime: actions [N][T], per-step logits, fed states [N, T, 4]."""
    cfg = manifest["config"]
    bins_a, bins_w = manifest["actions"]["accel"], manifest["actions"]["yaw_rate"]
    n_yaw = len(bins_w)
    steps, dt = manifest["horizon"]["steps"], manifest["horizon"]["dt"]
    layers, heads = cfg["decoder_layers"], cfg["n_heads"]
    d_head = cfg["d_model"] // heads
    out_names = [o.name for o in enc.get_outputs()]
    encoded = dict(zip(out_names, enc.run(None, inputs)))
    status = inputs["status"]
    n = status.shape[0]
    states = [(0.0, 0.0, max(float(status[i, 4]), 0.0), 0.0) for i in range(n)]
    past = {}
    for i in range(layers):
        for kind in ("key", "value"):
            past[f"past_key_values.{i}.{kind}"] = np.zeros((n, heads, 0, d_head), np.float32)
    memory = {k: v for k, v in encoded.items() if k.startswith("memory.")}
    step_out = [o.name for o in step.get_outputs()]
    actions = [[] for _ in range(n)]
    logits_all, fed = [], np.zeros((n, steps, 4), np.float32)
    for k in range(steps):
        state = np.array(states, dtype=np.float64).astype(np.float32)
        fed[:, k, :] = state
        feeds = {"ego_token": encoded["ego_token"], "state": state, **memory, **past}
        outs = dict(zip(step_out, step.run(None, feeds)))
        logits = outs["logits"]
        logits_all.append(logits)
        for i in range(n):
            a = int(np.argmax(logits[i]))
            actions[i].append(a)
            states[i] = kinematic_step(states[i], bins_a[a // n_yaw], bins_w[a % n_yaw], dt)
        past = {name.replace("present.", "past_key_values.", 1): v for name, v in outs.items() if name.startswith("present.")}
    return actions, logits_all, fed, encoded


def default_plans_bin():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(os.path.dirname(here))
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(root, "target"))
    for profile in ("release", "debug"):
        p = os.path.join(target, profile, "exporter-plans")
        if os.path.isfile(p):
            return p
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model_dir")
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--plans-bin", default=None, help="the exporter-plans binary (default: target/{release,debug}/exporter-plans)")
    args = ap.parse_args()

    with open(os.path.join(args.model_dir, "manifest.json")) as f:
        manifest = json.load(f)
    graphs = {name: check_graph(args.model_dir, manifest["graphs"][name]) for name in ("encoder", "step", "decoder_full")}
    enc, step, full = (session(graphs[n]) for n in ("encoder", "step", "decoder_full"))

    plans_bin = args.plans_bin or default_plans_bin()
    if plans_bin is None:
        fail("exporter-plans not found: build it (cargo build -p tisa-exporter) or pass --plans-bin")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [plans_bin, "--model", args.model_dir, "--scenes", str(args.scenes), "--seed", str(args.seed), "--out", tmp]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            fail(f"{' '.join(cmd)} failed: {r.stderr.strip() or r.stdout.strip()}")
        with open(os.path.join(tmp, "plans.json")) as f:
            dump = json.load(f)
        inputs = {}
        for spec in dump["inputs"]:
            arr = np.fromfile(os.path.join(tmp, spec["file"]), dtype="<f4")
            inputs[spec["name"]] = arr.reshape(spec["shape"]).astype(np.float32)
    if dump["model_id"] != manifest["model_id"]:
        fail(f"the plans are of {dump['model_id']}, the manifest is {manifest['model_id']}")

    actions, step_logits, fed, encoded = plan_loop(manifest, enc, step, inputs)
    for runtime in ("tract", "onnxruntime"):
        if actions != dump[runtime]:
            diff = [i for i, (a, b) in enumerate(zip(actions, dump[runtime])) if a != b]
            fail(f"Python onnxruntime plans differ from Rust {runtime} on scenes {diff}")
    print(f"ok   greedy plans on {len(actions)} real scenes: Python onnxruntime == Rust tract == Rust onnxruntime")

    feeds = {"ego_token": encoded["ego_token"], "states": fed, **{k: v for k, v in encoded.items() if k.startswith("memory.")}}
    full_logits = full.run(None, feeds)[0]
    worst = max(float(np.max(np.abs(full_logits[:, k, :] - step_logits[k]))) for k in range(len(step_logits)))
    if not worst <= 1e-4:
        fail(f"decoder_full and the cached steps differ by {worst:.3e} (> 1e-4)")
    print(f"ok   decoder_full vs cached steps (Python onnxruntime): max |Δ logits| {worst:.2e}")
    print(json.dumps({"ok": True, "model_id": manifest["model_id"], "scenes": len(actions), "step_vs_full_max_abs_diff": worst,
                      "onnx": onnx.__version__, "onnxruntime": ort.__version__}))


if __name__ == "__main__":
    main()
