#!/usr/bin/env python3
"""Side by side under load: `tisa-server --runtime tract`, `tisa-server --runtime ort` (batching
on, its default with ort) and the Python reference server (issue #21). Standard library only.

    .venv/bin/python bench/python/compare_servers.py [--model models/default] [--duration-s 30]
        [--rounds 2] [--concurrency 16] [--python-threads 1] [--out FILE] [--json]

Each round starts the three servers one after the other, in the order tract, ort, python, never
two at once (they would share the cores), each on an ephemeral loopback port read from its
`listening on http://HOST:PORT` line. Once /healthz answers 200 and a few warm-up plans of
examples/plan_features.json came back 200, the project's load client drives it:

    target/release/tisa-load --addr 127.0.0.1:PORT --concurrency C --duration-s D
        --body examples/plan_features.json --json

(the same client for all three; it opens a new connection per request). The server's CPU time
(utime + stime of /proc/PID/stat: the whole process, all its threads, also those that ended) is
read just before and just after the load; plans per server CPU-second = ok plans / those seconds.
The load client's own CPU is not in it (it is another process); it is reported in the JSON as
`client_cpu_s`. The server is stopped before the next one starts.

Prints a markdown table (server | round | plans/s | plans per server CPU-second | p50 ms | p99 ms
| errors), the ratios to the reference, and a line with the machine (nproc, CPU model) and the load
average before the run: the client and each server share the machine's cores. `--out` writes the
same there; `--json` prints one JSON object as the last line. Exits 1 with a message when a server
does not come up, a warm-up plan fails or a load run has any error; every server it started is
stopped, also on failure, Ctrl-C or SIGTERM.
"""

import argparse
import json
import os
import resource
import signal
import subprocess
import sys

from serving import ROOT, Failure, Server

EXAMPLE = os.path.join(ROOT, "examples", "plan_features.json")
WARMUP_PLANS = 5
START_TIMEOUT_S = 120


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def children_cpu_seconds():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_load(args, server):
    """tisa-load against the server: (its JSON report, server CPU s, client CPU s)."""
    cmd = [args.load, "--addr", f"127.0.0.1:{server.port}", "--concurrency", str(args.concurrency),
           "--duration-s", f"{args.duration_s:g}", "--body", EXAMPLE, "--json"]
    # Only tisa-load is reaped while it runs (the server is not), so the children's rusage delta
    # is the client's CPU.
    client0 = children_cpu_seconds()
    cpu0 = server.cpu_seconds()
    p = subprocess.run(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                       timeout=args.duration_s + 180)
    cpu1 = server.cpu_seconds()
    client = children_cpu_seconds() - client0
    out = p.stdout.strip().splitlines()
    if p.returncode != 0 or not out:
        raise Failure(f"tisa-load against {server.name} exited with {p.returncode}:\n"
                      f"  {p.stderr.strip()}\n  {p.stdout.strip()}")
    try:
        report = json.loads(out[-1])
    except ValueError:
        raise Failure(f"tisa-load's last line is not JSON: {out[-1]!r}") from None
    errors = report["failed"]  # tisa-load's `failed` already counts the transport errors
    if errors or report["transport_errors"] or report["ok"] == 0:
        summary = out[-2] if len(out) > 1 else ""
        raise Failure(f"the load run against {server.name} had {report['failed']} failed requests "
                      f"({report['transport_errors']} transport errors), {report['ok']} ok, "
                      f"statuses {report['statuses']}:\n  {summary}")
    return report, cpu1 - cpu0, client


# --- the run --------------------------------------------------------------------------------


def server_specs(args):
    """(key, name in the table, command) in the order each round runs them."""
    addr = ["--addr", "127.0.0.1:0"]
    return [
        ("tract", "`tisa-server` tract",
         [args.server, "--model", args.model, "--runtime", "tract"] + addr),
        ("ort", "`tisa-server` ORT (batching on)",
         [args.server, "--model", args.model, "--runtime", "ort"] + addr),
        ("python", f"Python + onnxruntime ({args.python_threads} intra-op thread"
                   f"{'s' if args.python_threads != 1 else ''})",
         [sys.executable, args.reference, "--model", args.model, "--threads", str(args.python_threads)] + addr),
    ]


def ort_dylib():
    if os.environ.get("ORT_DYLIB_PATH"):
        return os.environ["ORT_DYLIB_PATH"]
    p = subprocess.run([os.path.join(ROOT, "scripts", "python-env")], cwd=ROOT, capture_output=True, text=True)
    lib = p.stdout.strip().splitlines()[-1] if p.stdout.strip() else ""
    if p.returncode != 0 or not os.path.isfile(lib):
        raise Failure(f"scripts/python-env did not give libonnxruntime (exit {p.returncode}):\n  {p.stderr.strip()}")
    return lib


def machine():
    try:
        cores = int(subprocess.run(["nproc"], capture_output=True, text=True, check=True).stdout)
    except (OSError, ValueError, subprocess.CalledProcessError):
        cores = len(os.sched_getaffinity(0))
    model = "unknown CPU"
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    with open("/proc/loadavg") as f:
        load = " ".join(f.read().split()[:3])
    return cores, model, load


def render(args, rows, cores, model, load):
    lines = ["| server | round | plans/s | plans per server CPU-second | p50 ms | p99 ms | errors |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['round']} | {r['throughput']:.1f} | {r['plans_per_cpu_s']:.1f} "
                     f"| {r['p50_ms']:.2f} | {r['p99_ms']:.2f} | {r['errors']} |")
    lines.append("")
    mean = {}
    for key in ("tract", "ort", "python"):
        got = [r["plans_per_cpu_s"] for r in rows if r["key"] == key]
        if got:
            mean[key] = sum(got) / len(got)
    if "python" in mean and mean["python"] > 0:
        ratio = ", ".join(f"{k} {mean[k] / mean['python']:.2f}×" for k in ("tract", "ort") if k in mean)
        lines.append(f"Plans per server CPU-second, mean of the rounds, over the Python reference's: {ratio}.")
        lines.append("")
    lines.append(
        f"Machine: {cores} cores (`nproc`), {model}; load average before the run {load}. The load "
        f"client (`tisa-load`, {args.concurrency} threads, a new connection per request, "
        f"{args.duration_s:g} s per run on examples/plan_features.json) and each server share these "
        f"{cores} cores; the servers ran one at a time, each warmed up with {WARMUP_PLANS} plans, "
        f"in the order tract, ORT, Python each round. `tisa-server` with its default workers (the "
        f"CPU count) and 1 intra-op thread; errors are failed requests, transport errors included.")
    return "\n".join(lines), mean


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=os.path.join(ROOT, "models", "default"))
    ap.add_argument("--duration-s", type=float, default=30.0, help="seconds of load per server and round")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--concurrency", type=int, default=16, help="tisa-load client threads")
    ap.add_argument("--python-threads", type=int, default=1, help="onnxruntime intra-op threads of the reference")
    ap.add_argument("--out", help="also write the table to this file")
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    ap.add_argument("--server", default=os.path.join(ROOT, "target", "release", "tisa-server"))
    ap.add_argument("--load", default=os.path.join(ROOT, "target", "release", "tisa-load"))
    ap.add_argument("--reference", default=os.path.join(ROOT, "bench", "python", "reference_server.py"))
    args = ap.parse_args()
    if args.rounds < 1 or args.concurrency < 1 or not args.duration_s > 0 or args.python_threads < 1:
        ap.error("--rounds, --concurrency and --python-threads must be ≥ 1 and --duration-s > 0")
    args.model = os.path.abspath(args.model)
    for what, path in (("model", os.path.join(args.model, "manifest.json")), ("server", args.server),
                       ("load client", args.load), ("reference", args.reference), ("example", EXAMPLE)):
        if not os.path.isfile(path):
            print(f"FAIL the {what} {path} is missing", file=sys.stderr)
            return 1

    # SIGTERM and SIGHUP stop the servers as Ctrl-C does (unless the caller ignores them: nohup).
    def interrupted(signum, _frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        if signal.getsignal(sig) != signal.SIG_IGN:
            signal.signal(sig, interrupted)

    cores, model, load = machine()
    with open(EXAMPLE, "rb") as f:
        body = f.read()
    rows, server = [], None
    try:
        env = {**os.environ, "ORT_DYLIB_PATH": ort_dylib(), "RUST_BACKTRACE": "0", "RUST_LIB_BACKTRACE": "0"}
        for rnd in range(1, args.rounds + 1):
            for key, name, cmd in server_specs(args):
                log(f"== round {rnd}: {name}")
                server = Server(name, cmd, env)
                server.wait_ready(START_TIMEOUT_S)
                if key == "ort" and any("not batching" in line for line in server.lines):
                    server.fail("started without batching (its start-up probe turned it off)")
                server.warm_up(body, WARMUP_PLANS)
                report, cpu, client = run_load(args, server)
                server.stop()
                server = None
                if cpu <= 0:
                    raise Failure(f"{name}: no server CPU time was counted over {report['seconds']:.1f} s")
                row = {"key": key, "name": name, "round": rnd, "ok": report["ok"], "errors": report["failed"],
                       "transport_errors": report["transport_errors"], "seconds": report["seconds"],
                       "throughput": report["throughput"], "p50_ms": report["p50_ms"], "p95_ms": report["p95_ms"],
                       "p99_ms": report["p99_ms"], "statuses": report["statuses"], "mean_batch": report["mean_batch"],
                       "server_cpu_s": cpu, "client_cpu_s": client, "plans_per_cpu_s": report["ok"] / cpu}
                rows.append(row)
                log(f"   {row['ok']} ok in {row['seconds']:.1f} s, {row['throughput']:.1f} plans/s; server CPU "
                    f"{cpu:.2f} s ({row['plans_per_cpu_s']:.1f} plans/CPU-s), client CPU {client:.2f} s"
                    + (f", mean batch {row['mean_batch']:.2f}" if row["mean_batch"] else ""))
                if cpu > cores * report["seconds"] * 1.1 + 0.1:
                    raise Failure(f"{name}: {cpu:.2f} CPU s in {report['seconds']:.2f} s is more than "
                                  f"{cores} cores can give: the reading is wrong")
    except Failure as e:
        print(f"FAIL {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        print(f"FAIL interrupted ({str(e) or 'SIGINT'}): servers stopped, nothing written", file=sys.stderr)
        return 130
    except subprocess.TimeoutExpired as e:
        print(f"FAIL {e}", file=sys.stderr)
        return 1
    finally:
        if server is not None:
            server.stop()

    table, mean = render(args, rows, cores, model, load)
    print(table)
    if args.out:
        with open(args.out, "w") as f:
            f.write("# Serving efficiency: tisa-server (tract, ORT) and the Python reference\n\n")
            f.write("Written by `bench/python/compare_servers.py` (issue #21).\n\n")
            f.write(table + "\n")
        log(f"wrote {args.out}")
    if args.json:
        print(json.dumps({"model": args.model, "concurrency": args.concurrency, "duration_s": args.duration_s,
                          "rounds": args.rounds, "python_threads": args.python_threads, "nproc": cores,
                          "cpu_model": model, "loadavg_before": load, "rows": rows,
                          "mean_plans_per_cpu_s": mean}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
