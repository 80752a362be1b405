#!/usr/bin/env python3
"""What `tisa-server` costs under hostile load, measured from outside (issue "The server under
hostile input"): the peak RSS of one large request, and whether the CPU returns to idle once a
burst of maximum-cost requests is abandoned. Standard library only; Linux (/proc).

    bench/python/server_stress.py --pid PID --addr 127.0.0.1:8080 --timeout-ms 2000 [--json]

The server must already run (scripts/server-stress starts one). Bodies are built from
examples/: a `sensors` request of N LiDAR points per sweep (10 MiB, and the largest body the
server's limits accept), and a `scene` request with the agents of examples/plan_scene.json
repeated up to the server's `max_agents` (rendering it is the most expensive thing a request
can ask) with the most samples, each scored against it.
"""
import argparse
import base64
import copy
import http.client
import json
import os
import random
import struct
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLES = os.path.join(HERE, "..", "..", "examples")
CLK_TCK = os.sysconf("SC_CLK_TCK")


def status_kb(pid, key):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    raise KeyError(key)


def cpu_seconds(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    # utime and stime are fields 14 and 15 of stat; after the ")" they are the 12th and 13th.
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def post(addr, body, timeout=120):
    host, port = addr.split(":")
    conn = http.client.HTTPConnection(host, int(port), timeout=timeout)
    try:
        conn.request("POST", "/v1/plan", body=body, headers={"content-type": "application/json"})
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


def sweep(n, rng):
    # x, y, z, intensity as little-endian f32, inside the BEV's ±32 m.
    raw = bytearray()
    for _ in range(n):
        raw += struct.pack("<4f", rng.uniform(-32, 32), rng.uniform(-32, 32), rng.uniform(-1, 2), rng.uniform(0, 1))
    return base64.b64encode(bytes(raw)).decode()


def sensors_body(points, rng):
    example = json.load(open(os.path.join(EXAMPLES, "plan_sensors.json")))
    one = {"points": sweep(points, rng), "shape": [points, 4]}
    example["sensors"] = {"lidar": one, "past_lidar": one}
    return json.dumps(example).encode()


def crowded_scene_body(agents, samples):
    """The costliest request: a scene of `agents` road users, `samples` candidates, each scored."""
    example = json.load(open(os.path.join(EXAMPLES, "plan_scene.json")))
    example.update({"samples": samples, "seed": 7, "select": "score"})
    scene = example["scene"]
    seed = scene["agents"]
    crowd = []
    for i in range(agents):
        a = copy.deepcopy(seed[i % len(seed)])
        a["id"] = 10_000 + i
        dx, dy = 2.5 * (i // len(seed)), 1.5 * (i // len(seed))
        for state in a.get("history", []):
            state["pose"]["x"] += dx
            state["pose"]["y"] += dy
        if "state" in a:
            a["state"]["pose"]["x"] += dx
            a["state"]["pose"]["y"] += dy
        crowd.append(a)
    scene["agents"] = crowd
    return json.dumps(example).encode()


def peak_rss(pid, addr, body):
    """VmHWM is the process's peak; reset it (Linux: write 5 to clear_refs) before the request."""
    try:
        with open(f"/proc/{pid}/clear_refs", "w") as f:
            f.write("5")
    except OSError as e:
        sys.exit(f"cannot reset the peak RSS of {pid}: {e} (run as the server's user)")
    before = status_kb(pid, "VmRSS")
    status, reply = post(addr, body)
    peak = status_kb(pid, "VmHWM")
    return status, before, peak, reply


def burst_then_idle(pid, addr, body, clients, seconds, deadline_s):
    """`clients` threads send `body` back to back for `seconds`, then drop their connections
    mid-request; returns how long after that the server's CPU stayed below 2 % of a core over
    100 ms windows, and how many answers came back by status."""
    stop = threading.Event()
    answers = {}
    lock = threading.Lock()

    def client():
        host, port = addr.split(":")
        while not stop.is_set():
            conn = http.client.HTTPConnection(host, int(port), timeout=0.5)
            try:
                conn.request("POST", "/v1/plan", body=body, headers={"content-type": "application/json"})
                while not stop.is_set():
                    try:
                        r = conn.getresponse()
                        r.read()
                        with lock:
                            answers[r.status] = answers.get(r.status, 0) + 1
                        break
                    except TimeoutError:
                        continue
            except OSError:
                pass
            finally:
                conn.close()

    threads = [threading.Thread(target=client) for _ in range(clients)]
    for t in threads:
        t.start()
    time.sleep(seconds)
    stop.set()
    stopped = time.monotonic()
    for t in threads:
        t.join()
    window = 0.1
    last = cpu_seconds(pid)
    quiet_since = None
    while time.monotonic() - stopped < deadline_s + 10:
        time.sleep(window)
        now = cpu_seconds(pid)
        busy = (now - last) / window
        last = now
        if busy < 0.02:
            quiet_since = quiet_since or time.monotonic()
            if time.monotonic() - quiet_since >= 1.0:
                return quiet_since - stopped, answers
        else:
            quiet_since = None
    return None, answers


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pid", type=int, required=True)
    ap.add_argument("--addr", default="127.0.0.1:8080")
    ap.add_argument("--timeout-ms", type=int, required=True, help="the server's --timeout-ms")
    ap.add_argument("--max-points", type=int, default=500_000, help="the server's max_points")
    ap.add_argument("--max-agents", type=int, default=256, help="the server's max_agents")
    ap.add_argument("--max-samples", type=int, default=256, help="the server's max_samples")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rng = random.Random(0)
    out = {"pid": args.pid}
    # Warm: one small plan, so that what follows measures the request and not start-up.
    status, _ = post(args.addr, open(os.path.join(EXAMPLES, "plan_scene.json"), "rb").read())
    assert status == 200, status
    out["idle_rss_mb"] = status_kb(args.pid, "VmRSS") / 1024
    rows = []
    ten_mib_points = (10 << 20) * 3 // 4 // 16 // 2  # two sweeps of base64 f32 × 4
    for name, points in [("10 MiB", ten_mib_points), ("maximum", args.max_points)]:
        body = sensors_body(points, rng)
        status, before, peak, reply = peak_rss(args.pid, args.addr, body)
        body_mb = len(body) / 2**20
        rows.append({
            "body": name,
            "body_mb": round(body_mb, 2),
            "points_per_sweep": points,
            "status": status,
            "rss_before_mb": round(before / 1024, 1),
            "peak_rss_mb": round(peak / 1024, 1),
            "request_peak_mb": round((peak - before) / 1024, 1),
            "ratio_to_body": round((peak - before) / 1024 / body_mb, 2),
        })
    out["peak_rss"] = rows
    crowd = crowded_scene_body(args.max_agents, args.max_samples)
    t0 = time.monotonic()
    status, _ = post(args.addr, crowd)
    out["crowded_scene"] = {
        "agents": args.max_agents,
        "samples": args.max_samples,
        "status": status,
        "seconds": round(time.monotonic() - t0, 3),
    }
    deadline = args.timeout_ms / 1000
    idle_after, answers = burst_then_idle(args.pid, args.addr, crowd, clients=8, seconds=5, deadline_s=deadline)
    out["burst"] = {
        "clients": 8,
        "seconds": 5,
        "request": f"scene with {args.max_agents} agents, {args.max_samples} samples scored",
        "answers": answers,
        "deadline_s": deadline,
        "idle_after_s": None if idle_after is None else round(idle_after, 2),
        "within_deadline_plus_1s": idle_after is not None and idle_after <= deadline + 1,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"idle RSS {out['idle_rss_mb']:.0f} MB")
        print("| body | size (MiB) | status | RSS before (MB) | peak (MB) | the request's peak (MB) | × body |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        for r in rows:
            print(f"| {r['body']} | {r['body_mb']} | {r['status']} | {r['rss_before_mb']} | {r['peak_rss_mb']} | {r['request_peak_mb']} | {r['ratio_to_body']} |")
        c = out["crowded_scene"]
        print(f"a scene of {c['agents']} agents, {c['samples']} samples scored: {c['status']} in {c['seconds']} s")
        b = out["burst"]
        print(f"burst of {b['clients']} clients × {b['seconds']} s of it, dropped: answers {b['answers']}; CPU idle "
              f"{b['idle_after_s']} s after (deadline {b['deadline_s']} s; within deadline + 1 s: {b['within_deadline_plus_1s']})")


if __name__ == "__main__":
    main()
