"""Real ROS 2 Jazzy rclpy (rmw_fastrtps_cpp) against the Rust graph_probe node.

graph_probe runs with RMW_IMPLEMENTATION unset, so its services use the Fast DDS
(Enhanced) wire mapping. Every check goes through rclpy's own encoder, decoder and graph
cache, so our Rust side is judged by an independent implementation:
topics, echoed messages field by field, services in both directions, parameter services,
the graph API, ROS arguments, and the first call of fresh clients (the RustDDS 3 s stall).
"""

import array
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import NodeNameNonExistentError
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import (
    Accel, AccelWithCovariance, AccelWithCovarianceStamped, Point, Point32, Polygon, Pose,
    PoseStamped, PoseWithCovariance, Quaternion, Twist, TwistWithCovariance, Vector3,
)
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterType
from std_msgs.msg import Header, String
from std_srvs.srv import SetBool, Trigger
from agent_driver_msgs.msg import PlanResult, StageLatency
from agent_driver_msgs.srv import CallTool
from autoware_perception_msgs.msg import (
    DetectedObject, DetectedObjectKinematics, DetectedObjects, ObjectClassification, Shape,
)
from autoware_planning_msgs.msg import Trajectory, TrajectoryPoint

from peers.msgcompare import differences
from peers.probe_harness import GraphProbe

PEERS = Path(__file__).resolve().parent / "peers"
ROS_DEFAULT_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
)
PARAM_SERVICES = [
    ("get_parameters", "rcl_interfaces/srv/GetParameters"),
    ("set_parameters", "rcl_interfaces/srv/SetParameters"),
    ("list_parameters", "rcl_interfaces/srv/ListParameters"),
    ("describe_parameters", "rcl_interfaces/srv/DescribeParameters"),
    ("get_parameter_types", "rcl_interfaces/srv/GetParameterTypes"),
    ("set_parameters_atomically", "rcl_interfaces/srv/SetParametersAtomically"),
]
ECHO_TOPICS = [
    ("/probe/odom", "nav_msgs/msg/Odometry"),
    ("/probe/pose", "geometry_msgs/msg/PoseStamped"),
    ("/probe/accel", "geometry_msgs/msg/AccelWithCovarianceStamped"),
    ("/probe/plan", "agent_driver_msgs/msg/PlanResult"),
    ("/probe/detections", "autoware_perception_msgs/msg/DetectedObjects"),
    ("/probe/trajectory", "autoware_planning_msgs/msg/Trajectory"),
]
FIRST_CALL_RUNS = 8
FIRST_CALL_LIMIT_S = 1.5


# ---------------------------------------------------------------------------- helpers


class RclpyPeer:
    """A node and an executor on the test's rclpy context (conftest's `rclpy_context`)."""

    def __init__(self, context, name="interop_tester"):
        self.context = context
        self.node = rclpy.create_node(name, context=context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin(self, timeout=0.05):
        self.executor.spin_once(timeout_sec=timeout)

    def spin_until(self, cond, timeout, what, diag=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return
            self.spin()
        if cond():
            return
        extra = "" if diag is None else "\n" + diag()
        raise AssertionError(f"timed out after {timeout} s waiting for {what}{extra}")

    def call(self, client, request, timeout=10.0, diag=None):
        assert client.wait_for_service(timeout_sec=10.0), f"service {client.srv_name} not available"
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"the response of {client.srv_name}", diag)
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def to_plain(value):
    """An rclpy message as plain dicts/lists/numbers, for comparison and for diff paths."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: to_plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
        return [to_plain(v) for v in value]
    if isinstance(value, numpy.generic):
        return value.item()
    if isinstance(value, bytes):
        return list(value)
    return value


def stamp(sec, nanosec):
    return Time(sec=sec, nanosec=nanosec)


def covariance(seed):
    # Distinct, non-trivial values in every cell: a swapped or shifted element shows up.
    return [round(seed + 0.37 * i - 0.011 * i * i, 6) for i in range(36)]


def make_odometry():
    return Odometry(
        header=Header(stamp=stamp(1_700_000_123, 456_789_012), frame_id="odom"),
        child_frame_id="base_link",
        pose=PoseWithCovariance(
            pose=Pose(
                position=Point(x=1234.5678, y=-98.765, z=0.125),
                orientation=Quaternion(x=0.0, y=0.0, z=0.38268343236508984, w=0.9238795325112867),
            ),
            covariance=covariance(0.01),
        ),
        twist=TwistWithCovariance(
            twist=Twist(linear=Vector3(x=8.75, y=-0.5, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0625)),
            covariance=covariance(-2.5),
        ),
    )


def make_pose():
    return PoseStamped(
        header=Header(stamp=stamp(42, 999_999_999), frame_id="map"),
        pose=Pose(position=Point(x=-1.5, y=2.25, z=1e-9), orientation=Quaternion(x=0.5, y=-0.5, z=0.5, w=0.5)),
    )


def make_accel():
    return AccelWithCovarianceStamped(
        header=Header(stamp=stamp(7, 1), frame_id="base_link"),
        accel=AccelWithCovariance(
            accel=Accel(linear=Vector3(x=1.5, y=-0.25, z=9.80665), angular=Vector3(x=0.001, y=-0.002, z=0.003)),
            covariance=covariance(100.0),
        ),
    )


def make_plan():
    waypoints = [Point(x=0.5 * (i + 1), y=0.02 * i * i, z=0.0) for i in range(6)]
    text_frame = [Point(x=-p.y, y=p.x, z=0.0) for p in waypoints]
    return PlanResult(
        header=Header(stamp=stamp(1_700_000_200, 500_000_000), frame_id="base_link"),
        waypoints=waypoints,
        text_frame_waypoints=text_frame,
        waypoints_before_reflection=[],
        driving_plan="change_lane_to_left with a deceleration",
        source=PlanResult.SOURCE_REFLECTED,
        reason="collision at 1.5 s with a pedestrian crossing — re-planned (ünïcode ok)",
        collision_before_reflection=True,
        collision_after_reflection=False,
        latencies=[
            StageLatency(stage="tool_use", seconds=0.125),
            StageLatency(stage="memory", seconds=0.0375),
            StageLatency(stage="", seconds=0.0),
        ],
        llm_calls=7,
        prompt_tokens=4_294_967_295,
        completion_tokens=512,
        invalid_outputs=1,
    )


def make_detections():
    car = DetectedObject(
        existence_probability=0.875,
        classification=[
            ObjectClassification(label=ObjectClassification.CAR, probability=0.75),
            ObjectClassification(label=ObjectClassification.TRUCK, probability=0.25),
        ],
        kinematics=DetectedObjectKinematics(
            pose_with_covariance=PoseWithCovariance(
                pose=Pose(position=Point(x=15.0, y=-3.5, z=0.75), orientation=Quaternion(z=0.7071, w=0.7071)),
                covariance=covariance(0.5),
            ),
            has_position_covariance=True,
            orientation_availability=DetectedObjectKinematics.SIGN_UNKNOWN,
            twist_with_covariance=TwistWithCovariance(
                twist=Twist(linear=Vector3(x=5.5, y=0.0, z=0.0)), covariance=covariance(3.0)
            ),
            has_twist=True,
            has_twist_covariance=False,
        ),
        shape=Shape(
            type=Shape.POLYGON,
            footprint=Polygon(points=[
                Point32(x=2.25, y=0.875, z=0.0), Point32(x=-2.25, y=0.875, z=0.0),
                Point32(x=-2.25, y=-0.875, z=0.0), Point32(x=2.25, y=-0.875, z=0.0),
            ]),
            dimensions=Vector3(x=4.5, y=1.75, z=1.5),
        ),
    )
    pedestrian = DetectedObject(
        existence_probability=1.0,
        classification=[ObjectClassification(label=ObjectClassification.PEDESTRIAN, probability=0.5)],
        kinematics=DetectedObjectKinematics(
            orientation_availability=DetectedObjectKinematics.AVAILABLE,
        ),
        shape=Shape(type=Shape.CYLINDER, footprint=Polygon(points=[]), dimensions=Vector3(x=0.5, y=0.5, z=1.75)),
    )
    return DetectedObjects(header=Header(stamp=stamp(99, 250_000_000), frame_id="base_link"), objects=[car, pedestrian])


def make_trajectory():
    points = []
    for i in range(10):
        points.append(TrajectoryPoint(
            time_from_start=Duration(sec=i // 2, nanosec=(i % 2) * 500_000_000),
            pose=Pose(position=Point(x=1.1 * i, y=-0.05 * i, z=0.0), orientation=Quaternion(z=0.01 * i, w=1.0)),
            longitudinal_velocity_mps=5.0 + 0.5 * i,
            lateral_velocity_mps=-0.125 * i,
            acceleration_mps2=-0.75,
            heading_rate_rps=0.015625 * i,
            front_wheel_angle_rad=0.0078125 * i,
            rear_wheel_angle_rad=-0.0,
        ))
    return Trajectory(header=Header(stamp=stamp(3, 3), frame_id="map"), points=points)


ECHO_CASES = {
    "odom": ("/probe/odom", Odometry, make_odometry),
    "pose": ("/probe/pose", PoseStamped, make_pose),
    "accel": ("/probe/accel", AccelWithCovarianceStamped, make_accel),
    "plan": ("/probe/plan", PlanResult, make_plan),
    "detections": ("/probe/detections", DetectedObjects, make_detections),
    "trajectory": ("/probe/trajectory", Trajectory, make_trajectory),
}


# ---------------------------------------------------------------------------- fixtures


@pytest.fixture
def peer(rclpy_context):
    p = RclpyPeer(rclpy_context)
    yield p
    p.close()


@pytest.fixture
def start_probe(ros_domain_id, tmp_path):
    """Starts graph_probe (Fast DDS mapping) with the given ROS args; stops all at teardown."""
    started = []

    def start(*ros_args, tag="graph_probe", wait_ready=True):
        probe = GraphProbe(ros_args, domain_id=ros_domain_id, log_dir=tmp_path, tag=tag)
        started.append(probe)
        probe.start()
        if wait_ready:
            probe.wait_for("ready", timeout=20)
        return probe

    yield start
    for probe in started:
        probe.stop()


@pytest.fixture
def probe(start_probe):
    return start_probe()


def collect_chatter(peer, topic, count, probe, prefix="", timeout=15.0):
    """The first `count` messages on `topic` that start with `prefix` (older ones skipped)."""
    heard = []

    def keep(msg):
        if msg.data.startswith(prefix):
            heard.append(msg.data)

    sub = peer.node.create_subscription(String, topic, keep, ROS_DEFAULT_QOS)
    try:
        peer.spin_until(lambda: len(heard) >= count, timeout, f"{count} messages {prefix!r}... on {topic}",
                        probe.describe)
    finally:
        peer.node.destroy_subscription(sub)
    return heard[:count]


def assert_counting(messages, greeting):
    numbers = []
    for text in messages:
        m = re.fullmatch(re.escape(greeting) + r" (\d+)", text)
        assert m, f"chatter message {text!r} is not '{greeting} <n>'"
        numbers.append(int(m.group(1)))
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers))), f"not consecutive: {numbers}"


# ---------------------------------------------------------------------------- tests


def test_ready_and_clean_shutdown_on_sigint_and_sigterm(start_probe):
    for sig in (signal.SIGINT, signal.SIGTERM):
        probe = start_probe(tag=f"graph_probe_{sig.name}")
        assert probe.wait_for("ready")["node"] == "/graph_probe"
        rc = probe.stop(sig)
        assert probe.matching("shutdown"), f"no shutdown event after {sig.name}\n{probe.describe()}"
        assert rc == 0, f"exit status {rc} after {sig.name}\n{probe.describe()}"


def test_chatter_reaches_rclpy(peer, probe):
    heard = collect_chatter(peer, "/chatter", 5, probe)
    assert_counting(heard, "hello")


@pytest.mark.parametrize("case", list(ECHO_CASES))
def test_echo_is_field_for_field_identical(peer, probe, case):
    topic, msg_type, make = ECHO_CASES[case]
    sent = make()
    echoes = []
    pub = peer.node.create_publisher(msg_type, topic, ROS_DEFAULT_QOS)
    peer.node.create_subscription(msg_type, topic + "_echo", echoes.append, ROS_DEFAULT_QOS)
    # Keep publishing at a low rate until the echo arrives: the first samples may go out
    # before the Rust reader has matched our writer.
    deadline = time.monotonic() + 20.0
    next_pub = 0.0
    while not echoes and time.monotonic() < deadline:
        if time.monotonic() >= next_pub:
            pub.publish(sent)
            next_pub = time.monotonic() + 0.3
        peer.spin(0.05)
    assert echoes, f"no echo on {topic}_echo within 20 s\n{probe.describe()}"
    want = to_plain(sent)
    diff = differences(want, to_plain(echoes[0]))
    assert not diff, f"echo on {topic}_echo differs:\n" + "\n".join(diff[:30])
    # graph_probe's own decoded view (its JSON line) must hold the same values.
    received = probe.wait_for("received", pred=lambda e: e.get("topic") == topic, timeout=5)
    diff = differences(want, received.get("value"), "value")
    assert not diff, f"graph_probe decoded {topic} differently:\n" + "\n".join(diff[:30])


def test_set_flag_service(peer, probe):
    client = peer.node.create_client(SetBool, "/probe/set_flag")
    for flag in (True, False, True):
        response = peer.call(client, SetBool.Request(data=flag), diag=probe.describe)
        assert response.success is flag
        assert response.message == f"flag set to {'true' if flag else 'false'} by /graph_probe"


def test_call_tool_service(peer, probe):
    client = peer.node.create_client(CallTool, "/probe/call_tool")
    arguments = json.dumps({"object_id": 3, "horizon_s": [0.5, 1.0], "note": "ñ"}, ensure_ascii=False)
    request = CallTool.Request(
        frame_stamp=stamp(1_700_000_000, 5), function_name="get_leading_object_future_trajectory",
        arguments_json=arguments,
    )
    response = peer.call(client, request, diag=probe.describe)
    assert response.ok is True
    assert response.text == "called get_leading_object_future_trajectory"
    assert response.result_json == arguments
    assert response.error == ""


def test_graph_probe_calls_rclpy_trigger_service(peer, start_probe):
    calls = []

    def serve(request, response):
        calls.append(time.monotonic())
        response.success = True
        response.message = f"triggered #{len(calls)}"
        return response

    peer.node.create_service(Trigger, "/peer/trigger", serve)
    probe = start_probe("-p", "call_service:=/peer/trigger", "-p", "call_count:=3", wait_ready=False)
    results = probe.wait_for("call_result", count=3, timeout=30, spin=peer.spin)
    assert not probe.matching("call_error"), probe.describe()
    assert [r["success"] for r in results] == [True, True, True]
    assert [r["message"] for r in results] == ["triggered #1", "triggered #2", "triggered #3"]
    assert len(calls) == 3


def test_graph_probe_reports_call_error_without_service(start_probe):
    probe = start_probe("-p", "call_service:=/peer/nobody_serves_this", wait_ready=False)
    error = probe.wait_for("call_error", timeout=25)
    assert error.get("error"), f"empty call_error: {error}"
    assert not probe.matching("call_result")


def test_parameter_services_with_async_parameter_client(peer, probe):
    params = AsyncParameterClient(peer.node, "graph_probe")
    assert params.wait_for_services(timeout_sec=15.0), f"parameter services not ready\n{probe.describe()}"

    def done(future, what):
        peer.spin_until(future.done, 10.0, what, probe.describe)
        return future.result()

    listed = done(params.list_parameters(), "list_parameters")
    assert {"greeting", "publish_period", "call_service", "call_count"} <= set(listed.result.names), listed

    names = ["greeting", "publish_period", "call_service", "call_count"]
    values = done(params.get_parameters(names), "get_parameters").values
    assert [v.type for v in values] == [
        ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_DOUBLE,
        ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_INTEGER,
    ]
    assert values[0].string_value == "hello"
    assert values[1].double_value == 0.1
    assert values[2].string_value == ""
    assert values[3].integer_value == 1

    types = done(params.get_parameter_types(names), "get_parameter_types").types
    assert list(types) == [ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_DOUBLE,
                           ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_INTEGER]

    described = done(params.describe_parameters(["greeting", "publish_period"]), "describe_parameters")
    assert [(d.name, d.type) for d in described.descriptors] == [
        ("greeting", ParameterType.PARAMETER_STRING), ("publish_period", ParameterType.PARAMETER_DOUBLE),
    ]

    result = done(params.set_parameters([Parameter("greeting", Parameter.Type.STRING, "bonjour")]), "set_parameters")
    assert [r.successful for r in result.results] == [True], result
    assert done(params.get_parameters(["greeting"]), "get_parameters").values[0].string_value == "bonjour"
    # A message in flight when the set landed may still carry the old greeting.
    assert_counting(collect_chatter(peer, "/chatter", 3, probe, prefix="bonjour "), "bonjour")

    atomic = done(
        params.set_parameters_atomically([Parameter("greeting", Parameter.Type.STRING, "salut")]),
        "set_parameters_atomically",
    )
    assert atomic.result.successful, atomic
    assert_counting(collect_chatter(peer, "/chatter", 3, probe, prefix="salut "), "salut")


def test_parameter_set_with_wrong_type_is_rejected(peer, probe):
    params = AsyncParameterClient(peer.node, "graph_probe")
    assert params.wait_for_services(timeout_sec=15.0), probe.describe()
    future = params.set_parameters([Parameter("publish_period", Parameter.Type.STRING, "fast")])
    peer.spin_until(future.done, 10.0, "set_parameters", probe.describe)
    result = future.result().results
    assert len(result) == 1 and result[0].successful is False, result
    assert result[0].reason, "a rejected set must say why"
    future = params.get_parameters(["publish_period"])
    peer.spin_until(future.done, 10.0, "get_parameters", probe.describe)
    value = future.result().values[0]
    assert (value.type, value.double_value) == (ParameterType.PARAMETER_DOUBLE, 0.1)
    assert probe.alive(), probe.describe()


def wait_graph(peer, probe, what, check, timeout=15.0):
    """Polls an rclpy graph query until `check()` holds (the graph cache fills asynchronously)."""
    last = {}

    def ok():
        try:
            last["value"] = check()
            return last["value"] is True
        except NodeNameNonExistentError as e:
            last["value"] = repr(e)
            return False

    peer.spin_until(ok, timeout, f"{what} (last: {last.get('value')})", probe.describe)


def test_graph_api_lists_node_topics_and_services(peer, probe):
    node = peer.node
    wait_graph(peer, probe, "node /graph_probe",
               lambda: ("graph_probe", "/") in node.get_node_names_and_namespaces())

    expected_topics = {"/chatter": "std_msgs/msg/String"}
    for topic, type_name in ECHO_TOPICS:
        expected_topics[topic] = type_name
        expected_topics[topic + "_echo"] = type_name

    def topics_ok():
        topics = dict(node.get_topic_names_and_types())
        return all(topics.get(t) == [ty] for t, ty in expected_topics.items()) or topics

    wait_graph(peer, probe, "topics", topics_ok)

    expected_services = {"/probe/set_flag": "std_srvs/srv/SetBool",
                         "/probe/call_tool": "agent_driver_msgs/srv/CallTool"}
    for name, type_name in PARAM_SERVICES:
        expected_services[f"/graph_probe/{name}"] = type_name

    def services_ok():
        services = dict(node.get_service_names_and_types_by_node("graph_probe", "/"))
        return all(services.get(s) == [ty] for s, ty in expected_services.items()) or services

    wait_graph(peer, probe, "services of /graph_probe", services_ok)

    expected_pubs = {"/chatter": "std_msgs/msg/String"}
    expected_pubs.update({t + "_echo": ty for t, ty in ECHO_TOPICS})

    def publishers_ok():
        pubs = dict(node.get_publisher_names_and_types_by_node("graph_probe", "/"))
        return all(pubs.get(t) == [ty] for t, ty in expected_pubs.items()) or pubs

    wait_graph(peer, probe, "publishers of /graph_probe", publishers_ok)

    def subscribers_ok():
        subs = dict(node.get_subscriber_names_and_types_by_node("graph_probe", "/"))
        return all(subs.get(t) == [ty] for t, ty in ECHO_TOPICS) or subs

    wait_graph(peer, probe, "subscriptions of /graph_probe", subscribers_ok)


def test_ros_args_rename_node_namespace_and_set_parameter(peer, start_probe):
    probe = start_probe("-r", "__node:=renamed", "-r", "__ns:=/ns1", "-p", "greeting:=hi")
    assert probe.wait_for("ready")["node"] == "/ns1/renamed"
    node = peer.node
    wait_graph(peer, probe, "node /ns1/renamed",
               lambda: ("renamed", "/ns1") in node.get_node_names_and_namespaces())
    wait_graph(peer, probe, "publisher /ns1/chatter of /ns1/renamed",
               lambda: dict(node.get_publisher_names_and_types_by_node("renamed", "/ns1")).get("/ns1/chatter")
               == ["std_msgs/msg/String"])
    wait_graph(peer, probe, "parameter services under /ns1/renamed",
               lambda: "/ns1/renamed/get_parameters"
               in dict(node.get_service_names_and_types_by_node("renamed", "/ns1")))
    assert_counting(collect_chatter(peer, "/ns1/chatter", 4, probe), "hi")
    client = node.create_client(SetBool, "/probe/set_flag")
    response = peer.call(client, SetBool.Request(data=True), diag=probe.describe)
    assert response.message == "flag set to true by /ns1/renamed"


def test_ros_args_remap_and_params_file(peer, start_probe, tmp_path):
    params_file = tmp_path / "probe.param.yaml"
    params_file.write_text(
        "graph_probe:\n  ros__parameters:\n    greeting: from_file\n    publish_period: 0.05\n"
    )
    probe = start_probe("--params-file", str(params_file), "-r", "chatter:=/other")
    assert_counting(collect_chatter(peer, "/other", 4, probe), "from_file")
    params = AsyncParameterClient(peer.node, "graph_probe")
    assert params.wait_for_services(timeout_sec=15.0), probe.describe()
    future = params.get_parameters(["publish_period"])
    peer.spin_until(future.done, 10.0, "get_parameters", probe.describe)
    assert future.result().values[0].double_value == 0.05


def test_first_call_of_fresh_rclpy_clients_is_fast(probe, ros_domain_id, capsys):
    # The long-running server: let its discovery settle before the fresh clients come.
    time.sleep(1.0)
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    env.pop("RMW_IMPLEMENTATION", None)
    times = []
    for run in range(FIRST_CALL_RUNS):
        done = subprocess.run(
            [sys.executable, str(PEERS / "first_call.py"), "/probe/set_flag"],
            env=env, capture_output=True, text=True, timeout=40,
        )
        lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
        assert lines, f"run {run}: no result line (rc {done.returncode})\n{done.stdout}\n{done.stderr[-2000:]}"
        result = json.loads(lines[-1])
        assert result["ok"], f"run {run}: {result}\n{done.stderr[-2000:]}\n{probe.describe()}"
        assert result["success"] is True and result["message"] == "flag set to true by /graph_probe"
        times.append(result["call_s"])
    with capsys.disabled():
        print(f"\nfirst-call latency of {FIRST_CALL_RUNS} fresh rclpy clients (s): "
              + ", ".join(f"{t:.4f}" for t in times) + f"; max {max(times):.4f}")
    slow = [t for t in times if t >= FIRST_CALL_LIMIT_S]
    assert not slow, (
        f"{len(slow)}/{FIRST_CALL_RUNS} first calls took >= {FIRST_CALL_LIMIT_S} s: {times} "
        "(about 3.0 s = the RustDDS preemptive-ACKNACK stall: is the binary built with "
        "launch_scripts/cargo_patched.sh?)"
    )
    assert all(math.isfinite(t) for t in times)
