"""A SIGKILLed node leaves real rclpy's graph within its announced SPDP lease.

Stock RustDDS announces its participant every 10 s with a 50 s lease, so a killed node
stayed in `ros2 node list` for about 50 s. The patch
launch_scripts/patches/rustdds-0.15.1-spdp-lease.patch makes the lease 20 s (Fast DDS's)
announced every 3 s by default, settable with AGENT_DRIVER_SPDP_LEASE_S /
AGENT_DRIVER_SPDP_PERIOD_S (docs/interop.md). Two tool_server processes run side by
side: one with the defaults, one with a 4 s lease; both are SIGKILLed at once (no
goodbye message, so only the lease can remove them). rclpy (Fast DDS) must drop the
short-lease one within 4 s and the default one within 20 s (plus slack for a loaded
machine), and not before half the default lease: the lease, not some other signal,
removed it. A third one, with an unparsable lease, reports it and uses the default. A third RustDDS participant (graph_probe) that watched them must expire
them too: RustDDS's own lease handling of remote participants.
"""

from __future__ import annotations

import os
import signal
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor

from peers.agent_nodes import exe, node_env

DEFAULT_LEASE_S = 20.0
SHORT_LEASE_S = 4.0
# Fast DDS checks leases on a timer and a loaded 2-core machine adds delay.
SLACK_S = 5.0


def test_sigkilled_node_leaves_rclpy_graph_within_lease(rclpy_context, spawn, monkeypatch):
    # the children inherit os.environ: the default node must see no override
    monkeypatch.delenv("AGENT_DRIVER_SPDP_LEASE_S", raising=False)
    monkeypatch.delenv("AGENT_DRIVER_SPDP_PERIOD_S", raising=False)
    env = node_env(None)

    default_node = spawn([exe("tool_server")], env=dict(env, RUST_LOG="info,rustdds::discovery=info"),
                         name="tool_server_default")
    short_node = spawn([exe("tool_server"), "--ros-args", "-r", "__node:=tool_server_short"],
                       env=dict(env, AGENT_DRIVER_SPDP_LEASE_S=str(SHORT_LEASE_S),
                                RUST_LOG="info,rustdds::discovery=info"),
                       name="tool_server_short")
    # a bad lease is reported and replaced by the default; the period is taken
    odd_node = spawn([exe("tool_server"), "--ros-args", "-r", "__node:=tool_server_odd"],
                     env=dict(env, AGENT_DRIVER_SPDP_LEASE_S="soon", AGENT_DRIVER_SPDP_PERIOD_S="1.5",
                              RUST_LOG="info,rustdds::discovery=info"),
                     name="tool_server_odd")
    # watches the two from RustDDS; rustdds's discovery_db logs each lease expiry
    watcher = spawn([exe("graph_probe")], env=dict(env, RUST_LOG="info,rustdds=info"), name="graph_probe")

    node = rclpy.create_node("kill_watcher", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)

    def names():
        return {n for n, ns in node.get_node_names_and_namespaces() if ns == "/"}

    def logs():
        return "\n".join(f"--- {p.argv[0]}:\n{p.output()[-2000:]}" for p in (default_node, short_node, watcher))

    try:
        deadline = time.monotonic() + 60
        while not {"tool_server", "tool_server_short", "graph_probe"} <= names():
            assert time.monotonic() < deadline, f"nodes never appeared: {sorted(names())}\n{logs()}"
            executor.spin_once(timeout_sec=0.1)
        # the announced timing, as each node read it from its environment
        assert "SPDP: announcing every 3s with a lease of 20s" in default_node.output(), logs()
        assert "SPDP: announcing every 800ms with a lease of 4s" in short_node.output(), logs()
        assert 'ignoring AGENT_DRIVER_SPDP_LEASE_S="soon"' in odd_node.output(), odd_node.output()[-2000:]
        assert "SPDP: announcing every 1.5s with a lease of 20s" in odd_node.output(), odd_node.output()[-2000:]
        # let a few announcements pass, so that the watchers hold a fresh lease
        end = time.monotonic() + 4
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)

        killed = time.monotonic()
        os.kill(default_node.pid, signal.SIGKILL)
        os.kill(short_node.pid, signal.SIGKILL)
        gone = {}
        while len(gone) < 2 and time.monotonic() - killed < DEFAULT_LEASE_S + SLACK_S + 5:
            executor.spin_once(timeout_sec=0.1)
            now_names = names()
            for n in ("tool_server", "tool_server_short"):
                if n not in gone and n not in now_names:
                    gone[n] = time.monotonic() - killed
        assert {"graph_probe", "tool_server_odd"} <= names(), "the live nodes must stay"
        assert gone.get("tool_server_short", 1e9) <= SHORT_LEASE_S + SLACK_S, gone
        assert gone.get("tool_server", 1e9) <= DEFAULT_LEASE_S + SLACK_S, gone
        assert gone["tool_server"] >= DEFAULT_LEASE_S / 2, f"removed before its lease could end: {gone}"

        # RustDDS's expiry of remote participants (2 s cleanup timer): both leases are over
        deadline = time.monotonic() + SLACK_S
        while watcher.output().count("participant cleanup - deleting participant proxy") < 2:
            assert time.monotonic() < deadline, f"graph_probe did not expire the killed participants\n{logs()}"
            time.sleep(0.2)
        print(f"removed from rclpy's graph after: {gone}")
    finally:
        executor.shutdown()
        node.destroy_node()
