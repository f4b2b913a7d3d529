"""Runs the Rust `graph_probe` test node and collects the JSON lines it prints.

graph_probe prints one JSON object per line on stdout (`{"event": "ready", ...}`,
`received`, `call_result`, `call_error`, `shutdown`); a reader thread parses them so a test
can wait for an event while it spins its own DDS peer. stderr goes to a file that failure
messages quote, so a crash of the node is visible in the test report.
"""

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]


def graph_probe_exe() -> Path:
    """The graph_probe binary: $AGENT_DRIVER_BIN_DIR, else the patched-RustDDS debug build."""
    bin_dir = os.environ.get("AGENT_DRIVER_BIN_DIR") or str(REPO / "target" / "rustdds-patched" / "debug")
    return Path(bin_dir) / "graph_probe"


class GraphProbe:
    """One graph_probe process; use as a context manager so it is always stopped."""

    def __init__(self, ros_args=(), *, domain_id, rmw=None, log_dir, tag="graph_probe", extra_env=None):
        self.argv = [str(graph_probe_exe())]
        if ros_args:
            self.argv += ["--ros-args", *ros_args]
        self.env = dict(os.environ)
        self.env["ROS_DOMAIN_ID"] = str(domain_id)
        # RMW_IMPLEMENTATION picks the service wire mapping; unset means the Fast DDS one.
        self.env.pop("RMW_IMPLEMENTATION", None)
        if rmw:
            self.env["RMW_IMPLEMENTATION"] = rmw
        self.env.setdefault("RUST_LOG", "info")
        if extra_env:
            self.env.update(extra_env)
        self.stderr_path = Path(log_dir) / f"{tag}.stderr"
        self.events = []
        self.other_lines = []
        self._cond = threading.Condition()
        self._proc = None
        self._reader = None
        self.returncode = None

    # ------------------------------------------------------------------ lifecycle

    def start(self):
        exe = Path(self.argv[0])
        if not exe.is_file():
            raise AssertionError(
                f"{exe} does not exist; build it with "
                "launch_scripts/cargo_patched.sh build -p agent_driver_graph_probe "
                "(or point AGENT_DRIVER_BIN_DIR at its directory)"
            )
        self._stderr = open(self.stderr_path, "wb")
        self._proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            env=self.env,
        )
        self._reader = threading.Thread(target=self._read_stdout, daemon=True)
        self._reader.start()
        return self

    def _read_stdout(self):
        for raw in self._proc.stdout:
            line = raw.decode("utf-8", "replace").strip()
            if not line:
                continue
            try:
                event = json.loads(line)
            except ValueError:
                event = None
            with self._cond:
                if isinstance(event, dict):
                    event["_t"] = time.monotonic()
                    self.events.append(event)
                else:
                    self.other_lines.append(line)
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def stop(self, sig=signal.SIGINT, timeout=10.0):
        """Stops the node with `sig`; returns its exit status (killed: negative)."""
        if self._proc is None:
            return None
        if self._proc.poll() is None:
            self._proc.send_signal(sig)
            try:
                self._proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(5)
        if self._reader is not None:
            self._reader.join(5)
        self._stderr.close()
        self.returncode = self._proc.returncode
        return self.returncode

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
        return False

    @property
    def pid(self):
        return self._proc.pid

    def alive(self):
        return self._proc is not None and self._proc.poll() is None

    # ------------------------------------------------------------------ events

    def matching(self, event=None, pred=None):
        with self._cond:
            return [
                e for e in self.events
                if (event is None or e.get("event") == event) and (pred is None or pred(e))
            ]

    def wait_for(self, event, pred=None, timeout=15.0, count=1, spin=None):
        """Waits until `count` events named `event` (and matching `pred`) were printed.

        `spin`, when given, is called repeatedly instead of sleeping, so a test can keep its
        own executor running while it waits (e.g. to serve a service the node calls).
        """
        deadline = time.monotonic() + timeout
        while True:
            found = self.matching(event, pred)
            if len(found) >= count:
                return found[count - 1] if count == 1 else found[:count]
            now = time.monotonic()
            if now >= deadline or not self.alive() and len(self.matching(event, pred)) < count:
                raise AssertionError(
                    f"graph_probe: waited {timeout:.1f} s for {count} x {event!r}, got {len(found)}"
                    f"{'' if self.alive() else f' (process exited with {self._proc.poll()})'}\n"
                    + self.describe()
                )
            if spin is not None:
                spin()
            else:
                with self._cond:
                    self._cond.wait(min(0.1, deadline - now))

    def describe(self, max_events=15):
        """A short diagnostic: the last events and the tail of stderr."""
        with self._cond:
            tail = [{k: v for k, v in e.items() if k != "_t"} for e in self.events[-max_events:]]
            other = self.other_lines[-5:]
        try:
            err = self.stderr_path.read_bytes()[-3000:].decode("utf-8", "replace")
        except OSError:
            err = "(no stderr file)"
        return (
            f"argv: {self.argv}\nlast events: {json.dumps(tail)[:4000]}\n"
            f"non-JSON stdout: {other}\nstderr tail ({self.stderr_path}):\n{err}"
        )
