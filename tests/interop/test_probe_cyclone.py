"""Python `cyclonedds` as an rmw_cyclonedds-style peer of the Rust graph_probe node.

graph_probe runs with RMW_IMPLEMENTATION=rmw_cyclonedds_cpp, so its services carry the
rmw_cyclonedds request header `{uint64 guid; int64 seq}` in band. The peer's types are typed
by hand from the .msg files (cyclone_types.py), an encoder independent of our codegen.
Covers: chatter Rust -> Python, echo of Odometry and PlanResult field by field, a service
call with the header echoed unchanged, graph_probe calling a Python-served Trigger, and
`ros2 param`-style get/set/list of graph_probe's parameters.
"""

import dataclasses
import os
import re
import time

import pytest
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

import cyclone_types as ct
from peers.msgcompare import differences
from peers.probe_harness import GraphProbe

# Reliable / volatile / keep-last 10: ROS's default and its services' QoS. Cyclone's own
# reader default is best effort, which would not match a reliable-only expectation.
ROS_QOS = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(10),
)
U64 = 0xFFFF_FFFF_FFFF_FFFF
# Loopback only; ParticipantIndex auto puts Cyclone on the well-known unicast ports that
# RustDDS's localhost SPDP targets, so discovery does not depend on multicast on lo.
CYCLONE_XML = """<?xml version="1.0" encoding="UTF-8"?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General><Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces></General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
"""
# After both service endpoints match, a reply written at once can be skipped by a fresh
# Cyclone volatile reader (interop-probe.md pitfall 2); give discovery a moment to settle.
SETTLE_S = 0.5


# ---------------------------------------------------------------------------- helpers


def valid(samples):
    """Drops the InvalidSample that Cyclone returns when a writer goes away."""
    return [s for s in samples if not isinstance(s, InvalidSample)]


def plain(sample):
    return dataclasses.asdict(sample)


def wait_until(cond, timeout, what, diag=None, step=0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(step)
    if cond():
        return
    raise AssertionError(f"timed out after {timeout} s waiting for {what}" + ("" if diag is None else "\n" + diag()))


class CycloneServiceClient:
    """A service client that speaks rmw_cyclonedds' wire format."""

    def __init__(self, dp, service, req_type, resp_type):
        self.service = service
        self.req_type = req_type
        self.writer = DataWriter(dp, Topic(dp, f"rq{service}Request", req_type), qos=ROS_QOS)
        self.reader = DataReader(dp, Topic(dp, f"rr{service}Reply", resp_type), qos=ROS_QOS)
        # rmw_cyclonedds uses the request writer's instance handle; the binding returns it signed.
        self.guid = self.writer.instance_handle & U64
        self.seq = 0
        self.foreign = []

    def matched(self):
        return (self.writer.get_publication_matched_status().current_count > 0
                and self.reader.get_subscription_matched_status().current_count > 0)

    def wait_for_service(self, timeout, diag=None):
        wait_until(self.matched, timeout, f"service {self.service} to match", diag)
        time.sleep(SETTLE_S)

    def call(self, timeout=5.0, seq=None, diag=None, **fields):
        self.seq = self.seq + 1 if seq is None else seq
        request = self.req_type(guid=self.guid, seq=self.seq, **fields)
        self.writer.write(request)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for reply in valid(self.reader.take(N=16)):
                if reply.guid == self.guid and reply.seq == self.seq:
                    return reply
                self.foreign.append(reply)
            time.sleep(0.005)
        raise AssertionError(
            f"no reply to {self.service} (guid {self.guid:#x}, seq {self.seq}) within {timeout} s; "
            f"replies with other headers: {[(r.guid, r.seq) for r in self.foreign]}"
            + ("" if diag is None else "\n" + diag())
        )


# ---------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module", autouse=True)
def cyclone_loopback_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cyclone") / "cyclonedds.xml"
    path.write_text(CYCLONE_XML)
    old = os.environ.get("CYCLONEDDS_URI")
    os.environ["CYCLONEDDS_URI"] = path.as_uri()
    yield
    if old is None:
        os.environ.pop("CYCLONEDDS_URI", None)
    else:
        os.environ["CYCLONEDDS_URI"] = old


@pytest.fixture
def dp(ros_domain_id):
    participant = DomainParticipant(ros_domain_id)
    yield participant
    # Delete the participant (and with it every reader and writer) now, not at some GC.
    participant.__del__()


@pytest.fixture
def start_probe(ros_domain_id, tmp_path):
    started = []

    def start(*ros_args, tag="graph_probe", wait_ready=True):
        probe = GraphProbe(ros_args, domain_id=ros_domain_id, rmw="rmw_cyclonedds_cpp", log_dir=tmp_path, tag=tag)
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


def read_chatter(dp, topic, count, probe, prefix="", timeout=15.0):
    reader = DataReader(dp, Topic(dp, f"rt{topic}", ct.String), qos=ROS_QOS)
    heard = []

    def poll():
        heard.extend(s.data for s in valid(reader.take(N=32)) if s.data.startswith(prefix))
        return len(heard) >= count

    wait_until(poll, timeout, f"{count} messages {prefix!r}... on rt{topic}", probe.describe)
    return heard[:count]


def assert_counting(messages, greeting):
    numbers = []
    for text in messages:
        m = re.fullmatch(re.escape(greeting) + r" (\d+)", text)
        assert m, f"chatter message {text!r} is not '{greeting} <n>'"
        numbers.append(int(m.group(1)))
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers))), f"not consecutive: {numbers}"


def make_odometry():
    cov = [round(0.25 - 0.13 * i + 0.007 * i * i, 6) for i in range(36)]
    return ct.Odometry(
        header=ct.Header(stamp=ct.Time(sec=1_700_000_321, nanosec=987_654_321), frame_id="odom"),
        child_frame_id="base_link",
        pose=ct.PoseWithCovariance(
            pose=ct.Pose(position=ct.Point(x=-511.25, y=1e-7, z=3.5),
                         orientation=ct.Quaternion(x=0.1, y=-0.2, z=0.3, w=0.9273618495495703)),
            covariance=cov,
        ),
        twist=ct.TwistWithCovariance(
            twist=ct.Twist(linear=ct.Vector3(x=12.0, y=-0.75, z=0.0), angular=ct.Vector3(x=0.0, y=0.0, z=-0.2)),
            covariance=[-c for c in reversed(cov)],
        ),
    )


def make_plan():
    waypoints = [ct.Point(x=0.75 * (i + 1), y=-0.01 * i, z=0.0) for i in range(6)]
    return ct.PlanResult(
        header=ct.Header(stamp=ct.Time(sec=1_700_000_400, nanosec=1), frame_id="base_link"),
        waypoints=waypoints,
        text_frame_waypoints=[ct.Point(x=-p.y, y=p.x, z=0.0) for p in waypoints],
        waypoints_before_reflection=[ct.Point(x=0.5, y=0.5, z=0.0)],
        driving_plan="stop",
        source="fallback",
        reason="LLM timed out after 5.0 s — fell back (ünïcode)",
        collision_before_reflection=False,
        collision_after_reflection=True,
        latencies=[ct.StageLatency(stage="ego_prompt", seconds=0.001), ct.StageLatency(stage="motion", seconds=2.5)],
        llm_calls=0,
        prompt_tokens=123_456,
        completion_tokens=4_294_967_295,
        invalid_outputs=3,
    )


ECHO_CASES = {
    "odom": ("/probe/odom", ct.Odometry, make_odometry),
    "plan": ("/probe/plan", ct.PlanResult, make_plan),
}


# ---------------------------------------------------------------------------- tests


def test_chatter_reaches_cyclone(dp, probe):
    assert probe.wait_for("ready")["node"] == "/graph_probe"
    assert_counting(read_chatter(dp, "/chatter", 5, probe), "hello")


@pytest.mark.parametrize("case", list(ECHO_CASES))
def test_echo_is_field_for_field_identical(dp, probe, case):
    topic, msg_type, make = ECHO_CASES[case]
    sent = make()
    writer = DataWriter(dp, Topic(dp, f"rt{topic}", msg_type), qos=ROS_QOS)
    reader = DataReader(dp, Topic(dp, f"rt{topic}_echo", msg_type), qos=ROS_QOS)
    echoes = []
    deadline = time.monotonic() + 20.0
    next_write = 0.0
    # Keep writing at a low rate until the echo comes back (early samples may be dropped
    # while the endpoints are still matching).
    while not echoes and time.monotonic() < deadline:
        if time.monotonic() >= next_write:
            writer.write(sent)
            next_write = time.monotonic() + 0.3
        echoes.extend(valid(reader.take(N=8)))
        time.sleep(0.01)
    assert echoes, f"no echo on rt{topic}_echo within 20 s\n{probe.describe()}"
    diff = differences(plain(sent), plain(echoes[0]))
    assert not diff, f"echo on {topic}_echo differs:\n" + "\n".join(diff[:30])
    received = probe.wait_for("received", pred=lambda e: e.get("topic") == topic, timeout=5)
    diff = differences(plain(sent), received.get("value"), "value")
    assert not diff, f"graph_probe decoded {topic} differently:\n" + "\n".join(diff[:30])


def test_set_flag_with_cyclone_header(dp, probe):
    client = CycloneServiceClient(dp, "/probe/set_flag", ct.SetBool_Request, ct.SetBool_Response)
    client.wait_for_service(15.0, probe.describe)
    # Sequence numbers chosen so that every byte of the header must come back unchanged.
    for flag, seq in ((True, 1), (False, 2), (True, 0x1234_5678_9ABC_DEF0), (False, -2)):
        reply = client.call(data=flag, seq=seq, diag=probe.describe)
        assert (reply.guid, reply.seq) == (client.guid, seq)
        assert reply.success is flag
        assert reply.message == f"flag set to {'true' if flag else 'false'} by /graph_probe"
    assert not client.foreign, f"replies with headers we never sent: {client.foreign}"


def test_graph_probe_calls_cyclone_trigger_service(dp, start_probe):
    requests = DataReader(dp, Topic(dp, "rq/peer/triggerRequest", ct.Trigger_Request), qos=ROS_QOS)
    replies = DataWriter(dp, Topic(dp, "rr/peer/triggerReply", ct.Trigger_Response), qos=ROS_QOS)
    served = []

    def serve():
        for request in valid(requests.take(N=8)):
            served.append(request)
            replies.write(ct.Trigger_Response(guid=request.guid, seq=request.seq, success=True,
                                              message=f"cyclone #{len(served)}"))
        time.sleep(0.005)

    probe = start_probe("-p", "call_service:=/peer/trigger", "-p", "call_count:=3", wait_ready=False)
    results = probe.wait_for("call_result", count=3, timeout=30, spin=serve)
    assert not probe.matching("call_error"), probe.describe()
    assert [r["success"] for r in results] == [True, True, True]
    assert [r["message"] for r in results] == ["cyclone #1", "cyclone #2", "cyclone #3"]
    assert len(served) == 3
    # One client: one guid; each call its own, increasing sequence number.
    assert len({r.guid for r in served}) == 1 and served[0].guid != 0, [(r.guid, r.seq) for r in served]
    seqs = [r.seq for r in served]
    assert seqs == sorted(set(seqs)), f"sequence numbers not distinct and increasing: {seqs}"


def test_parameters_get_set_list_like_ros2_param(dp, probe):
    diag = probe.describe
    get = CycloneServiceClient(dp, "/graph_probe/get_parameters", ct.GetParameters_Request, ct.GetParameters_Response)
    set_ = CycloneServiceClient(dp, "/graph_probe/set_parameters", ct.SetParameters_Request, ct.SetParameters_Response)
    list_ = CycloneServiceClient(dp, "/graph_probe/list_parameters", ct.ListParameters_Request,
                                 ct.ListParameters_Response)
    for client in (get, set_, list_):
        client.wait_for_service(15.0, diag)

    listed = list_.call(prefixes=[], depth=0, diag=diag).result
    assert {"greeting", "publish_period", "call_service", "call_count"} <= set(listed.names), listed

    values = get.call(names=["greeting", "publish_period", "call_count"], diag=diag).values
    assert [(v.type, v.string_value) for v in values[:1]] == [(ct.PARAMETER_STRING, "hello")]
    assert (values[1].type, values[1].double_value) == (ct.PARAMETER_DOUBLE, 0.1)
    assert (values[2].type, values[2].integer_value) == (ct.PARAMETER_INTEGER, 1)

    greeting = ct.Parameter(name="greeting", value=ct.ParameterValue(type=ct.PARAMETER_STRING, string_value="ciao"))
    results = set_.call(parameters=[greeting], diag=diag).results
    assert [r.successful for r in results] == [True], results
    assert get.call(names=["greeting"], diag=diag).values[0].string_value == "ciao"
    assert_counting(read_chatter(dp, "/chatter", 3, probe, prefix="ciao "), "ciao")

    # An unknown parameter reads as NOT_SET, as rclcpp / rclpy answer it.
    values = get.call(names=["no_such_parameter"], diag=diag).values
    assert [v.type for v in values] in ([], [ct.PARAMETER_NOT_SET]), values
