#!/usr/bin/env python3
"""Checks that the Python reference server answers tisa-server's plans.

    .venv/bin/python bench/python/check_reference.py [--model models/default] [--runtime tract]
        [--server target/release/tisa-server | --tisa-url http://127.0.0.1:PORT]

Starts `tisa-server` (tract by default) and `bench/python/reference_server.py` on the same model,
each on an ephemeral loopback port, and posts to both `examples/plan_features.json` and variants
of it (other ego speeds, commands and accelerations; random BEV rasters of the model's shape; the
[1, C, H, W] form of the shape). Every plan must agree: the same action indices, poses, speeds and
actions within 1e-4, the log-probability within 1e-4, and the same model id, horizon, best,
sampling and selection; the reference's fields must all be tisa-server's. Refusals are checked
too: where both servers refuse, the same status and field; where only the reference refuses (what
it does not serve), 422 naming the field. Prints a table of what it compared; exits 1 with the
field and the difference on the first disagreement. Both servers are stopped at the end, also on
failure.
"""

import argparse
import base64
import copy
import json
import os
import sys
import time
import urllib.error
import urllib.request

import numpy as np

from serving import ROOT, Failure, Server

TOLERANCE = 1e-4
COMPARED_EXACTLY = ("model_id", "input", "horizon", "action_indices", "best", "sampling", "selection")
COMPARED_WITHIN = ("poses", "speeds", "actions", "log_prob")


class Mismatch(Exception):
    pass


def post(url, body):
    """(status, reply JSON, milliseconds) of POST /v1/plan; a reply that is not JSON fails."""
    data = body if isinstance(body, bytes) else json.dumps(body).encode()
    req = urllib.request.Request(url + "/v1/plan", data=data, headers={"content-type": "application/json"})
    t0 = time.perf_counter()
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            status, raw = r.status, r.read()
    except urllib.error.HTTPError as e:
        status, raw = e.code, e.read()
    elapsed = (time.perf_counter() - t0) * 1e3
    try:
        return status, json.loads(raw), elapsed
    except ValueError:
        raise Mismatch(f"{url}: answer {status} is not JSON: {raw[:200]!r}") from None


# --- the requests ---------------------------------------------------------------------------


def bev_body(example, values):
    body = copy.deepcopy(example)
    body["features"]["lidar_bev"]["data"] = base64.b64encode(values.astype("<f4").tobytes()).decode()
    return body


def with_ego(example, **ego):
    body = copy.deepcopy(example)
    body["ego"].update(ego)
    return body


def plan_cases(example, shape):
    """(name, body) of the requests both servers must plan alike."""
    rng = np.random.default_rng(21)
    v0 = example["ego"]["velocity"][0]
    cases = [("example", example)]
    for v in (0.0, 2.5, 15.0, 30.0):
        cases.append((f"vx {v:g}", with_ego(example, velocity=[v, 0.0])))
    cases.append(("vx -3 (reverse → 0)", with_ego(example, velocity=[-3.0, 0.5])))
    cases.append(("left, a=+2, vy 0.4", with_ego(example, command="left", velocity=[v0, 0.4], acceleration=[2.0, 0.3])))
    cases.append(("right, no accel", with_ego(example, command="right", acceleration=[0.0, 0.0])))
    no_command = copy.deepcopy(example)
    del no_command["ego"]["command"], no_command["ego"]["acceleration"]
    cases.append(("ego defaults", no_command))
    cases.append(("random BEV U[0,1)", bev_body(example, rng.random(shape, dtype=np.float32))))
    sparse = (rng.random(shape) < 0.05).astype(np.float32) * rng.integers(1, 6, shape) / 5
    cases.append(("random sparse BEV, 12 m/s", with_ego(bev_body(example, sparse), velocity=[12.0, 0.0])))
    cases.append(("zero BEV, 5 m/s", with_ego(bev_body(example, np.zeros(shape)), velocity=[5.0, 0.0])))
    batched = copy.deepcopy(example)
    batched["features"]["lidar_bev"]["shape"] = [1] + list(shape)
    cases.append(("shape [1, C, H, W]", batched))
    cases.append(("temperature 0, seed 7", {**example, "temperature": 0, "seed": 7, "samples": 1}))
    return cases


def refusal_cases(example):
    """(name, body, who) where `who` is `both` (same status and field) or the field only the
    reference refuses, with 422."""
    f = example["features"]
    bad_bev = bev_body(example, np.full(f["lidar_bev"]["shape"], 1.5, np.float32))
    return [
        ("not JSON", b'{"features": 1', "both"),
        ("an array", b"[1, 2]", "both"),
        ("unknown key", {**example, "bogus": 1}, "both"),
        ("no ego", {"features": f}, "both"),
        ("|v| above 70", with_ego(example, velocity=[80.0, 0.0]), "both"),
        ("bad command", with_ego(example, command="up"), "both"),
        ("BEV value 1.5", bad_bev, "both"),
        ("wrong shape", {**example, "features": {"lidar_bev": {**f["lidar_bev"], "shape": [4, 64, 256]}}}, "both"),
        ("seed null", {**example, "seed": None}, "both"),
        ("samples 4", {**example, "samples": 4}, "samples"),
        ("temperature 0.7", {**example, "temperature": 0.7}, "temperature"),
        ("top_k 5", {**example, "top_k": 5}, "top_k"),
        ("scene input", {"scene": {"ego": {"velocity": [5.0, 0.0]}}}, "scene"),
        ("sensors input", {"sensors": {"lidar": {"shape": [1, 3], "points": "AAAAAAAAAAAAAAAA"}}, "ego": example["ego"]}, "sensors"),
    ]


# --- the comparison -------------------------------------------------------------------------


def worst_diff(rust, ref, field):
    """The largest |difference| of a numeric field, and where it is (`poses[3][0]`)."""
    a, b = np.asarray(rust, np.float64), np.asarray(ref, np.float64)
    if a.shape != b.shape:
        raise Mismatch(f"{field}: shape {list(b.shape)} in the reference, {list(a.shape)} in tisa-server")
    if not a.size:
        return 0.0, field
    diff = np.abs(a - b)
    at = np.unravel_index(int(np.argmax(diff)), diff.shape)
    return float(diff[at]), field + "".join(f"[{i}]" for i in at), float(a[at]), float(b[at])


def compare_plans(name, rust, ref):
    """The largest difference of each compared field; raises on a disagreement."""
    extra = sorted(set(ref) - set(rust))
    if extra:
        raise Mismatch(f"{name}: the reference answers fields tisa-server does not: {extra}")
    extra = sorted(set(ref.get("timing_ms", {})) - set(rust["timing_ms"]))
    if extra:
        raise Mismatch(f"{name}: timing_ms.{extra[0]} is not a field of tisa-server's timing_ms")
    for field in COMPARED_EXACTLY:
        if ref.get(field) != rust.get(field):
            raise Mismatch(f"{name}: {field} differs: tisa-server {rust.get(field)}, reference {ref.get(field)}")
    diffs = {}
    for field in COMPARED_WITHIN:
        if field not in ref:
            raise Mismatch(f"{name}: the reference's reply has no {field}")
        d, where, *values = worst_diff(rust[field], ref[field], field)
        if not d <= TOLERANCE:
            raise Mismatch(f"{name}: {where} differs by {d:.3e} (> {TOLERANCE:g}): tisa-server {values[0]!r}, reference {values[1]!r}")
        diffs[field] = d
    return diffs


def check_refusal(name, who, rust, ref):
    (rs, rb, _), (ps, pb, _) = rust, ref
    field = pb.get("error", {}).get("field") if isinstance(pb, dict) else None
    if who == "both":
        rust_field = rb.get("error", {}).get("field") if isinstance(rb, dict) else None
        if (ps, field) != (rs, rust_field):
            raise Mismatch(f"{name}: the reference answers {ps} field {field}, tisa-server {rs} field {rust_field}")
    elif (ps, field) != (422, who):
        raise Mismatch(f"{name}: the reference answers {ps} field {field}, expected 422 field {who}: {pb}")
    return ps, field, rs


def run_checks(rust_url, ref_url, example, shape, repeat):
    print(f"{'case':<28} {'indices':<8} {'|Δ pose|':>9} {'|Δ speed|':>9} {'|Δ action|':>10} {'|Δ logp|':>9}")
    latencies = {"tisa-server": [], "reference": []}
    for name, body in plan_cases(example, shape):
        rust = post(rust_url, body)
        ref = post(ref_url, body)
        for who, (status, reply, _) in (("tisa-server", rust), ("reference", ref)):
            if status != 200:
                raise Mismatch(f"{name}: {who} answered {status}: {reply}")
        d = compare_plans(name, rust[1], ref[1])
        print(f"{name:<28} {'same':<8} {d['poses']:>9.1e} {d['speeds']:>9.1e} {d['actions']:>10.1e} {d['log_prob']:>9.1e}")
    print(f"\n{'refusal':<28} {'reference':<28} tisa-server")
    for name, body, who in refusal_cases(example):
        status, field, rust_status = check_refusal(name, who, post(rust_url, body), post(ref_url, body))
        note = " (serves it)" if who != "both" and rust_status == 200 else ""
        print(f"{name:<28} {f'{status} {field}':<28} {rust_status}{note}")
    for _ in range(repeat):
        for who, url in (("tisa-server", rust_url), ("reference", ref_url)):
            _, reply, client_ms = post(url, example)
            timing = reply["timing_ms"]
            latencies[who].append((client_ms, timing["total"], timing["plan"]))
    return latencies


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=os.path.join(ROOT, "models", "default"))
    ap.add_argument("--runtime", default="tract", choices=("tract", "ort"))
    ap.add_argument("--server", default=os.path.join(ROOT, "target", "release", "tisa-server"))
    ap.add_argument("--reference", default=os.path.join(ROOT, "bench", "python", "reference_server.py"))
    ap.add_argument("--repeat", type=int, default=50, help="sequential requests of the example timed per server")
    ap.add_argument("--tisa-url", help="a tisa-server already serving --model (e.g. the test suite's): not started here")
    args = ap.parse_args()
    with open(os.path.join(ROOT, "examples", "plan_features.json")) as f:
        example = json.load(f)
    shape = example["features"]["lidar_bev"]["shape"]
    servers = []
    try:
        if not args.tisa_url:
            servers.append(Server("tisa-server", [args.server, "--model", args.model, "--runtime", args.runtime, "--addr", "127.0.0.1:0"]))
        servers.append(Server("reference", [sys.executable, args.reference,
                                            "--model", args.model, "--addr", "127.0.0.1:0", "--threads", "1"]))
        for s in servers:
            s.wait_ready(60)
        tisa_url = args.tisa_url or servers[0].url
        reference_url = servers[-1].url
        print(f"tisa-server {tisa_url}, reference {reference_url}, model {args.model}\n")
        latencies = run_checks(tisa_url, reference_url, example, shape, args.repeat)
    except (Mismatch, Failure) as e:
        print(f"\nFAIL {e}")
        return 1
    finally:
        for s in servers:
            s.stop()
    print(f"\n{args.repeat} sequential requests of examples/plan_features.json each, ms, p50 (min–max);")
    print("client: POST on a new connection to the reply read; server: its own timing_ms (not a benchmark)")
    for who, rows in latencies.items():
        cols = np.array(rows)
        text = [f"{np.percentile(c, 50):5.2f} ({c.min():.2f}–{c.max():.2f})" for c in cols.T]
        print(f"  {who:<12} client {text[0]:<20} server total {text[1]:<20} plan {text[2]}")
    print("\nok: the reference server answers tisa-server's plans")
    return 0


if __name__ == "__main__":
    sys.exit(main())
