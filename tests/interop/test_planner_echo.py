"""The planner's four outputs, received and printed by independent ROS 2 implementations.

Our `planner` (with `params/planner.yaml`, as the launcher starts it) plans four keyframes of
one scene of `bags/val`, replayed by `bag_player --lockstep` from a small bag that the test
cuts out of `bags/val` with the `mcap` library (only the planner's inputs that come from the
bag: odometry, acceleration, mission goal, scene). No adapters, tool_server or
memory_service run, so every keyframe lacks its world parts and the planner falls back to
its in-process tools and rules and says so in `PlanResult.reason`; that keeps the graph at
three participants (rclpy discovers many RustDDS participants unreliably here).

- rclpy (Fast DDS): `peers/topic_echo.py`, a `ros2 topic echo` stand-in, prints every
  message on `/planning/path`, `/planning/trajectory`, `/agent_driver/plan` and
  `/agent_driver/trace` as YAML; the test reads that printed text back and checks it.
- Python `cyclonedds`: the same four topics decoded with the hand-written IDL types of
  cyclone_types.py, the same checks.

Run inside the netns (see conftest.py); binaries from $AGENT_DRIVER_BIN_DIR.
"""

from __future__ import annotations

import math
import os
import re
import time

import pytest
import yaml

from peers.agent_nodes import REPO, describe, exe, node_env

VAL = REPO / "bags" / "val" / "val_0.mcap"
# the planner inputs that the bag holds (the world topics come from the adapters)
INPUTS = ["/localization/kinematic_state", "/localization/acceleration", "/planning/mission_goal",
          "/agent_driver/scene"]
# four consecutive keyframes of the bag's second scene
SCENE_INDEX = 1
FRAME_INDICES = [2, 3, 4, 5]
OUTPUTS = {
    "/planning/path": "nav_msgs/msg/Path",
    "/planning/trajectory": "autoware_planning_msgs/msg/Trajectory",
    "/agent_driver/plan": "agent_driver_msgs/msg/PlanResult",
    "/agent_driver/trace": "agent_driver_msgs/msg/ReasoningTrace",
}
STAGES = ["ego", "tools", "memory", "chain_of_thought", "task_plan", "motion_plan", "reflection"]
SOURCES = {"llm", "embedded", "fallback", "reflected"}
DT = 0.5
NS = 1_000_000_000


# ---------------------------------------------------------------------------- the replayed bag


@pytest.fixture
def keyframe_bag(tmp_path):
    """(path of a small MCAP with FRAME_INDICES of scene SCENE_INDEX, [(odometry stamp in ns, ego
    speed in m/s)] of those keyframes), read by `mcap` + `mcap-ros2-support`."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer
    from mcap_ros2.decoder import DecoderFactory

    with open(VAL, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        scenes: dict[str, dict[int, int]] = {}
        for _s, _c, m, scene in reader.iter_decoded_messages(topics=["/agent_driver/scene"]):
            scenes.setdefault(scene.scene_token, {})[scene.frame_index] = m.log_time
        frames = list(scenes.values())[SCENE_INDEX]
        times = {frames[i] for i in FRAME_INDICES}
        keyframes = []
        for _s, _c, m, odom in reader.iter_decoded_messages(topics=[INPUTS[0]]):
            if m.log_time in times:
                v = odom.twist.twist.linear
                keyframes.append((odom.header.stamp.sec * NS + odom.header.stamp.nanosec, math.hypot(v.x, v.y)))
    assert len(times) == len(FRAME_INDICES), "distinct keyframes"
    assert [k[0] for k in keyframes] == sorted(times), "one odometry per keyframe, stamped with its log time"
    assert all(k[1] > 1.0 for k in keyframes), "a scene where the ego drives"

    out = tmp_path / "keyframes.mcap"
    with open(VAL, "rb") as f, open(out, "wb") as g:
        writer = Writer(g, compression=CompressionType.NONE)
        writer.start(profile="ros2", library="test_planner_echo")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        count = 0
        for schema, channel, m in make_reader(f).iter_messages(topics=INPUTS):
            if m.log_time not in times:
                continue
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], channel.metadata)
            writer.add_message(channels[channel.id], m.log_time, m.data, m.publish_time, m.sequence)
            count += 1
        writer.finish()
    assert count == len(INPUTS) * len(FRAME_INDICES)
    return out, keyframes


def start_planner(spawn):
    p = spawn([exe("planner"), "--ros-args", "--params-file", REPO / "params" / "planner.yaml"],
              env=node_env(None), name="planner", cwd=REPO)
    p.wait_for_output("planner ready", 60)
    return p


def replay(spawn, bag, procs, poll=None, timeout=180.0):
    """bag_player --lockstep over `bag`; calls `poll()` while it runs; asserts every keyframe
    got its PlanResult."""
    player = spawn([exe("bag_player"), bag, "--lockstep", "--lockstep-timeout", "60",
                    "--wait-for-subscribers", "30", "--progress-interval", "0"], env=node_env(None),
                   name="bag_player")
    procs["bag_player"] = player
    deadline = time.monotonic() + timeout
    while player.proc.poll() is None:
        assert time.monotonic() < deadline, f"bag_player still running\n{describe(procs)}"
        if poll:
            poll()
        time.sleep(0.01)
    out = player.output()
    n = len(FRAME_INDICES)
    assert player.proc.returncode == 0, describe(procs)
    assert f"lockstep_waits={n} lockstep_matched={n} lockstep_timeouts=0" in out, describe(procs)


# ---------------------------------------------------------------------------- the checks


def check_keyframe(keyframe, path, traj, plan, trace):
    """The four messages of one keyframe, as plain dicts (field names of the .msg files)."""
    stamp_ns, speed = keyframe

    def ns(t):
        return t["sec"] * NS + t["nanosec"]

    for name, msg in (("path", path), ("trajectory", traj), ("plan", plan), ("trace", trace)):
        assert ns(msg["header"]["stamp"]) == stamp_ns, name
        assert msg["header"]["frame_id"] == "base_link", name

    waypoints = [(p["x"], p["y"]) for p in plan["waypoints"]]
    assert len(waypoints) == 6 and all(math.isfinite(v) for w in waypoints for v in w), waypoints
    assert len(plan["text_frame_waypoints"]) == 6
    # planned from this keyframe's odometry: with no objects known the first 0.5 s is the
    # ego's own motion (speed x 0.5 s, give or take the curve)
    assert abs(math.hypot(*waypoints[0]) - speed * DT) < 0.5, (waypoints[0], speed)
    assert plan["source"] in SOURCES, plan["source"]
    # nothing serves tools or memory here: the in-process fallbacks are named
    assert "used in-process tool library" in plan["reason"], plan["reason"]
    assert "used built-in traffic rules" in plan["reason"], plan["reason"]
    # the graph's share (keyframe sync, queue), then the chain's stages in order
    assert [s["stage"] for s in plan["latencies"]] == ["sync", "queue", *STAGES], plan["latencies"]
    assert all(math.isfinite(s["seconds"]) and s["seconds"] >= 0 for s in plan["latencies"])

    assert len(path["poses"]) == 6
    for i, (pose, w) in enumerate(zip(path["poses"], waypoints), start=1):
        assert ns(pose["header"]["stamp"]) == stamp_ns + round(i * DT * NS)
        p = pose["pose"]["position"]
        assert (p["x"], p["y"]) == w

    # the ego at t = 0, then the six waypoints (docs/planner.md)
    points = traj["points"]
    assert len(points) == 7
    for i, pt in enumerate(points):
        assert ns(pt["time_from_start"]) == round(i * DT * NS), pt["time_from_start"]
        pose = pt["pose"]
        values = [*pose["position"].values(), *pose["orientation"].values()]
        assert all(math.isfinite(v) for v in values), pose
        q = pose["orientation"]
        assert math.isclose(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2, 1.0, rel_tol=1e-6)
        assert math.isfinite(pt["longitudinal_velocity_mps"])
    assert (points[0]["pose"]["position"]["x"], points[0]["pose"]["position"]["y"]) == (0.0, 0.0)
    assert math.isclose(points[0]["longitudinal_velocity_mps"], speed, rel_tol=1e-6)  # float32
    assert [(p["pose"]["position"]["x"], p["pose"]["position"]["y"]) for p in points[1:]] == waypoints

    assert trace["reasoner"]
    # the world parts come from the adapters, which do not run here
    assert trace["steps"][0]["text"] == "keyframe incomplete, missing: detections, predictions, occupancy, map"
    stages = [s["stage"] for s in trace["steps"]]
    order = [s for i, s in enumerate(stages) if i == 0 or stages[i - 1] != s]
    assert [s for s in order if s in STAGES] == STAGES, order
    assert any(s["role"] == "assistant" and s["stage"] == "motion_plan" for s in trace["steps"])


# ---------------------------------------------------------------------------- rclpy


def scalar(v) -> str:
    """How YAML prints one scalar (PyYAML writes 1e-05 as 1.0e-05)."""
    return yaml.safe_dump(v).split("\n")[0]


BLOCK = re.compile(r"^=== (\S+) \((\S+)\)\n(.*?)^---$", re.M | re.S)


def test_rclpy_echo_prints_all_four_outputs(spawn, python_exe, keyframe_bag, interface_packages, tmp_path):
    bag, keyframes = keyframe_bag
    procs = {"planner": start_planner(spawn)}
    printed = tmp_path / "echo.txt"
    echo = spawn([python_exe, REPO / "tests" / "interop" / "peers" / "topic_echo.py", "--out", printed,
                  "--count", len(keyframes), "--timeout", "300",
                  *[f"{t}:{ty}" for t, ty in OUTPUTS.items()]], name="topic_echo")
    procs["topic_echo"] = echo
    echo.wait_for_output("# topic_echo: matched", 60)
    time.sleep(1.0)  # let the planner's writers finish matching the echo's readers
    replay(spawn, bag, procs)
    assert echo.wait(60) == 0, describe(procs)

    text = printed.read_text()
    print(text[:6000])
    received: dict[str, list[dict]] = {t: [] for t in OUTPUTS}
    for topic, type_name, body in BLOCK.findall(text):
        assert OUTPUTS[topic] == type_name
        received[topic].append(yaml.safe_load(body))
    assert {t: len(v) for t, v in received.items()} == {t: len(keyframes) for t in OUTPUTS}, text[-3000:]
    for i, keyframe in enumerate(keyframes):
        check_keyframe(keyframe, *(received[t][i] for t in OUTPUTS))

    # what a person reads: the plan's waypoints and the stage names are in the printed text
    blocks = {t: [b for tt, _ty, b in BLOCK.findall(text) if tt == t] for t in OUTPUTS}
    for plan_text, plan in zip(blocks["/agent_driver/plan"], received["/agent_driver/plan"]):
        for w in plan["waypoints"]:
            for axis in "xy":
                assert f"{axis}: {scalar(w[axis])}\n" in plan_text, (axis, w)
        assert f"source: {plan['source']}\n" in plan_text
    for trace_text in blocks["/agent_driver/trace"]:
        for stage in STAGES:
            assert f"stage: {stage}\n" in trace_text


# ---------------------------------------------------------------------------- cyclonedds


@pytest.fixture
def cyclone_loopback(tmp_path, monkeypatch):
    from peers.cyclone_peer import CYCLONE_XML

    path = tmp_path / "cyclonedds.xml"
    path.write_text(CYCLONE_XML)
    monkeypatch.setenv("CYCLONEDDS_URI", path.as_uri())


def as_dict(sample):
    """An IdlStruct sample as nested dicts and lists (the .msg field names)."""
    if hasattr(sample, "__dataclass_fields__"):
        return {f: as_dict(getattr(sample, f)) for f in sample.__dataclass_fields__}
    if isinstance(sample, list):
        return [as_dict(v) for v in sample]
    return sample


def test_cyclonedds_decodes_all_four_outputs(spawn, ros_domain_id, keyframe_bag, cyclone_loopback):
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    import cyclone_types as ct
    from peers.cyclone_peer import ROS_QOS, SETTLE_S, valid, wait_until

    bag, keyframes = keyframe_bag
    procs = {"planner": start_planner(spawn)}
    types = {"/planning/path": ct.Path, "/planning/trajectory": ct.Trajectory,
             "/agent_driver/plan": ct.PlanResult, "/agent_driver/trace": ct.ReasoningTrace}
    dp = DomainParticipant(ros_domain_id)
    try:
        readers = {t: DataReader(dp, Topic(dp, f"rt{t}", ty), qos=ROS_QOS) for t, ty in types.items()}
        wait_until(lambda: all(r.get_subscription_matched_status().current_count > 0 for r in readers.values()),
                   60, "the planner's publishers to match", lambda: describe(procs))
        time.sleep(SETTLE_S + 0.5)
        received: dict[str, list] = {t: [] for t in types}

        def take():
            for t, r in readers.items():
                received[t].extend(valid(r.take(N=16)))

        replay(spawn, bag, procs, poll=take)
        wait_until(lambda: take() or all(len(v) >= len(keyframes) for v in received.values()), 10,
                   "every output of every keyframe", lambda: describe(procs))
    finally:
        dp.__del__()
    assert {t: len(v) for t, v in received.items()} == {t: len(keyframes) for t in types}
    for i, keyframe in enumerate(keyframes):
        check_keyframe(keyframe, *(as_dict(received[t][i]) for t in OUTPUTS))
