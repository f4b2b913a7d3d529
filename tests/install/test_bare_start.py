"""Every node of the ament install layout starts bare, as `ros2 run agent_driver <exe>` does.

Each node executable of a fresh `launch_scripts/install.sh --debug --prefix DIR` is started
as `<prefix>/lib/agent_driver/<exe>` with no arguments, from a fresh empty working
directory, with HOME and ROS_HOME in temporary directories and AMENT_PREFIX_PATH from the
prefix's setup.bash. It must stay up for a few seconds, write nothing into the working
directory, and exit 0 on SIGINT. memory_service must create its default experience store
under $ROS_HOME/agent_driver (directories included) and log the path; a second start
reuses it. The nodes start DDS participants: run this inside the network namespace
(`../shared/tools/netns-run .venv/bin/python -m pytest tests/install/test_bare_start.py`).

bag_player, bag_recorder and the agent_driver command are tools, not graph nodes: like
`ros2 bag play` / `ros2 bag record` they need their subject (a bag, an output and topics,
a subcommand), so a bare start must end at once with a usage error, not a panic.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
NODES = ["memory_service", "tool_server", "detection_adapter", "prediction_adapter",
         "occupancy_adapter", "map_adapter", "planner", "graph_probe"]
# tool -> a phrase its usage error must contain
TOOLS = {"bag_player": "no bag given", "bag_recorder": "--output", "agent_driver": "Usage",
         "highway_env_bridge": "--seeds and --out are required"}
UP_S = 4.0          # a node must still run after this long
STOP_S = 20.0       # and exit within this after SIGINT
# a domain of its own, so that nothing else in the namespace talks to these nodes
DOMAIN = "71"
ANSI = re.compile(r"\x1b\[[0-9;]*m")


def ament_prefix_path(prefix: Path) -> str:
    out = subprocess.run(["bash", "-c", f'. "{prefix}/setup.bash" && printf %s "$AMENT_PREFIX_PATH"'],
                         capture_output=True, text=True, check=True,
                         env={"PATH": "/usr/bin:/bin"}).stdout
    assert out.split(":")[0] == str(prefix)
    return out


def bare_env(prefix: Path, home: Path, ros_home: Path | None) -> dict:
    # nothing from this checkout's environment: only what a fresh ROS shell would have
    env = {"PATH": f"{prefix}/lib/agent_driver:/usr/bin:/bin", "HOME": str(home),
           "AMENT_PREFIX_PATH": ament_prefix_path(prefix), "ROS_DOMAIN_ID": DOMAIN,
           "LANG": "C.UTF-8"}
    if ros_home is not None:
        env["ROS_HOME"] = str(ros_home)
    return env


class Started:
    """A bare start of one executable, with its output in files."""

    def __init__(self, exe: Path, cwd: Path, env: dict, logs: Path):
        cwd.mkdir(parents=True, exist_ok=True)
        logs.mkdir(parents=True, exist_ok=True)
        self.out_path, self.err_path = logs / f"{exe.name}.out", logs / f"{exe.name}.err"
        with open(self.out_path, "wb") as out, open(self.err_path, "wb") as err:
            self.proc = subprocess.Popen([str(exe)], cwd=cwd, env=env, stdout=out, stderr=err,
                                         stdin=subprocess.DEVNULL)

    def output(self) -> str:
        return ANSI.sub("", self.out_path.read_text(errors="replace") + self.err_path.read_text(errors="replace"))

    def wait_for(self, text: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return True
            if self.proc.poll() is not None:
                return text in self.output()
            time.sleep(0.1)
        return False

    def stays_up(self, seconds: float) -> bool:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                return False
            time.sleep(0.1)
        return True

    def interrupt(self) -> int | None:
        self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=STOP_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def start_stop(prefix: Path, exe: str, tmp_path: Path, ros_home: Path | None, ready: str | None = None):
    """Starts `exe` bare, checks it stays up and stops cleanly; returns its output."""
    cwd = tmp_path / f"cwd-{exe}-{time.monotonic_ns()}"
    s = Started(prefix / "lib/agent_driver" / exe, cwd, bare_env(prefix, tmp_path / "home", ros_home),
                tmp_path / "logs")
    try:
        if ready is not None:
            assert s.wait_for(ready, 30), f"{exe} never said {ready!r}:\n{s.output()}"
        assert s.stays_up(UP_S), f"{exe} exited with {s.proc.returncode} when started bare:\n{s.output()}"
        code = s.interrupt()
    finally:
        s.kill()
    out = s.output()
    assert code == 0, f"{exe}: exit code {code} after SIGINT (None: still running after {STOP_S} s):\n{out}"
    assert "panicked" not in out, out
    assert not re.search(r"\bERROR\b", out), f"{exe} logged an error:\n{out}"
    assert list(cwd.iterdir()) == [], f"{exe} wrote into its working directory: {list(cwd.iterdir())}"
    return out


def test_the_layout_has_exactly_these_executables(prefix):
    # a new executable must be added to NODES (starts bare) or TOOLS (needs its subject)
    names = {p.name for p in (prefix / "lib/agent_driver").iterdir()}
    assert names == set(NODES) | set(TOOLS)


@pytest.mark.parametrize("exe", [n for n in NODES if n != "memory_service"])
def test_a_node_started_bare_stays_up_and_stops_on_sigint(prefix, tmp_path, exe):
    (tmp_path / "home").mkdir()
    start_stop(prefix, exe, tmp_path, tmp_path / "ros_home")
    # only memory_service keeps state; the others leave ROS_HOME alone
    assert not (tmp_path / "ros_home").exists()


def test_memory_service_creates_its_store_under_ros_home_and_reuses_it(prefix, tmp_path):
    (tmp_path / "home").mkdir()
    ros_home = tmp_path / "ros_home"  # does not exist yet: created with the store
    store = ros_home / "agent_driver/experience.sqlite"
    out = start_stop(prefix, "memory_service", tmp_path, ros_home, ready="memory_service ready")
    assert store.is_file() and store.read_bytes().startswith(b"SQLite format 3\0")
    created = [line for line in out.splitlines() if "created an empty experience store" in line]
    assert len(created) == 1 and str(store) in created[0], out
    assert "memory_service ready (0 records" in out
    assert not (tmp_path / "home/.ros").exists()  # ROS_HOME wins over HOME

    # second start: the same store, not created again
    out = start_stop(prefix, "memory_service", tmp_path, ros_home, ready="memory_service ready")
    assert "created an empty experience store" not in out, out
    assert f"store={store}" in out, out


def test_memory_service_without_ros_home_uses_home_dot_ros(prefix, tmp_path):
    (tmp_path / "home").mkdir()
    out = start_stop(prefix, "memory_service", tmp_path, None, ready="memory_service ready")
    store = tmp_path / "home/.ros/agent_driver/experience.sqlite"
    assert store.is_file()
    assert str(store) in out


def test_memory_service_finds_its_own_prefix_without_ament_prefix_path(prefix, tmp_path):
    # the runtime's debug line names each resolved default: the rules in this install's
    # share directory (found beside the executable), the store under ROS_HOME
    (tmp_path / "home").mkdir()
    env = bare_env(prefix, tmp_path / "home", tmp_path / "ros_home")
    env["AMENT_PREFIX_PATH"] = "/nonexistent"  # the executable finds its own prefix
    cwd = tmp_path / "cwd"
    s = Started(prefix / "lib/agent_driver/memory_service", cwd,
                {**env, "RUST_LOG": "debug,rustdds=off,ros2_client=off"}, tmp_path / "logs")
    try:
        assert s.wait_for("memory_service ready", 30), s.output()
        assert s.interrupt() == 0, s.output()
    finally:
        s.kill()
    out = s.output()
    rules = prefix / "share/agent_driver/params/commonsense"
    assert re.search(rf'parameter=commonsense\.dir path={re.escape(str(rules))}\b', out), out
    assert f"path={tmp_path / 'ros_home/agent_driver/experience.sqlite'}" in out, out


@pytest.mark.parametrize("exe", sorted(TOOLS))
def test_a_tool_started_bare_says_what_it_needs(prefix, tmp_path, exe):
    (tmp_path / "home").mkdir()
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    res = subprocess.run([str(prefix / "lib/agent_driver" / exe)], cwd=cwd, capture_output=True, text=True,
                         timeout=60, env=bare_env(prefix, tmp_path / "home", tmp_path / "ros_home"),
                         stdin=subprocess.DEVNULL)
    out = ANSI.sub("", res.stdout + res.stderr)
    assert res.returncode in (1, 2), out
    assert TOOLS[exe] in out, out
    assert "panicked" not in out, out
    assert list(cwd.iterdir()) == []


def test_agent_driver_export_finds_the_commonsense_rules_of_its_install(prefix, tmp_path):
    # `--commonsense` left out: the rules come from share/agent_driver of the install the
    # executable is in, not from ./params of the working directory (an empty dir here)
    (tmp_path / "home").mkdir()
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    out_file = tmp_path / "examples.jsonl"
    res = subprocess.run([str(prefix / "lib/agent_driver/agent_driver"), "export", str(REPO / "bags/val"),
                          "--out", str(out_file), "--ratio", "0.05", "--seed", "3"],
                         cwd=cwd, capture_output=True, text=True, timeout=300,
                         env=bare_env(prefix, tmp_path / "home", tmp_path / "ros_home"), stdin=subprocess.DEVNULL)
    out = ANSI.sub("", res.stdout + res.stderr)
    assert res.returncode == 0, out
    lines = out_file.read_text().splitlines()
    assert lines and all(json.loads(line)["messages"] for line in lines), out
    assert list(cwd.iterdir()) == []
