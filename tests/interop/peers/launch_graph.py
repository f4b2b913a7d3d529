"""One `agent_driver launch` of the seven nodes, watched by fresh rclpy processes.

Used by tests/interop/test_launch_graph.py and tests/bench/launch_graph_rates.py.
`run_launch` starts rclpy watchers (peers/graph_watcher.py) in three orders relative to
the launcher:

  before    1 s before the launcher
  together  within 0.5 s of the launcher (0.0 to 0.3 s after it)
  after     1 s after the graph is ready

The graph is "ready" when every node has logged `node started node=/<name>` and
memory_service, tool_server and planner have logged their `<name> ready` line (the
time the launcher's output shows the last of them, polled every 20 ms). A watcher's
latency is the time from the later of its own start and the graph's readiness to the
moment it saw everything in EXPECTATION (negative when it saw the graph before the
last ready line). SIGINT then stops the launch; its exit code and output are returned.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

PEERS = Path(__file__).resolve().parent
REPO = PEERS.parents[2]
NODES = ["memory_service", "tool_server", "detection_adapter", "prediction_adapter",
         "occupancy_adapter", "map_adapter", "planner"]
READY_LINES = {"memory_service": "memory_service ready", "tool_server": "tool_server ready",
               "planner": "planner ready"}
ORDERS = ("before", "together", "after")
ANSI = re.compile(r"\x1b\[[0-9;]*m")

_PARAM_SERVICES = ["describe_parameters", "get_parameter_types", "get_parameters",
                   "list_parameters", "set_parameters", "set_parameters_atomically"]
_COMMON_PUBS = ["/parameter_events", "/rosout"]
_WORLD = ["/agent_driver/world/detections", "/agent_driver/world/map",
          "/agent_driver/world/occupancy", "/agent_driver/world/predictions"]


def _node(name, pubs=(), subs=(), services=(), params=()):
    return {"publishers": _COMMON_PUBS + list(pubs), "subscribers": list(subs),
            "services": list(services) + [f"/{name}/{s}" for s in _PARAM_SERVICES],
            "parameters": ["use_sim_time", *params]}


def _adapter(name, inp, out):
    return _node(name, pubs=[out, "/diagnostics"], subs=[inp], params=["input_topic", "output_topic"])


# What each node shows in rclpy's graph (names as in params/*.yaml and docs/architecture.md).
EXPECTATION = {
    "memory_service": _node("memory_service",
                            services=["/agent_driver/memory/add_experience", "/agent_driver/memory/query"],
                            params=["store_path"]),
    "tool_server": _node("tool_server", subs=_WORLD,
                         services=["/agent_driver/call_tool", "/agent_driver/list_tools"],
                         params=["text_frame"]),
    "detection_adapter": _node("detection_adapter",
                               pubs=["/agent_driver/world/detections", "/diagnostics"],
                               subs=["/perception/object_recognition/detection/objects",
                                     "/localization/kinematic_state"],
                               params=["input_topic", "odometry_topic"]),
    "prediction_adapter": _adapter("prediction_adapter", "/perception/object_recognition/objects",
                                   "/agent_driver/world/predictions"),
    "occupancy_adapter": _adapter("occupancy_adapter", "/perception/occupancy/forecast",
                                  "/agent_driver/world/occupancy"),
    "map_adapter": _adapter("map_adapter", "/perception/map/bev", "/agent_driver/world/map"),
    "planner": _node("planner",
                     pubs=["/agent_driver/plan", "/agent_driver/trace", "/diagnostics",
                           "/planning/path", "/planning/trajectory"],
                     subs=[*_WORLD, "/agent_driver/scene", "/localization/acceleration",
                           "/localization/kinematic_state", "/planning/mission_goal"],
                     params=["reasoner"]),
}


@dataclass
class Watcher:
    order: str
    tag: str
    proc: subprocess.Popen
    result: dict | None = None
    latency: float | None = None  # seconds after max(start, ready); None: never complete


@dataclass
class LaunchResult:
    ready: float | None  # wall time of the graph's readiness
    launcher_rc: int | None
    launcher_output: str
    watchers: list[Watcher] = field(default_factory=list)

    def describe(self) -> str:
        lines = [f"ready at {self.ready}, launcher exit {self.launcher_rc}"]
        for w in self.watchers:
            r = w.result or {}
            lines.append(f"  {w.tag}: latency {w.latency}, start {r.get('start')}, "
                         f"missing {json.dumps(r.get('missing'))}")
        return "\n".join(lines)


def _is_ready(log_path: Path) -> bool:
    text = ANSI.sub("", log_path.read_text(errors="replace"))
    return (all(f"node started node=/{n} " in text for n in NODES)
            and all(line in text for line in READY_LINES.values()))


def run_launch(*, bins: Path, work: Path, domain_id: int, per_order: int = 1,
               ready_timeout: float = 60.0, watch_timeout: float = 25.0) -> LaunchResult:
    """One launch with `per_order` watchers of each order; see the module doc."""
    work.mkdir(parents=True, exist_ok=True)
    expectation = work / "expectation.json"
    expectation.write_text(json.dumps(EXPECTATION))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED="1",
               RUST_LOG="info,rustdds=warn,ros2_client=warn")
    env.pop("RMW_IMPLEMENTATION", None)  # Fast DDS, rclpy's and our nodes' default
    watchers: list[Watcher] = []

    def start_watcher(order, i):
        tag = f"{order}{i}"
        out = open(work / f"watcher-{tag}.out", "wb")
        err = open(work / f"watcher-{tag}.err", "wb")
        proc = subprocess.Popen(
            [sys.executable, str(PEERS / "graph_watcher.py"), str(expectation), "--tag", tag,
             "--timeout", str(watch_timeout)],
            env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=err, start_new_session=True)
        watchers.append(Watcher(order, tag, proc))

    for i in range(per_order):
        start_watcher("before", i)
    time.sleep(1.0)
    log_path = work / "launch.log"
    with open(log_path, "wb") as log:
        launcher = subprocess.Popen(
            [str(bins / "agent_driver"), "launch", "--bin-dir", str(bins),
             "--params-dir", str(REPO / "params"),
             "-p", f"memory_service:store_path:={work / 'experience.sqlite'}",
             "-p", "memory_service:create_if_missing:=true",
             "-p", f"memory_service:commonsense.dir:={REPO / 'params/commonsense'}"],
            env=env, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True)
    ready = None
    try:
        t0 = time.monotonic()
        for i in range(per_order):
            time.sleep(max(0.0, t0 + 0.3 * i / max(1, per_order - 1) - time.monotonic()))
            start_watcher("together", i)
        deadline = time.monotonic() + ready_timeout
        while time.monotonic() < deadline and launcher.poll() is None:
            if _is_ready(log_path):
                ready = time.time()
                break
            time.sleep(0.02)
        if ready is not None:
            time.sleep(1.0)
            for i in range(per_order):
                start_watcher("after", i)
        for w in watchers:
            try:
                w.proc.wait(timeout=watch_timeout + 15)
            except subprocess.TimeoutExpired:
                w.proc.kill()
                w.proc.wait()
            out = (work / f"watcher-{w.tag}.out").read_text(errors="replace").strip().splitlines()
            w.result = json.loads(out[-1]) if out and out[-1].startswith("{") else {
                "missing": {"watcher": (work / f"watcher-{w.tag}.err").read_text(errors="replace")[-1500:]}}
            done = w.result.get("complete")
            if done is not None and ready is not None:
                w.latency = done - max(w.result["start"], ready)
        rc = None
        if launcher.poll() is None:
            launcher.send_signal(signal.SIGINT)
            try:
                rc = launcher.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass
        else:
            rc = launcher.returncode
    finally:
        for p in [launcher] + [w.proc for w in watchers]:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
    return LaunchResult(ready, rc, log_path.read_text(errors="replace"), watchers)
