"""`agent_driver launch` seen from real ROS 2 Jazzy rclpy: the services and topics of the
nodes it starts appear in rclpy's graph, their names too, and SIGINT to the launcher
stops them all (exit code 0).

Both tests are marked xfail (not strict): here, with six ros2-client participants and
one rclpy participant in the netns, rclpy's graph missed some (in some runs all) of
the nodes' services for over 60 s in about half of the runs, and node names
(ros_discovery_info) for only some of the nodes in most runs; a stagger between the
starts (--start-interval 0.3) did not help. That is DDS discovery between RustDDS and
Fast DDS, not the launcher (nodes/launcher/tests/dds.rs proves the launched graph with
our own client); the tests stay as the reproducer. Restarted nodes are likewise found
by a fresh rclpy client only after a delay that varied from under 1 s to over 30 s.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

DISCOVERY_ISSUE = ("RustDDS <-> Fast DDS discovery of six ros2-client participants is incomplete in "
                   "some runs (see the module doc)")
NODES = ["memory_service", "tool_server", "detection_adapter", "prediction_adapter",
         "occupancy_adapter", "map_adapter"]


def bin_dir(repo_root: Path) -> Path:
    return Path(os.environ.get("AGENT_DRIVER_BIN_DIR", repo_root / "target/rustdds-patched/debug"))


def spin_until(executor, cond, timeout: float, what: str, log) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
        if cond():
            return
    raise AssertionError(f"timed out: {what}; launcher output:\n{log()}")


@pytest.mark.xfail(reason=DISCOVERY_ISSUE, strict=False)
def test_launched_graph_is_visible_to_rclpy_and_sigint_stops_it(rclpy_context, spawn, repo_root, tmp_path):
    bins = bin_dir(repo_root)
    for exe in ["agent_driver", *NODES]:
        assert (bins / exe).is_file(), f"{bins / exe} not built"
    launcher = spawn([
        bins / "agent_driver", "launch", "--skip", "planner", "--bin-dir", bins,
        "--params-dir", repo_root / "params", "--backoff-initial", "0.2", "--start-interval", "0.3",
        "-p", f"memory_service:store_path:={tmp_path / 'experience.sqlite'}",
        "-p", "memory_service:create_if_missing:=true",
        "-p", f"memory_service:commonsense.dir:={repo_root / 'params/commonsense'}",
    ], name="launch")
    node = rclpy.create_node("launch_watcher", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        def services():
            return dict(node.get_service_names_and_types())

        want = {"/agent_driver/call_tool": ["agent_driver_msgs/srv/CallTool"],
                "/agent_driver/list_tools": ["agent_driver_msgs/srv/ListTools"],
                "/agent_driver/memory/query": ["agent_driver_msgs/srv/QueryMemory"],
                "/agent_driver/memory/add_experience": ["agent_driver_msgs/srv/AddExperience"]}
        for n in NODES:
            want[f"/{n}/get_parameters"] = ["rcl_interfaces/srv/GetParameters"]
        missing = {}

        def all_services():
            missing["now"] = sorted(k for k, v in want.items() if services().get(k) != v)
            return not missing["now"]

        spin_until(executor, all_services, 30, "the tool, memory and parameter services of every node",
                   lambda: f"missing: {missing.get('now')}\n{launcher.output()}")

        def publishers(topic):
            return node.count_publishers(topic)

        spin_until(executor, lambda: publishers("/agent_driver/world/map") == 1, 30,
                   "map_adapter's output topic", launcher.output)

        os.kill(launcher.pid, signal.SIGINT)
        assert launcher.wait(30) == 0, launcher.output()
        out = launcher.output()
        for n in NODES:
            assert f"{n} stopped (exit code 0)" in out, out
        assert "all nodes stopped" in out
    finally:
        executor.shutdown()
        node.destroy_node()


@pytest.mark.xfail(reason=DISCOVERY_ISSUE, strict=False)
def test_launched_node_names_are_visible_to_rclpy(rclpy_context, spawn, repo_root, tmp_path):
    bins = bin_dir(repo_root)
    launcher = spawn([
        bins / "agent_driver", "launch", "--skip", "planner", "--bin-dir", bins,
        "--params-dir", repo_root / "params", "--start-interval", "0.3",
        "-p", f"memory_service:store_path:={tmp_path / 'experience.sqlite'}",
        "-p", "memory_service:create_if_missing:=true",
        "-p", f"memory_service:commonsense.dir:={repo_root / 'params/commonsense'}",
    ], name="launch")
    node = rclpy.create_node("launch_watcher", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        def names():
            return {n for n, ns in node.get_node_names_and_namespaces() if ns == "/"}

        spin_until(executor, lambda: set(NODES) <= names(), 20, f"nodes {NODES} in rclpy's graph",
                   launcher.output)
    finally:
        executor.shutdown()
        node.destroy_node()
