"""Our interface packages, built against the PyPI Jazzy wheels, work with real rclpy.

Proves that msgs/agent_driver_msgs and the vendored Autoware packages build, load and
travel over Fast DDS (rmw_fastrtps_cpp) between rclpy nodes, that a CallTool server and
client agree, and that the vendored .msg files are complete and identical to the wheels'.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
VENDOR = REPO_ROOT / "msgs" / "vendor"
OURS = REPO_ROOT / "msgs" / "agent_driver_msgs"
TIMEOUT_S = 30.0  # generous: the CI machines are small and shared

PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}


def _field_types(text: str):
    """Yield the type of every field (not constant) in .msg/.srv text."""
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or line == "---":
            continue
        parts = line.split(None, 2)
        # "type NAME=value" or "type NAME = value" is a constant
        if "=" in parts[1] or (len(parts) > 2 and parts[2].startswith("=")):
            continue
        yield parts[0]


def _interface_files():
    pkg_dirs = sorted(p for p in VENDOR.iterdir() if p.is_dir()) + [OURS]
    for pkg_dir in pkg_dirs:
        for f in sorted(pkg_dir.glob("msg/*.msg")) + sorted(pkg_dir.glob("srv/*.srv")):
            yield pkg_dir.name, f


def test_vendor_closure_is_complete():
    """Every field type named by a vendored or agent_driver_msgs file is itself there."""
    have = {f"{pkg}/{f.stem}" for pkg, f in _interface_files() if f.suffix == ".msg"}
    missing = []
    for pkg, f in _interface_files():
        for t in _field_types(f.read_text()):
            base = re.sub(r"(<=\d+)?(\[[^\]]*\])?$", "", t)
            base = re.sub(r"<=\d+$", "", base)  # bounded string, e.g. string<=10
            if base in PRIMITIVES:
                continue
            full = base if "/" in base else f"{pkg}/{base}"
            if full not in have:
                missing.append(f"{f.relative_to(REPO_ROOT)}: {t}")
    assert len(have) > 60
    assert not missing, "types referenced but not vendored:\n" + "\n".join(missing)


def test_vendored_standard_files_equal_the_wheels():
    """The vendored standard .msg/.srv text is byte-identical to the installed Jazzy wheels'."""
    share = Path(sys.prefix) / "share"
    compared = 0
    for pkg, f in _interface_files():
        if pkg.startswith("autoware_") or pkg == "agent_driver_msgs":
            continue
        wheel_file = share / pkg / f.parent.name / f.name
        assert wheel_file.is_file(), f"{pkg}/{f.name} is not in the installed wheels"
        assert f.read_bytes() == wheel_file.read_bytes(), f"{f.relative_to(REPO_ROOT)} differs from {wheel_file}"
        compared += 1
    assert compared >= 40


# ---------------------------------------------------------------------------------------
# real rclpy


@pytest.fixture
def ros(rclpy_context, ros_domain_id, interface_packages):
    """Two nodes (in separate DDS participants) and an executor for each."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    # A second context makes the two nodes separate DDS participants, as two programs are.
    ctx_b = Context()
    rclpy.init(context=ctx_b, domain_id=ros_domain_id)
    node_a = rclpy.create_node("jazzy_types_a", context=rclpy_context)
    node_b = rclpy.create_node("jazzy_types_b", context=ctx_b)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor_b = SingleThreadedExecutor(context=ctx_b)
    executor.add_node(node_a)
    executor_b.add_node(node_b)

    class Ros:
        a, b = node_a, node_b

        @staticmethod
        def spin_until(cond, timeout=TIMEOUT_S, what="condition", tick=None):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                if tick:
                    tick()
                executor.spin_once(timeout_sec=0.02)
                executor_b.spin_once(timeout_sec=0.02)
                if cond():
                    return
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    try:
        yield Ros
    finally:
        executor.shutdown()
        executor_b.shutdown()
        node_a.destroy_node()
        node_b.destroy_node()
        rclpy.shutdown(context=ctx_b)


def _qos():
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy, HistoryPolicy

    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=10)


def _exchange(ros, msg_type, topic, msg):
    """Publish `msg` from node a until node b's subscription has it; return what b got."""
    got = []
    ros.b.create_subscription(msg_type, topic, got.append, _qos())
    pub = ros.a.create_publisher(msg_type, topic, _qos())
    ros.spin_until(lambda: pub.get_subscription_count() >= 1, what=f"subscriber match on {topic}")
    last = [0.0]

    def tick():
        # Re-send now and then: a first sample can race the reliable reader's match.
        if not got and time.monotonic() - last[0] > 0.5:
            pub.publish(msg)
            last[0] = time.monotonic()

    ros.spin_until(lambda: got, what=f"a message on {topic}", tick=tick)
    return got[0]


def _points(*xyz):
    from geometry_msgs.msg import Point

    return [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in xyz]


def test_plan_result_round_trips_between_nodes(ros):
    from agent_driver_msgs.msg import PlanResult, StageLatency

    assert PlanResult.SOURCE_LLM == "llm" and PlanResult.SOURCE_REFLECTED == "reflected"
    msg = PlanResult()
    msg.header.frame_id = "base_link"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_533_151_603, 512_404_000
    msg.waypoints = _points((0.5, 0.0, 0), (1.25, -0.125, 0), (2.0, -0.5, 0), (3.0, -1.0, 0),
                            (4.5, -1.5, 0), (6.0, -2.0, 0))
    msg.text_frame_waypoints = _points((0.0, 0.5, 0), (0.125, 1.25, 0))
    msg.waypoints_before_reflection = _points((0.5, 0.0, 0))
    msg.driving_plan = "move_forward with a constant speed"
    msg.source = PlanResult.SOURCE_FALLBACK
    msg.reason = "llm timeout after 4.0 s — fallback used"  # non-ASCII survives
    msg.collision_before_reflection = True
    msg.collision_after_reflection = False
    msg.latencies = [StageLatency(stage="tool_use", seconds=0.75),
                     StageLatency(stage="planning", seconds=1.0625)]
    msg.llm_calls, msg.prompt_tokens, msg.completion_tokens, msg.invalid_outputs = 7, 4_000_000_000, 321, 1

    got = _exchange(ros, PlanResult, "/agent_driver/plan", msg)

    assert got.header.frame_id == "base_link"
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (1_533_151_603, 512_404_000)
    assert [(p.x, p.y) for p in got.waypoints] == [(0.5, 0.0), (1.25, -0.125), (2.0, -0.5),
                                                   (3.0, -1.0), (4.5, -1.5), (6.0, -2.0)]
    assert [(p.x, p.y) for p in got.text_frame_waypoints] == [(0.0, 0.5), (0.125, 1.25)]
    assert len(got.waypoints_before_reflection) == 1
    assert got.driving_plan == "move_forward with a constant speed"
    assert got.source == "fallback"
    assert got.reason == "llm timeout after 4.0 s — fallback used"
    assert got.collision_before_reflection is True and got.collision_after_reflection is False
    assert [(s.stage, s.seconds) for s in got.latencies] == [("tool_use", 0.75), ("planning", 1.0625)]
    assert (got.llm_calls, got.prompt_tokens, got.completion_tokens, got.invalid_outputs) == (7, 4_000_000_000, 321, 1)
    # The graph names the type as every ROS tool (and our Rust TYPE_NAME) does.
    types = dict(ros.b.get_topic_names_and_types())
    assert types["/agent_driver/plan"] == ["agent_driver_msgs/msg/PlanResult"]


def test_detected_objects_round_trip_between_nodes(ros):
    from autoware_perception_msgs.msg import (DetectedObject, DetectedObjectKinematics,
                                              DetectedObjects, ObjectClassification, Shape)
    from geometry_msgs.msg import Point32

    assert (ObjectClassification.CAR, ObjectClassification.PEDESTRIAN, ObjectClassification.UNDER_DRIVABLE) == (1, 7, 11)
    assert (Shape.BOUNDING_BOX, Shape.CYLINDER, Shape.POLYGON) == (0, 1, 2)
    assert DetectedObjectKinematics.AVAILABLE == 2

    car = DetectedObject(existence_probability=0.875)
    car.classification = [ObjectClassification(label=ObjectClassification.CAR, probability=0.75),
                          ObjectClassification(label=ObjectClassification.TRUCK, probability=0.25)]
    k = car.kinematics
    k.pose_with_covariance.pose.position.x, k.pose_with_covariance.pose.position.y = 12.5, -3.25
    k.pose_with_covariance.pose.orientation.z, k.pose_with_covariance.pose.orientation.w = 0.6, 0.8
    k.pose_with_covariance.covariance = [float(i) / 4 for i in range(36)]
    k.has_position_covariance = True
    k.orientation_availability = DetectedObjectKinematics.SIGN_UNKNOWN
    k.twist_with_covariance.twist.linear.x = 8.5
    k.has_twist, k.has_twist_covariance = True, False
    car.shape.type = Shape.BOUNDING_BOX
    car.shape.dimensions.x, car.shape.dimensions.y, car.shape.dimensions.z = 4.5, 1.875, 1.5
    walker = DetectedObject(existence_probability=0.5)
    walker.classification = [ObjectClassification(label=ObjectClassification.PEDESTRIAN, probability=1.0)]
    walker.shape.type = Shape.POLYGON
    walker.shape.footprint.points = [Point32(x=0.25, y=0.25), Point32(x=-0.25, y=0.25), Point32(x=0.0, y=-0.5)]
    msg = DetectedObjects(objects=[car, walker])
    msg.header.frame_id = "base_link"
    msg.header.stamp.sec = 42

    got = _exchange(ros, DetectedObjects, "/perception/object_recognition/detection/objects", msg)

    assert got.header.frame_id == "base_link" and got.header.stamp.sec == 42
    assert len(got.objects) == 2
    g = got.objects[0]
    assert g.existence_probability == 0.875
    assert [(c.label, c.probability) for c in g.classification] == [(1, 0.75), (2, 0.25)]
    gp = g.kinematics.pose_with_covariance
    assert (gp.pose.position.x, gp.pose.position.y) == (12.5, -3.25)
    assert (gp.pose.orientation.z, gp.pose.orientation.w) == (0.6, 0.8)
    assert list(gp.covariance) == [float(i) / 4 for i in range(36)]
    assert g.kinematics.has_position_covariance is True
    assert g.kinematics.orientation_availability == 1
    assert g.kinematics.twist_with_covariance.twist.linear.x == 8.5
    assert (g.kinematics.has_twist, g.kinematics.has_twist_covariance) == (True, False)
    assert (g.shape.type, g.shape.dimensions.x, g.shape.dimensions.y, g.shape.dimensions.z) == (0, 4.5, 1.875, 1.5)
    w = got.objects[1]
    assert [(c.label, c.probability) for c in w.classification] == [(7, 1.0)]
    assert w.shape.type == 2
    assert [(p.x, p.y) for p in w.shape.footprint.points] == [(0.25, 0.25), (-0.25, 0.25), (0.0, -0.5)]


# An rclpy peer in its own process: publishes a Trajectory on /planning/trajectory
# ten times a second until it is killed.
_TRAJECTORY_PEER = r"""
import time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from autoware_planning_msgs.msg import Trajectory, TrajectoryPoint
rclpy.init()
node = rclpy.create_node("trajectory_peer")
pub = node.create_publisher(Trajectory, "/planning/trajectory",
                            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
msg = Trajectory()
msg.header.frame_id = "map"
msg.header.stamp.sec, msg.header.stamp.nanosec = 100, 500_000_000
for i in range(6):
    p = TrajectoryPoint()
    p.time_from_start.sec, p.time_from_start.nanosec = (i + 1) // 2, 500_000_000 * ((i + 1) % 2)
    p.pose.position.x, p.pose.position.y = 2.5 * (i + 1), -0.25 * i
    p.pose.orientation.w = 1.0
    p.longitudinal_velocity_mps = 5.0 + i
    p.lateral_velocity_mps = -0.5
    p.acceleration_mps2 = 0.25
    p.heading_rate_rps = 0.125
    p.front_wheel_angle_rad = 0.0625
    p.rear_wheel_angle_rad = 0.0
    msg.points.append(p)
print("peer ready", flush=True)
while True:
    pub.publish(msg)
    time.sleep(0.1)
"""


def test_trajectory_from_another_process(ros, spawn, python_exe):
    from autoware_planning_msgs.msg import Trajectory

    peer = spawn([python_exe, "-c", _TRAJECTORY_PEER], name="trajectory_peer")
    got = []
    ros.a.create_subscription(Trajectory, "/planning/trajectory", got.append, _qos())
    try:
        ros.spin_until(lambda: got, what="a Trajectory from the peer process")
    except AssertionError:
        raise AssertionError(f"no Trajectory received; peer output:\n{peer.output()}") from None

    t = got[0]
    assert t.header.frame_id == "map"
    assert (t.header.stamp.sec, t.header.stamp.nanosec) == (100, 500_000_000)
    assert len(t.points) == 6
    assert [(p.time_from_start.sec, p.time_from_start.nanosec) for p in t.points] == [
        (0, 500_000_000), (1, 0), (1, 500_000_000), (2, 0), (2, 500_000_000), (3, 0)]
    assert [(p.pose.position.x, p.pose.position.y) for p in t.points] == [
        (2.5 * (i + 1), -0.25 * i) for i in range(6)]
    assert [p.longitudinal_velocity_mps for p in t.points] == [5.0, 6.0, 7.0, 8.0, 9.0, 10.0]
    last = t.points[-1]
    assert (last.lateral_velocity_mps, last.acceleration_mps2, last.heading_rate_rps,
            last.front_wheel_angle_rad, last.rear_wheel_angle_rad) == (-0.5, 0.25, 0.125, 0.0625, 0.0)
    assert peer.proc.poll() is None, "peer exited early:\n" + peer.output()


def _gone(pid: int) -> bool:
    """True when `pid` no longer runs (absent, or a zombie waiting to be reaped)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] == "Z"


def test_spawned_processes_are_killed(spawn, python_exe):
    """The spawn helper kills a process that ignores SIGTERM, and that process's child."""
    code = ("import signal, subprocess, sys, time; signal.signal(signal.SIGTERM, signal.SIG_IGN);"
            "c = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)']);"
            "print('child', c.pid, flush=True); time.sleep(600)")
    p = spawn([python_exe, "-c", code], name="stubborn")
    p.wait_for_output("child ", timeout=TIMEOUT_S)
    child_pid = int(p.output().split("child ", 1)[1].split()[0])
    assert not _gone(child_pid)
    p.kill(grace=0.5)
    assert p.proc.returncode == -9  # SIGTERM was ignored, so SIGKILL ended it
    deadline = time.monotonic() + 5
    while not _gone(child_pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _gone(child_pid), f"child {child_pid} survived the kill"


def test_call_tool_service(ros):
    from agent_driver_msgs.srv import CallTool

    calls = []

    def serve(request, response):
        calls.append(request)
        args = json.loads(request.arguments_json)
        response.ok = request.function_name == "get_leading_object_detection"
        response.text = f"{request.function_name} at {request.frame_stamp.sec}.{request.frame_stamp.nanosec:09d}"
        response.result_json = json.dumps({"echo": args, "count": len(args)}, sort_keys=True)
        response.error = "" if response.ok else f"unknown function {request.function_name}"
        return response

    ros.b.create_service(CallTool, "/agent_driver/call_tool", serve)
    client = ros.a.create_client(CallTool, "/agent_driver/call_tool")
    ros.spin_until(client.service_is_ready, what="the CallTool server")

    def call(name, args):
        req = CallTool.Request(function_name=name, arguments_json=json.dumps(args))
        req.frame_stamp.sec, req.frame_stamp.nanosec = 1_533_151_603, 47_000_000
        future = client.call_async(req)
        ros.spin_until(future.done, what=f"the reply to {name}")
        return future.result()

    ok = call("get_leading_object_detection", {"range_m": 40.0, "lane": "ego"})
    assert ok.ok is True
    assert ok.text == "get_leading_object_detection at 1533151603.047000000"
    assert json.loads(ok.result_json) == {"echo": {"range_m": 40.0, "lane": "ego"}, "count": 2}
    assert ok.error == ""

    bad = call("no_such_tool", {})
    assert bad.ok is False
    assert bad.error == "unknown function no_such_tool"
    assert json.loads(bad.result_json) == {"echo": {}, "count": 0}

    assert [c.function_name for c in calls] == ["get_leading_object_detection", "no_such_tool"]
    services = dict(ros.a.get_service_names_and_types())
    assert services["/agent_driver/call_tool"] == ["agent_driver_msgs/srv/CallTool"]
