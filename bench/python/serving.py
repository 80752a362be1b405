"""A server process for the benchmark scripts of bench/python: started with its command, its
`listening on http://HOST:PORT` line read from its output, waited for until /healthz answers,
warmed up, its CPU time read from /proc, stopped. Standard library only; Linux."""

import os
import re
import subprocess
import threading
import time
import urllib.error
import urllib.request

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
CLK_TCK = os.sysconf("SC_CLK_TCK")


class Failure(Exception):
    pass


class Server:
    """A server process whose stdout is read for its `listening on http://HOST:PORT` line."""

    def __init__(self, name, cmd, env=None):
        # The error, not a backtrace, when a Rust server fails to start.
        env = env or {**os.environ, "RUST_BACKTRACE": "0", "RUST_LIB_BACKTRACE": "0"}
        self.name, self.url, self.port, self.lines = name, None, None, []
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.ready = threading.Event()
        threading.Thread(target=self.read_output, daemon=True).start()

    def read_output(self):
        for line in self.proc.stdout:
            line = re.sub(r"\x1b\[[0-9;]*m", "", line.rstrip())
            self.lines.append(line)
            found = re.search(r"listening on (http://([0-9.]+):([0-9]+))", line)
            if found and self.url is None:
                self.url, self.port = found.group(1), int(found.group(3))
                self.ready.set()
        self.ready.set()

    def tail(self, n=10):
        return "\n  ".join(self.lines[-n:]) or "(no output)"

    def fail(self, why):
        raise Failure(f"{self.name} {why}; its last output:\n  {self.tail()}")

    def check_alive(self):
        code = self.proc.poll()
        if code is not None:
            self.fail(f"exited with {code}")

    def wait_ready(self, timeout):
        """Waits for the listening line, then for GET /healthz to answer 200."""
        deadline = time.monotonic() + timeout
        if not self.ready.wait(timeout) or self.url is None:
            try:
                self.proc.wait(1)
            except subprocess.TimeoutExpired:
                pass
            code = self.proc.poll()
            self.fail(f"exited with {code} before listening" if code is not None
                      else f"did not listen within {timeout} s")
        last = None
        while time.monotonic() < deadline:
            self.check_alive()
            try:
                with urllib.request.urlopen(self.url + "/healthz", timeout=10) as r:
                    if r.status == 200:
                        return
                    last = f"status {r.status}"
            except urllib.error.HTTPError as e:
                last = f"status {e.code}"
            except OSError as e:
                last = str(e)
            time.sleep(0.2)
        self.fail(f"/healthz did not answer 200 within {timeout} s (last: {last})")

    def warm_up(self, body, n):
        for i in range(n):
            req = urllib.request.Request(self.url + "/v1/plan", data=body,
                                         headers={"content-type": "application/json"})
            try:
                with urllib.request.urlopen(req, timeout=60) as r:
                    status, raw = r.status, r.read()
            except urllib.error.HTTPError as e:
                status, raw = e.code, e.read()
            except OSError as e:
                self.fail(f"warm-up plan {i + 1} failed: {e}")
            if status != 200:
                self.fail(f"warm-up plan {i + 1} answered {status}: {raw[:300]!r}")

    def cpu_seconds(self):
        """utime + stime of the whole process (all threads, live and ended), seconds."""
        self.check_alive()
        with open(f"/proc/{self.proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        # utime and stime are fields 14 and 15 of stat; after the ")" they are the 12th and 13th.
        return (int(fields[11]) + int(fields[12])) / CLK_TCK

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
