#!/usr/bin/env python3
"""Issue #21's cost breakdown of one `POST /v1/plan` request, from callgrind profiles of
`tisa-server` (written by `scripts/profile-request`). Standard library only.

    .venv/bin/python bench/python/request_breakdown.py
        --run LABEL RUNTIME INPUT BODY REQUESTS PROFILE [--run ...]
        [--native LABEL GLOB]... [--command CMD] [--seconds S] [--load LOADAVG] [--out FILE]

Each `--run` is one callgrind dump (`callgrind.out` format, as `--dump-instr=no` writes it)
that covers exactly REQUESTS requests of INPUT (`features` or `scene`, the body file BODY) served
by RUNTIME (`tract`, `ort`). The file is parsed here (not through `callgrind_annotate`, which
splits a function by the files its inlined lines come from): every function's own cost, and
every call arc with its inclusive cost. A function's inclusive cost is the sum of the arcs into
it from other functions; that is exact for the functions used below, none of which recurses.

Each category is the inclusive cost of this repository's functions that wrap its stage (see
CATEGORIES and `breakdown`); every one of them must be in the profile as a function of its own
(a stage function the compiler inlined would make its category unmeasurable: the run fails and
names it), and the calls of `request::parse` and of the runtime's `encode` must number REQUESTS
(so the dump holds those requests and no others). What no category claims is `rest`, reported.

`--native LABEL GLOB`: replies (JSON files) of the same requests to a server run without
valgrind; their `timing_ms` (the server's own clocks) are summarised as a cross-check in time.

Prints the Markdown page (header, tables, findings); `--out` writes it there too. Exits 1 with
a message when a profile is missing, malformed or cannot be attributed.
"""

import argparse
import collections
import datetime
import glob
import json
import os
import re
import statistics
import subprocess
import sys

GOAL = 0.15  # issue 21: outside the graph runs ≤ 15 % of a request

# The functions each stage is measured by (demangled names as callgrind writes them).
PARSE = "tisa_server::http::request::parse"
PARSE_TENSOR = "tisa_server::http::request::parse_tensor"
PARSE_EGO = "tisa_server::http::request::parse_ego"
PARSE_SENSORS = "tisa_server::http::request::parse_sensors"
CHECK_SCENE = "tisa_server::inputs::scene::check_scene"
JSON_SYNTAX = "serde_json::de::from_trait"  # serde_json::from_slice::<IgnoredAny>: the syntax pass
JSON_TYPED = "serde_path_to_error::de::deserialize"  # the typed pass into request::Body
# `base64_f32_admitted` decodes and checks; `base64_f32` is it with the finite check (sweeps).
B64_F32 = ("tisa_server::http::json_fields::base64_f32", "tisa_server::http::json_fields::base64_f32_admitted")
B64_BYTES = "tisa_server::http::json_fields::base64_bytes"  # a camera image's bytes
# The base64 crate's decoder (its SIMD engine, or the scalar one), which `base64_f32` calls
# straight into the tensor's buffer.
B64_DECODE = re.compile(r"^<base64::engine::[\w:]+ as base64::engine::Engine>::internal_decode$")
PREPARE = "tisa_server::http::app::prepare"
# `prepare` renders through `inputs_until` (inlined into it, or a function of its own).
PREPARE_INPUTS = (PREPARE, "tisa_server::http::app::inputs_until")
RENDER = ("tisa_server::inputs::scene::render_scene_until", "tisa_server::inputs::scene::render_scene")
PLAN_REQUESTS = "tisa_server::planning::requests::plan_requests"
STACK = "tisa_runtime::encoding::EncoderInput::stack"
PLAN_LOOP = "tisa_runtime::planner::Planner::plan_scenes_observed"
CHOOSE = "tisa_core::sampling::Sampler::choose"
KINEMATICS = "tisa_core::kinematics::step"
ENCODE = re.compile(r"^<tisa_runtime::\w+::\w+ as tisa_runtime::runtime::Runtime>::encode$")
DECODER = re.compile(r"^<tisa_runtime::\w+::\w+ as tisa_runtime::runtime::Runtime>::decoder$")
STEP = re.compile(r"^<tisa_runtime::\w+::\w+ as tisa_runtime::runtime::StepDecoder>::step$")
GRAPH_RUN = ("tisa_runtime::tract::graph::TractGraph::run", "tisa_runtime::ort::graph::OrtGraph::run_with")
REPLY_JSON = "<axum::json::Json<T> as axum_core::response::into_response::IntoResponse>::into_response"
REPLY_NEW = "tisa_server::http::response::PlanReply::new"
TASK_POLL = "tokio::runtime::task::raw::poll"
BLOCKING_POOL = "tokio::runtime::blocking::pool::Inner::run"
BODY_READ = "http_body_util::collected::Collected<B>::to_bytes"
CONNECTION = "axum::serve::handle_connection::{{closure}}::{{closure}}"

# (key, name in the table, how it is measured: the page's mapping list)
CATEGORIES = [
    ("http", "HTTP: hyper, axum, tokio (outside the handler's stages)",
     "everything outside the tasks of tokio's blocking pool (where parsing, rendering and planning "
     "run: the arcs into `raw::poll` from `blocking::pool::Inner::run`), less the reply JSON: "
     "accepting, hyper's reading of the head and the body, routing and middleware, the handler's "
     "async glue, writing the reply, tokio's scheduling"),
    ("json", "JSON parse of the request (serde_json)",
     "`request::parse` less the calls it makes for tensors (`parse_tensor`), sensors, scene checks "
     "and `parse_ego`: its typed serde pass (`serde_path_to_error` over serde_json into "
     "`request::Body`; `deserialize` is inlined into it) and, where a request fails it, the "
     "syntax-only pass `serde_json::from_slice::<IgnoredAny>` that tells 400 from 422"),
    ("base64", "base64 decode",
     "the `base64` crate's decoder (`internal_decode` of its SIMD engine) as `json_fields::base64_f32` calls it "
     "into the tensor's buffer, and `json_fields::base64_bytes` for a camera image"),
    ("tensors", "tensor building and input checks",
     "`parse_tensor` and `base64_f32_admitted` less the decoder (the values' buffer and the range "
     "check, in one pass), `check_scene`, `parse_ego`; `app::prepare` less rendering (`encoder_input`: the "
     "request's encoder input); `EncoderInput::stack` in `plan_requests`; the runtime's `encode` "
     "less its graph run, its `decoder` (the encoding into the step graph's inputs) and each "
     "`step` less its graph run (tensors into and out of the runtime)"),
    ("render", "scene rendering (`scene` input)",
     "`inputs::scene::render_scene_until` (the LiDAR BEV, camera and status of the training sensor model)"),
    ("encoder", "encoder graph run",
     "the arcs from the runtime's `encode` into its graph run (`TractGraph::run` / `OrtGraph::run_with`)"),
    ("steps", "decoder step graph runs",
     "the arcs from the runtime's `StepDecoder::step` into its graph run"),
    ("sampling", "sampling / argmax and the kinematic update",
     "`Planner::plan_scenes_observed` (the plan loop; `decode` is inlined into it) less its calls "
     "of the runtime's `encode`, `decoder` and `step`: `Sampler::choose`, `kinematics::step`, "
     "the logits' finite check, the candidates, the selection"),
    ("reply", "reply JSON (building and serialising)",
     "`PlanReply::new` and `Json<PlanReply>::into_response` (serde_json serialisation)"),
    ("rest", "rest (unattributed)",
     "the total less all of the above: the blocking tasks' own glue (`plan_requests`, the "
     "closures, dropping the request)"),
]
GRAPH_KEYS = ("encoder", "steps")


class Failure(Exception):
    pass


class Profile:
    """One callgrind dump: own cost per function, inclusive cost and count per call arc."""

    def __init__(self, path):
        self.path = path
        self.own = collections.Counter()
        self.arcs = collections.Counter()  # (caller, callee) -> inclusive Ir
        self.calls = collections.Counter()  # (caller, callee) -> calls
        self.parse(path)
        self.into = collections.defaultdict(list)
        self.out = collections.defaultdict(list)
        for (caller, callee), cost in self.arcs.items():
            self.into[callee].append(caller)
            self.out[caller].append(callee)

    def parse(self, path):
        tables = {"fn": {}, "fl": {}, "ob": {}}
        table_of = {"fn": "fn", "cfn": "fn", "fl": "fl", "fi": "fl", "fe": "fl", "cfi": "fl",
                    "cfl": "fl", "ob": "ob", "cob": "ob"}
        fn = cfn = None
        pending = None  # the count of a `calls=` line, whose cost line follows
        positions, ir_at, totals = 1, None, None
        try:
            f = open(path, encoding="utf-8", errors="replace")
        except OSError as e:
            raise Failure(f"cannot read the profile {path}: {e}") from None
        with f:
            first = f.readline()
            if not first.startswith("# callgrind format") and not first.startswith("version:"):
                raise Failure(f"{path} is not a callgrind profile (first line {first.strip()!r})")
            for line in f:
                line = line.rstrip("\n")
                if not line:
                    continue
                c = line[0]
                if c.isdigit() or c in "+-*":
                    if ir_at is None:
                        raise Failure(f"{path}: cost lines before an `events:` line")
                    parts = line.split()
                    i = positions + ir_at
                    cost = int(parts[i]) if len(parts) > i else 0
                    if pending is not None:
                        self.arcs[(fn, cfn)] += cost
                        self.calls[(fn, cfn)] += pending
                        pending = None
                    else:
                        self.own[fn] += cost
                    continue
                key, eq, rest = line.partition("=")
                if eq and key in table_of:
                    m = re.match(r"\((\d+)\)(?:\s(.*))?$", rest)
                    if m:
                        t = tables[table_of[key]]
                        if m.group(2) is not None:
                            t[m.group(1)] = m.group(2)
                        if m.group(1) not in t:
                            raise Failure(f"{path}: name ({m.group(1)}) used before it is defined")
                        name = t[m.group(1)]
                    else:
                        name = rest
                    if key == "fn":
                        fn = name
                    elif key == "cfn":
                        cfn = name
                elif eq and key == "calls":
                    pending = int(rest.split()[0])
                elif line.startswith("positions:"):
                    positions = len(line.split()[1:])
                elif line.startswith("events:"):
                    events = line.split()[1:]
                    if "Ir" not in events:
                        raise Failure(f"{path}: no Ir among the events {events}")
                    ir_at = events.index("Ir")
                elif line.startswith("totals:"):
                    totals = int(line.split()[1 + (ir_at or 0)])
        if totals is None:
            raise Failure(f"{path} has no `totals:` line (a dump cut short?)")
        self.total = sum(self.own.values())
        if self.total != totals:
            raise Failure(f"{path}: the functions' own costs add up to {self.total}, the totals line says {totals}")

    def names(self, pattern):
        """Every function whose name is `pattern` (a string, a tuple of them, or a regex)."""
        known = set(self.own) | set(self.into)
        if isinstance(pattern, str):
            return [pattern] if pattern in known else []
        if isinstance(pattern, tuple):
            return [p for p in pattern if p in known]
        return sorted(n for n in known if pattern.match(n))

    def inclusive(self, pattern):
        """Inclusive Ir of the functions: the arcs into them from other functions."""
        return sum(self.arcs[(c, f)] for f in self.names(pattern) for c in self.into[f] if c != f)

    def count(self, pattern):
        return sum(self.calls[(c, f)] for f in self.names(pattern) for c in self.into[f] if c != f)

    def arc(self, callers, callees):
        """Inclusive Ir of the calls from `callers` to `callees` (patterns as for `names`)."""
        cs = set(self.names(callers))
        return sum(self.arcs[(c, f)] for f in self.names(callees) for c in self.into[f] if c in cs and c != f)

    def arc_count(self, callers, callees):
        cs = set(self.names(callers))
        return sum(self.calls[(c, f)] for f in self.names(callees) for c in self.into[f] if c in cs and c != f)

    def require(self, pattern, why):
        if not self.names(pattern) or self.inclusive(pattern) == 0:
            shown = pattern if isinstance(pattern, str) else getattr(pattern, "pattern", pattern)
            raise Failure(f"{self.path}: {shown} is not in the profile as a function of its own "
                          f"(inlined by the compiler?), so {why} cannot be measured; mark it "
                          f"#[inline(never)] or change the mapping in {os.path.basename(__file__)}")


def breakdown(p, inp, requests):
    """Ir of the whole dump per category (and the details), checked to add up."""
    for pattern, why in [(PARSE, "the request's parse"), (ENCODE, "the encoder"), (STEP, "the steps"),
                         (GRAPH_RUN, "the graph runs"), (PLAN_LOOP, "the plan loop"), (PREPARE, "the inputs"),
                         (REPLY_JSON, "the reply"), (TASK_POLL, "the blocking tasks")]:
        p.require(pattern, why)
    if inp == "features":
        for pattern, why in [(PARSE_TENSOR, "the tensor checks"), (B64_F32, "the f32 decode"),
                             (B64_DECODE, "the base64 decode")]:
            p.require(pattern, why)
    if inp == "scene":
        p.require(RENDER, "the scene's rendering")
        p.require(CHECK_SCENE, "the scene's checks")
    for pattern, what in [(PARSE, "request::parse"), (ENCODE, "the runtime's encode")]:
        n = p.count(pattern)
        if n != requests:
            raise Failure(f"{p.path}: {what} was called {n} times, not once for each of the {requests} "
                          f"requests: the dump does not hold exactly those requests")

    d = {}  # details, Ir of the whole dump
    parse = p.inclusive(PARSE)
    d["parse_tensor"] = p.arc(PARSE, PARSE_TENSOR)
    d["parse_sensors"] = p.arc(PARSE, PARSE_SENSORS)
    d["check_scene"] = p.arc(PARSE, CHECK_SCENE)
    d["parse_ego"] = p.arc(PARSE, PARSE_EGO)
    d["json_syntax"] = p.arc(PARSE, JSON_SYNTAX)
    d["json_typed"] = p.arc(PARSE, JSON_TYPED)
    json_ir = parse - d["parse_tensor"] - d["parse_sensors"] - d["check_scene"] - d["parse_ego"]
    d["json_glue"] = json_ir - d["json_syntax"] - d["json_typed"]
    b64 = p.arc(B64_F32, B64_DECODE) + p.inclusive(B64_BYTES)
    d["b64_f32"] = p.arc(PARSE_TENSOR, B64_F32) - p.arc(B64_F32, B64_DECODE)
    d["tensor_checks"] = d["parse_tensor"] - p.arc(PARSE_TENSOR, B64_F32)
    render = p.arc(PREPARE_INPUTS, RENDER)
    d["encoder_input"] = p.inclusive(PREPARE) - render
    d["stack"] = p.arc(PLAN_REQUESTS, STACK)
    enc_all, enc_graph = p.inclusive(ENCODE), p.arc(ENCODE, GRAPH_RUN)
    step_all, step_graph = p.inclusive(STEP), p.arc(STEP, GRAPH_RUN)
    d["encode_io"] = enc_all - enc_graph
    d["decoder_setup"] = p.arc(PLAN_LOOP, DECODER)
    d["step_io"] = step_all - step_graph
    tensors = (d["tensor_checks"] + d["b64_f32"] + d["check_scene"] + d["parse_ego"] + d["encoder_input"]
               + d["stack"] + d["encode_io"] + d["decoder_setup"] + d["step_io"])
    loop = p.inclusive(PLAN_LOOP)
    sampling = loop - p.arc(PLAN_LOOP, ENCODE) - d["decoder_setup"] - p.arc(PLAN_LOOP, STEP)
    d["choose"] = p.arc(PLAN_LOOP, CHOOSE)
    d["kinematics"] = p.arc(PLAN_LOOP, KINEMATICS)
    d["loop_own"] = sampling - d["choose"] - d["kinematics"]
    reply = p.inclusive(REPLY_JSON) + p.inclusive(REPLY_NEW)
    blocking = p.arc(BLOCKING_POOL, TASK_POLL)
    if blocking == 0:
        raise Failure(f"{p.path}: no task of tokio's blocking pool in the profile")
    http = p.total - blocking - reply
    d["body_read"] = p.inclusive(BODY_READ)
    d["connection"] = p.inclusive(CONNECTION) - d["body_read"] - p.inclusive(REPLY_JSON)
    d["http_other"] = http - d["body_read"] - d["connection"]
    d["step_calls"] = p.arc_count(PLAN_LOOP, STEP)
    c = {"http": http, "json": json_ir, "base64": b64, "tensors": tensors, "render": render,
         "encoder": enc_graph, "steps": step_graph, "sampling": sampling, "reply": reply}
    c["rest"] = p.total - sum(c.values())
    if c["rest"] < 0 or min(c.values()) < 0:
        bad = {k: v for k, v in c.items() if v < 0}
        raise Failure(f"{p.path}: the categories overlap (negative: {bad}); the mapping double-counts")
    return c, d


# --- the page ---------------------------------------------------------------------------------

DETAILS = [
    ("json", "json_syntax", "syntax pass: `serde_json::from_slice::<IgnoredAny>` (only to tell 400 from 422)"),
    ("json", "json_typed", "typed pass: `serde_path_to_error` over serde_json into `request::Body`"),
    ("json", "json_glue", "the rest of `request::parse`"),
    ("tensors", "b64_f32", "the values' buffer and the range check (`base64_f32_admitted` less its decode)"),
    ("tensors", "tensor_checks", "the shape check and the field's names (`parse_tensor`)"),
    ("tensors", "check_scene", "the scene's checks (`check_scene`)"),
    ("tensors", "encoder_input", "the request's encoder input (`prepare` → `encoder_input`: the BEV moved, the status built)"),
    ("tensors", "stack", "`EncoderInput::stack` (`plan_requests`: only for a batch of several requests)"),
    ("tensors", "encode_io", "into and out of the runtime's tensors around the encoder run"),
    ("tensors", "decoder_setup", "the decoder's setup (the encoding into the step graph's inputs)"),
    ("tensors", "step_io", "each step's tensors around its graph run, all steps"),
    ("sampling", "choose", "`Sampler::choose` (argmax and the log-probability over 8192 logits)"),
    ("sampling", "kinematics", "`kinematics::step`"),
    ("sampling", "loop_own", "the loop itself (the logits' finite check, the candidates, the selection)"),
    ("http", "body_read", "collecting the body (`http_body_util` `Collected::to_bytes`)"),
    ("http", "connection", "the rest of hyper's connection tasks (head, routing, middleware, writing)"),
    ("http", "http_other", "outside the connection tasks (accept loop, the compute task, tokio's scheduling)"),
]

CATEGORY_NAME = {k: name for k, name, _ in CATEGORIES}


def mir(x):
    return f"{x / 1e6:.3f} M"


def cell(x, total):
    return f"{mir(x)} ({100 * x / total:.1f} %)"


def machine():
    cores = os.cpu_count()
    model = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        version = subprocess.run(["valgrind", "--version"], capture_output=True, text=True).stdout.strip()
    except OSError:
        version = "valgrind (version unknown)"
    return cores, model, version


def cut_for(key, run):
    """What the largest cost outside the graphs points to, with this run's figures."""
    c, d, n, body = run["per"], run["per_details"], run["requests"], run["body_bytes"]
    if key == "base64":
        return (f"base64 decoding costs {c['base64'] / body:.1f} instructions per request byte (the "
                f"`base64` crate's SIMD engine, straight into the tensor's f32 buffer; the buffer "
                f"and the finite check are {mir(d['b64_f32'])} more): a binary body (raw "
                f"little-endian f32) would remove it")
    if key == "json":
        syntax = (f"the syntax-only pass `serde_json::from_slice::<IgnoredAny>` ({mir(d['json_syntax'])}) "
                  f"runs on every request to tell 400 from 422; running it only after the typed pass "
                  f"has failed removes it from every good request"
                  if d["json_syntax"] else
                  "it is read once (the syntax-only pass runs only for a request the typed pass refuses)")
        further = ("; a body without base64 text (binary tensors) is what would shrink it further"
                   if c["base64"] else "")
        return f"the typed pass over serde_json ({mir(d['json_typed'])}) is most of it; {syntax}{further}"
    if key == "tensors":
        return (f"the BEV is decoded into its buffer and range-checked in one pass "
                f"({mir(d['b64_f32'])}), moved into the encoder's input ({mir(d['encoder_input'])}) and "
                f"stacked only with other requests ({mir(d['stack'])}); what is left is the copy into and "
                f"out of the runtime's tensors around the encoder ({mir(d['encode_io'])}) and the steps "
                f"({mir(d['decoder_setup'] + d['step_io'])}): a runtime that took the request's buffer "
                f"as its input tensor would remove the first")
    if key == "render":
        return ("rendering the scene (`tisa_scenes::sensors::example::lidar_bev`: the training "
                "sensor model's LiDAR sweep and BEV) is the cost a `scene` request adds; it is the "
                "sensor model itself, so a cheaper sweep (fewer rays, or rasterising the boxes "
                "straight into the BEV) is the cut")
    if key == "sampling":
        return (f"`Sampler::choose` ({mir(d['choose'])}) computes the log-probability over all 8192 "
                f"logits at every step (an exp per logit) even for a greedy plan; and the logits' "
                f"finite check is a pass of its own ({mir(d['loop_own'])} in the loop)")
    if key == "http":
        return (f"hyper and axum: collecting the body costs {mir(d['body_read'])} (a copy of it), the "
                f"rest is hyper's connection handling and tokio's scheduling")
    if key == "reply":
        return "serialising the reply (serde_json over `PlanReply`)"
    return "not attributed to a stage: see the raw profile"


def native_summary(label, pattern):
    files = sorted(glob.glob(pattern))
    if not files:
        raise Failure(f"--native {label}: no reply files match {pattern}")
    rows = collections.defaultdict(list)
    for path in files:
        with open(path) as f:
            t = json.load(f)["timing_ms"]
        for k in ("decode", "features", "encoder", "steps_total", "sampling", "total"):
            rows[k].append(t[k])
        rows["outside"].append((t["total"] - t["encoder"] - t["steps_total"]) / t["total"])
    return label, len(files), {k: statistics.median(v) for k, v in rows.items()}


def render(args, runs, natives):
    cores, model, version = machine()
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    out = ["# Cost breakdown of one `POST /v1/plan` request (issue 21)", ""]
    took = f"; it took {args.seconds:.0f} s" if args.seconds else ""
    out.append(f"Written by `{args.command}` (the analysis: `bench/python/request_breakdown.py`) on {now}{took}. "
               f"Machine: {cores} cores (`os.cpu_count()`), {model}; {version}"
               + (f"; load average at the start {args.load} (1, 5 and 15 minutes: what else had the 2 cores)"
                  if args.load else "") + ".")
    out.append("")
    out.append(
        "**How.** `target/release/tisa-server` (the release build, `models/default`, its default workers; "
        "ORT with its default batching on, as `bench/RESULTS-python.md` serves it) runs under `valgrind "
        "--tool=callgrind --instr-atstart=no --dump-instr=no`: start-up, model loading and the warm-up "
        "requests run uninstrumented (`--instr-atstart=no`), then `callgrind_control -i on` and the "
        "profiled requests, one after the other, each on a new connection (curl), the `features` ones "
        "(`examples/plan_features.json`) then a dump, the `scene` ones (`examples/plan_scene.json`) then "
        "a dump. The figures are instructions executed (Ir) per request, all threads of the server "
        "together, user space only (the kernel's socket work is not in them). Instruction counts, not "
        "time, because they do not depend on what else the machine runs; what they do not show: a cache miss or a division counts as one instruction, and "
        "valgrind has no AVX-512, so under it tract, ONNX Runtime and the sampler take their AVX2/FMA "
        "code (this EPYC runs their AVX-512 kernels natively, fewer instructions in the graph runs: "
        "natively the share outside them is, if anything, larger). The server's own clocks, without "
        "valgrind, are the cross-check at the end.")
    out.append("")
    out.append("**How each category is measured** (inclusive instructions of the functions of this "
               "repository that wrap the stage, from the call arcs of the profile; the run fails if one "
               "of them is missing, e.g. inlined, or if the calls of `request::parse` and of `encode` "
               "are not one per profiled request):")
    out.append("")
    for _, name, how in CATEGORIES:
        out.append(f"- *{name}*: {how}.")
    out.append("")

    heads = [f"{r['label']} ({r['requests']} requests)" for r in runs]
    out.append("| category | " + " | ".join(heads) + " |")
    out.append("| --- |" + " ---: |" * len(runs))
    for key, name, _ in CATEGORIES:
        cells = []
        for r in runs:
            v = r["per"][key]
            cells.append("—" if key == "render" and r["input"] != "scene" else cell(v, r["total"]))
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    out.append("| **total per request** | " + " | ".join(f"**{mir(r['total'])}**" for r in runs) + " |")
    out.append("| graph runs (encoder + steps) | "
               + " | ".join(cell(r["graph"], r["total"]) for r in runs) + " |")
    out.append(f"| **outside the graph runs** (goal ≤ {GOAL * 100:.0f} %) | "
               + " | ".join(f"**{cell(r['outside'], r['total'])}**: {'met' if r['outside'] <= GOAL * r['total'] else 'missed'}"
                            for r in runs) + " |")
    out.append("")
    out.append("Where the instructions outside the graph runs go, in detail (per request, share of the request):")
    out.append("")
    out.append("| category | detail | " + " | ".join(r["label"] for r in runs) + " |")
    out.append("| --- | --- |" + " ---: |" * len(runs))
    for key, dkey, text in DETAILS:
        vals = [r["per_details"][dkey] for r in runs]
        if not any(vals):
            continue
        out.append(f"| {CATEGORY_NAME[key].split(' (')[0]} | {text} | "
                   + " | ".join(cell(v, r["total"]) if v else "—" for v, r in zip(vals, runs)) + " |")
    out.append("")
    steps = sorted({round(r["per_details"]["step_calls"]) for r in runs})
    out.append(f"Each plan ran {', '.join(map(str, steps))} decoder steps (calls of `StepDecoder::step` per request). "
               f"The raw profiles are in `target/profile-request/` (`callgrind_annotate --inclusive=yes` "
               f"reads them; its text is saved beside each).")
    out.append("")

    out.append("**What it shows.**")
    out.append("")
    for r in runs:
        outside = {k: r["per"][k] for k, _, _ in CATEGORIES if k not in GRAPH_KEYS and k != "rest"}
        ranked = sorted(outside, key=outside.get, reverse=True)
        top = ranked[0]
        share = r["outside"] / r["total"]
        verdict = "meets" if share <= GOAL else "misses"
        out.append(
            f"- *{r['label']}*: {mir(r['total'])} instructions per request, {share * 100:.1f} % of them "
            f"outside the graph runs: it {verdict} the goal of {GOAL * 100:.0f} %. Outside the graphs, by size: "
            + ", ".join(f"{CATEGORY_NAME[k].split(' (')[0]} {100 * outside[k] / r['total']:.1f} %" for k in ranked[:4])
            + f"; unattributed {100 * r['per']['rest'] / r['total']:.2f} %. The largest, "
            f"{CATEGORY_NAME[top].split(' (')[0]}: {cut_for(top, r)}.")
        if top == "render":
            # A scene's own cost is its rendering; the next largest is the one the other inputs share.
            nxt = ranked[1]
            out.append(f"  Next, {CATEGORY_NAME[nxt].split(' (')[0]}: {cut_for(nxt, r)}.")
    out.append("")

    if natives:
        out.append("**Cross-check in time** (the same requests to the same binary without valgrind, "
                   "the server's own `timing_ms`, median ms over the replies; a time depends on what else "
                   "the machine runs, so indicative only. `decode` is `request::parse`, `features` the encoder input "
                   "(and a scene's rendering), `encoder` includes the copies into the runtime and the "
                   "decoder's setup, `total` runs from the handler's start to the plan's reply, without "
                   "reading the head nor serialising the reply):")
        out.append("")
        out.append("| server, input | replies | decode | features | encoder | steps | sampling | total | outside the encoder and steps |")
        out.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        for label, n, m in natives:
            out.append(f"| {label} | {n} | {m['decode']:.2f} | {m['features']:.2f} | {m['encoder']:.2f} | "
                       f"{m['steps_total']:.2f} | {m['sampling']:.2f} | {m['total']:.2f} | {100 * m['outside']:.1f} % |")
        out.append("")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", nargs=6, action="append", required=True,
                    metavar=("LABEL", "RUNTIME", "INPUT", "BODY", "REQUESTS", "PROFILE"))
    ap.add_argument("--native", nargs=2, action="append", default=[], metavar=("LABEL", "GLOB"))
    ap.add_argument("--command", default="scripts/profile-request")
    ap.add_argument("--seconds", type=float, default=0.0, help="how long the profiling took")
    ap.add_argument("--load", default="", help="the load average when it started")
    ap.add_argument("--out")
    args = ap.parse_args()
    try:
        runs = []
        for label, runtime, inp, body, requests, path in args.run:
            if inp not in ("features", "scene"):
                raise Failure(f"--run {label}: INPUT must be features or scene, not {inp!r}")
            n = int(requests)
            if n < 1:
                raise Failure(f"--run {label}: REQUESTS must be ≥ 1")
            p = Profile(path)
            c, d = breakdown(p, inp, n)
            per = {k: v / n for k, v in c.items()}
            total = p.total / n
            graph = per["encoder"] + per["steps"]
            runs.append({"label": label, "runtime": runtime, "input": inp, "requests": n, "per": per,
                         "per_details": {k: v / n for k, v in d.items()}, "total": total, "graph": graph,
                         "outside": total - graph, "body_bytes": os.path.getsize(body)})
        natives = [native_summary(label, pattern) for label, pattern in args.native]
    except (Failure, OSError, ValueError, KeyError) as e:
        print(f"FAIL {e}", file=sys.stderr)
        return 1
    page = render(args, runs, natives)
    print(page)
    if args.out:
        with open(args.out, "w") as f:
            f.write(page + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
