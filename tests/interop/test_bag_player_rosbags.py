"""bag_player / bag_recorder against independent implementations.

A bag written by Python `rosbags`, in MCAP and in sqlite3 storage (our agent_driver_msgs
.msg files registered with its typestore: OccupancyForecast with 200 x 200 grids,
SceneFrame, plus the standard Odometry) is played by our `bag_player`; real rclpy (Jazzy wheels, Fast DDS) subscribes in raw mode
and decodes with its own type support, while our `bag_recorder` records the same topics.
Checked: rclpy gets every payload as rosbags serialized it (RTPS may add up to 3 zero
padding bytes), its decoded grids equal the numpy arrays written, `/clock` carries the
bag time, our reader reads the rosbags bag exactly, and the recorded bag holds exactly
the rosbags bytes. A second test is the lockstep contract with an rclpy planner stand-in
that answers each keyframe with a PlanResult after a delay; a third has rclpy publish
and checks that the recorder stores each message exactly as rosbags encodes it.

Run inside the netns (see conftest.py); binaries from $AGENT_DRIVER_BIN_DIR.
"""
from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

REPO = Path(__file__).resolve().parents[2]
OURS = REPO / "msgs" / "agent_driver_msgs" / "msg"
BIN = Path(os.environ.get("AGENT_DRIVER_BIN_DIR") or REPO / "target" / "rustdds-patched" / "debug")
T0 = 1_700_000_000 * 10**9
HALF = 500_000_000
FRAMES = 4
ODOM, GRID, SCENE = "/localization/kinematic_state", "/perception/occupancy/forecast", "/agent_driver/scene"


def exe(rel: str) -> Path:
    p = BIN / rel
    if not p.is_file():
        pytest.fail(f"{p} is missing: launch_scripts/cargo_patched.sh build -p agent_driver_bag_player "
                    "-p agent_driver_bag_recorder -p agent_driver_bag --examples", pytrace=False)
    return p


def typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in ("OccupancyForecast", "SceneFrame"):
        types.update(get_types_from_msg((OURS / f"{name}.msg").read_text(), f"agent_driver_msgs/msg/{name}"))
    store.register(types)
    return store


STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


def write_rosbags_bag(path: Path, storage: str = "mcap") -> tuple[dict[str, list[bytes]], list[list[np.ndarray]]]:
    """The source bag in STORAGE (rosbags' MCAP or sqlite3 plugin); returns topic ->
    serialized payloads, and the grids per keyframe."""
    rng = np.random.default_rng(7)
    store = typestore()
    T = store.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Point, Quat, Pose = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Pose"]
    Vector3, Twist = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Twist"]
    PoseCov, TwistCov = T["geometry_msgs/msg/PoseWithCovariance"], T["geometry_msgs/msg/TwistWithCovariance"]
    Odometry = T["nav_msgs/msg/Odometry"]
    Grid, Meta = T["nav_msgs/msg/OccupancyGrid"], T["nav_msgs/msg/MapMetaData"]
    Forecast, Scene = T["agent_driver_msgs/msg/OccupancyForecast"], T["agent_driver_msgs/msg/SceneFrame"]

    def header(t, frame):
        return Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id=frame)

    sent: dict[str, list[bytes]] = {ODOM: [], GRID: [], SCENE: []}
    grids: list[list[np.ndarray]] = []
    with Writer(path, version=8, storage_plugin=STORAGES[storage]) as w:
        conns = {topic: w.add_connection(topic, typ.__msgtype__, typestore=store)
                 for topic, typ in ((ODOM, Odometry), (GRID, Forecast), (SCENE, Scene))}

        def put(topic, t, msg):
            data = bytes(store.serialize_cdr(msg, conns[topic].msgtype))
            w.write(conns[topic], t, data)
            sent[topic].append(data)

        for i in range(FRAMES):
            t = T0 + i * HALF
            put(ODOM, t, Odometry(
                header=header(t, "map"), child_frame_id="base_link",
                pose=PoseCov(pose=Pose(position=Point(x=float(i), y=0.5, z=0.0),
                                       orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)),
                             covariance=rng.normal(size=36)),
                twist=TwistCov(twist=Twist(linear=Vector3(x=8.0 + i, y=0.0, z=0.0),
                                           angular=Vector3(x=0.0, y=0.0, z=0.01 * i)),
                               covariance=np.zeros(36))))
            frames = [rng.integers(-1, 101, size=200 * 200, dtype=np.int8) for _ in range(3)]
            grids.append(frames)
            meta = Meta(map_load_time=Time(sec=0, nanosec=0), resolution=0.5, width=200, height=200,
                        origin=Pose(position=Point(x=-50.0, y=-50.0, z=0.0),
                                    orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)))
            put(GRID, t, Forecast(header=header(t, "base_link"),
                                  frame_times=np.array([0.0, 0.5, 1.0], dtype=np.float32),
                                  frames=[Grid(header=header(t, "base_link"), info=meta, data=f) for f in frames]))
            # Strings of varying length, so some payloads need RTPS padding and some do not.
            put(SCENE, t, Scene(header=header(t, "base_link"), scene_token="s" * (i + 1),
                                frame_token=f"frame-{i}", frame_index=i))
    return sent, grids


def same_message(received: bytes, sent: bytes) -> bool:
    """Equal, or equal followed by the RTPS padding (zeros up to a multiple of 4)."""
    if received == sent:
        return True
    rest = received[len(sent):]
    return (received.startswith(sent) and len(rest) < 4 and len(received) % 4 == 0
            and rest == b"\0" * len(rest))


def dump(bag: Path) -> tuple[int, dict]:
    proc = subprocess.run([str(exe("examples/dump_bag")), str(bag)], capture_output=True, text=True, timeout=120)
    assert proc.returncode in (0, 2), proc.stderr
    return proc.returncode, json.loads(proc.stdout)


def spin_until(executor, cond, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        executor.spin_once(timeout_sec=0.02)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def rclpy_node(rclpy_context, interface_packages):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    node = rclpy.create_node("bag_player_peer", context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()


def qos(depth=100):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=depth)


@pytest.mark.parametrize("storage", sorted(STORAGES))
def test_rosbags_bag_plays_to_rclpy_and_records_byte_for_byte(tmp_path, spawn, rclpy_node, storage):
    from agent_driver_msgs.msg import OccupancyForecast, SceneFrame
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock

    node, executor = rclpy_node
    src = tmp_path / "rosbags_src"
    sent, grids = write_rosbags_bag(src, storage)
    total = sum(len(v) for v in sent.values())

    # Our reader reads the rosbags bag exactly.
    code, doc = dump(src)
    assert code == 0 and doc["damage"] == []
    assert {t["name"]: t["type"] for t in doc["topics"]} == {
        ODOM: "nav_msgs/msg/Odometry", GRID: "agent_driver_msgs/msg/OccupancyForecast",
        SCENE: "agent_driver_msgs/msg/SceneFrame"}
    for topic, payloads in sent.items():
        assert [bytes.fromhex(m["data"]) for m in doc["messages"] if m["topic"] == topic] == payloads

    received: dict[str, list[bytes]] = {ODOM: [], GRID: [], SCENE: []}
    types = {ODOM: Odometry, GRID: OccupancyForecast, SCENE: SceneFrame}
    for topic, typ in types.items():
        node.create_subscription(typ, topic, lambda m, t=topic: received[t].append(bytes(m)), qos(), raw=True)
    clocks = []
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), qos())

    recorded = tmp_path / "recorded"
    rec = spawn([exe("bag_recorder"), "-o", recorded, "--topics", ",".join(sent), "--stop-after-messages", total],
                name="bag_recorder")
    rec.wait_for_output("recording to", 30)
    player = spawn([exe("bag_player"), src, "--rate", "4", "--wait-for-subscribers", "30",
                    "--wait-for", ",".join(sent)], name="bag_player")
    spin_until(executor, lambda: player.proc.poll() is not None, 90, "bag_player to finish")
    assert player.proc.returncode == 0, player.output()
    assert f"messages={total} " in player.output()
    spin_until(executor, lambda: sum(len(v) for v in received.values()) >= total, 10, "every message in rclpy")
    assert rec.wait(30) == 0, rec.output()

    for topic, payloads in sent.items():
        got = received[topic]
        assert len(got) == len(payloads), topic
        for i, (r, s) in enumerate(zip(got, payloads)):
            assert same_message(r, s), f"{topic} #{i}: {len(r)} bytes received, {len(s)} sent"
    # rclpy's own decoder agrees with what rosbags encoded.
    for i, raw in enumerate(received[GRID]):
        msg = deserialize_message(raw, OccupancyForecast)
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == T0 + i * HALF
        assert list(msg.frame_times) == [0.0, 0.5, 1.0]
        for f, grid in zip(msg.frames, grids[i]):
            assert (f.info.width, f.info.height, f.info.resolution) == (200, 200, 0.5)
            assert np.array_equal(np.array(f.data, dtype=np.int8), grid)
    scenes = [deserialize_message(r, SceneFrame) for r in received[SCENE]]
    assert [(s.scene_token, s.frame_index) for s in scenes] == [("s" * (i + 1), i) for i in range(FRAMES)]
    assert all(any(c == T0 + i * HALF for c in clocks) for i in range(FRAMES)), clocks

    # The recorder stored exactly the rosbags bytes (RTPS padding removed by schema).
    code, doc = dump(recorded)
    assert code == 0 and doc["damage"] == []
    for topic, payloads in sent.items():
        assert [bytes.fromhex(m["data"]) for m in doc["messages"] if m["topic"] == topic] == payloads, topic


@pytest.mark.parametrize("storage", sorted(STORAGES))
def test_lockstep_with_an_rclpy_planner_stand_in(tmp_path, spawn, rclpy_node, storage):
    from agent_driver_msgs.msg import PlanResult
    from nav_msgs.msg import Odometry

    node, executor = rclpy_node
    src = tmp_path / "rosbags_src"
    write_rosbags_bag(src, storage)
    plans = node.create_publisher(PlanResult, "/agent_driver/plan", qos())
    pending = []  # (due time, header)
    odom_seen = []

    def on_odom(msg):
        odom_seen.append((msg.header.stamp.sec, msg.header.stamp.nanosec, time.monotonic()))
        pending.append((time.monotonic() + 0.8, msg.header))  # slower than the 0.5 s spacing

    node.create_subscription(Odometry, ODOM, on_odom, qos())
    sent_at = []
    player = spawn([exe("bag_player"), src, "--lockstep", "--lockstep-timeout", "20",
                    "--wait-for-subscribers", "30", "--wait-for", ODOM], name="bag_player")

    def step():
        while pending and pending[0][0] <= time.monotonic():
            _, header = pending.pop(0)
            plans.publish(PlanResult(header=header, driving_plan="stop", source="embedded"))
            sent_at.append(time.monotonic())
        return player.proc.poll() is not None

    spin_until(executor, step, 120, "bag_player to finish")
    out = player.output()
    assert player.proc.returncode == 0, out
    assert f"lockstep_waits={FRAMES} lockstep_matched={FRAMES} lockstep_timeouts=0" in out, out
    assert [(s, n) for s, n, _ in odom_seen] == [((T0 + i * HALF) // 10**9, (T0 + i * HALF) % 10**9)
                                                 for i in range(FRAMES)]
    # Each keyframe after the first came only once the previous plan had been sent.
    for k in range(1, FRAMES):
        assert odom_seen[k][2] >= sent_at[k - 1], f"keyframe {k} did not wait for plan {k - 1}"


def test_recorder_keeps_rclpy_messages_as_serialized(tmp_path, spawn, rclpy_node):
    """rclpy (Fast DDS) publishes; our recorder's bag holds each message exactly as a
    plain CDR encoder (rosbags) serializes it: no trailing RTPS padding, header 00 01 00 00.
    (rclpy's serialize_message() is no reference here: its alignment gaps hold stale
    buffer bytes, while what Fast DDS puts on the wire has zeros there.)"""
    from agent_driver_msgs.msg import SceneFrame
    from std_msgs.msg import String

    node, executor = rclpy_node
    scene_pub = node.create_publisher(SceneFrame, SCENE, qos())
    text_pub = node.create_publisher(String, "/chatter", qos())
    msgs = [SceneFrame(scene_token="t" * n, frame_token="f", frame_index=n) for n in range(1, 9)]
    texts = [String(data="x" * n + "é") for n in range(8)]
    bag = tmp_path / "from_rclpy"
    rec = spawn([exe("bag_recorder"), "-o", bag, "--topics", f"{SCENE},/chatter",
                 "--stop-after-messages", len(msgs) + len(texts)], name="bag_recorder")
    rec.wait_for_output("recording to", 30)
    spin_until(executor, lambda: rec.output().count("subscribed") >= 2, 30, "the recorder to subscribe")
    time.sleep(1.0)  # let the recorder's readers match before the burst
    for m, s in zip(msgs, texts):
        scene_pub.publish(m)
        text_pub.publish(s)
        executor.spin_once(timeout_sec=0.01)
    assert rec.wait(30) == 0, rec.output()

    code, doc = dump(bag)
    assert code == 0 and doc["damage"] == []
    got = {t: [bytes.fromhex(m["data"]) for m in doc["messages"] if m["topic"] == t] for t in (SCENE, "/chatter")}
    store = typestore()
    Scene = store.types["agent_driver_msgs/msg/SceneFrame"]
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    for m, r in zip(msgs, got[SCENE]):
        want = bytes(store.serialize_cdr(Scene(header=Header(stamp=Time(sec=0, nanosec=0), frame_id=""),
                                               scene_token=m.scene_token, frame_token="f",
                                               frame_index=m.frame_index), Scene.__msgtype__))
        assert r == want, (r.hex(), want.hex())
    for s, r in zip(texts, got["/chatter"]):
        assert r == bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data=s.data), "std_msgs/msg/String"))
