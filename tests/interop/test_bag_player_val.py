"""The committed sample bag bags/val plays end to end in lockstep.

A real rclpy node stands in for the planner: it answers every odometry keyframe with a
PlanResult of the same stamp (after a short delay). `bag_player --lockstep` must publish
all 210 keyframes, match every plan, time out never; `bag_recorder` records every topic
of the bag meanwhile and the recorded payloads, read back by `rosbags`, must equal the
bag's byte for byte, in order (so nothing was dropped or altered at start, in the middle or at the end).

Run inside the netns (see conftest.py); binaries from $AGENT_DRIVER_BIN_DIR.
"""
from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("AGENT_DRIVER_BIN_DIR") or REPO / "target" / "rustdds-patched" / "debug")
VAL = REPO / "bags" / "val"
ODOM = "/localization/kinematic_state"


def exe(rel: str) -> Path:
    p = BIN / rel
    if not p.is_file():
        pytest.fail(f"{p} is missing: launch_scripts/cargo_patched.sh build -p agent_driver_bag_player "
                    "-p agent_driver_bag_recorder", pytrace=False)
    return p


def by_topic(bag: Path) -> dict[str, list[str]]:
    """Topic -> SHA-256 of each payload in log-time order, read by rosbags (an independent
    reader; hashes keep the ~170 MB of grids out of memory)."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list[str]] = {}
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(hashlib.sha256(raw).hexdigest())
    return out


def test_val_bag_plays_in_lockstep_and_records_identically(tmp_path, spawn, rclpy_context, interface_packages):
    import rclpy
    from agent_driver_msgs.msg import PlanResult
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    assert (VAL / "metadata.yaml").is_file(), "bags/val is part of the repository"
    source = by_topic(VAL)
    keyframes = len(source[ODOM])
    total = sum(len(v) for v in source.values())
    assert keyframes == 210

    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                     history=HistoryPolicy.KEEP_LAST, depth=100)
    node = rclpy.create_node("val_planner_stand_in", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    plans = node.create_publisher(PlanResult, "/agent_driver/plan", qos)
    pending = []
    answered = []
    node.create_subscription(Odometry, ODOM, lambda m: pending.append((time.monotonic() + 0.02, m.header)), qos)

    recorded = tmp_path / "val_recorded"
    rec = spawn([exe("bag_recorder"), "-o", recorded, "--topics", ",".join(source),
                 "--stop-after-messages", total], name="bag_recorder")
    rec.wait_for_output("recording to", 30)
    player = spawn([exe("bag_player"), VAL, "--lockstep", "--lockstep-timeout", "30",
                    "--wait-for-subscribers", "30", "--progress-interval", "0"], name="bag_player")
    deadline = time.monotonic() + 400
    try:
        while player.proc.poll() is None:
            assert time.monotonic() < deadline, f"bag_player still running:\n{player.output()[-3000:]}"
            executor.spin_once(timeout_sec=0.01)
            while pending and pending[0][0] <= time.monotonic():
                _, header = pending.pop(0)
                plans.publish(PlanResult(header=header, driving_plan="move_forward with a constant speed",
                                         source="embedded"))
                answered.append(header.stamp.sec * 10**9 + header.stamp.nanosec)
    finally:
        executor.shutdown()
        node.destroy_node()
    out = player.output()
    assert player.proc.returncode == 0, out[-3000:]
    assert f"keyframes={keyframes} messages={total} " in out, out[-2000:]
    assert f"lockstep_waits={keyframes} lockstep_matched={keyframes} lockstep_timeouts=0" in out, out[-2000:]
    assert len(answered) == keyframes
    assert rec.wait(60) == 0, rec.output()[-3000:]

    got = by_topic(recorded)
    assert sorted(got) == sorted(source)
    for topic, payloads in source.items():
        assert len(got[topic]) == len(payloads), topic
        assert got[topic] == payloads, f"{topic}: recorded bytes differ from bags/val"
