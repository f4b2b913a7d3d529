"""Cyclone DDS finds nothing malformed in what our nodes send, and their discovery
samples carry source timestamps.

The preemptive ACKNACK of launch_scripts/patches/rustdds-0.15.1-preemptive-acknack.patch
uses bitmapBase 0 only towards eProsima (Fast DDS) peers, which answer it at once only
in that form; RTPS requires bitmapBase >= 1, and Cyclone drops base 0 and logs
"malformed packet received from vendor 1.18" (vendor 1.18 = RustDDS). Here Python
`cyclonedds` runs with its full tracing on (category `trace`) into a file, while graph_probe (RMW_IMPLEMENTATION=rmw_cyclonedds_cpp)
discovers it, matches its endpoints (every reliable reader of graph_probe sends a
preemptive ACKNACK to the matching Cyclone writer: SEDP's built-in ones and the service
request reader) and answers service calls. The trace must show the RustDDS participant
discovered, and no malformed packet; and every DATA of a RustDDS built-in discovery
writer (SPDP, SEDP, participant message) must follow an INFO_TS in its message
(launch_scripts/patches/rustdds-0.15.1-discovery-timestamps.patch; without it Fast DDS
lost early discovery samples, docs/interop.md). As a control that the trace would show one, the
test then sends Cyclone one ACKNACK with bitmapBase 0 itself (vendor 1.18, over UDP to
the domain's metatraffic unicast ports) and requires Cyclone to report it.
"""

import os
import re
import socket
import struct
import time

import pytest
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

import cyclone_types as ct
from peers.cyclone_peer import ROS_QOS, ServiceClient, valid, wait_until
from peers.probe_harness import GraphProbe

TRACED_XML = """<?xml version="1.0" encoding="UTF-8"?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General><Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces></General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
    <Tracing>
      <Category>trace</Category>
      <OutputFile>{trace}</OutputFile>
    </Tracing>
  </Domain>
</CycloneDDS>
"""


@pytest.fixture
def traced_dp(ros_domain_id, tmp_path, monkeypatch):
    """A Cyclone participant on a fresh domain (so the config below is read), traced."""
    trace = tmp_path / "cyclone.trace"
    config = tmp_path / "cyclonedds.xml"
    config.write_text(TRACED_XML.format(trace=trace))
    monkeypatch.setenv("CYCLONEDDS_URI", config.as_uri())
    participant = DomainParticipant(ros_domain_id)
    yield participant, trace
    participant.__del__()


def test_cyclone_sees_wellformed_timestamped_traffic_from_rustdds(traced_dp, ros_domain_id, tmp_path):
    dp, trace = traced_dp
    with GraphProbe((), domain_id=ros_domain_id, rmw="rmw_cyclonedds_cpp", log_dir=tmp_path) as probe:
        probe.wait_for("ready", timeout=20)
        chatter = DataReader(dp, Topic(dp, "rt/chatter", ct.String), qos=ROS_QOS)
        heard = []

        def poll():
            heard.extend(valid(chatter.take(N=32)))
            return len(heard) >= 3

        wait_until(poll, 20, "3 chatter messages from graph_probe", probe.describe)
        client = ServiceClient(dp, "/probe/set_flag", ct.SetBool_Request, ct.SetBool_Response)
        client.wait_for_service(15.0, probe.describe)
        for flag in (True, False, True):
            reply = client.call(data=flag, diag=probe.describe)
            assert reply.success is flag

    text = trace.read_text(errors="replace")
    # the tracing works and saw RustDDS: a GUID prefix that starts with its vendor id 01 12
    assert re.search(r"SPDP ST0 112[0-9a-f]{4}:", text), f"trace shows no RustDDS participant:\n{text[-3000:]}"
    malformed = [line for line in text.splitlines() if "malformed" in line.lower()]
    assert not malformed, "Cyclone found malformed packets:\n" + "\n".join(malformed[:20])
    stamped, unstamped = discovery_data_timestamps(text)
    assert not unstamped, "RustDDS discovery DATA without INFO_TS:\n" + "\n".join(unstamped[:20])
    assert stamped >= 4, f"only {stamped} RustDDS discovery DATA submessages in the trace"

    # control: the base-0 ACKNACK the old patch sent to everyone is reported
    send_base0_acknack(dp, ros_domain_id)
    wait_until(lambda: "malformed" in trace.read_text(errors="replace").lower(), 5,
               "Cyclone to report the control ACKNACK with bitmapBase 0 as malformed")


# Cyclone's receive trace: one HDR line per message, then one line per submessage.
HDR = re.compile(r"recv: HDR\(\S+ vendor (\d+\.\d+)\)")
INFOTS = re.compile(r"recv: INFOTS\((?!invalid)")
# DATA from a built-in writer: entity kind c2 (keyed built-in writer)
BUILTIN_DATA = re.compile(r"recv: DATA\([0-9a-f]+:[0-9a-f]+:[0-9a-f]+:[0-9a-f]*c2 ->")


def discovery_data_timestamps(text):
    """(number of stamped, list of unstamped) built-in DATA submessages from vendor 1.18."""
    stamped, unstamped = 0, []
    vendor, has_ts = None, False
    for line in text.splitlines():
        if (m := HDR.search(line)) is not None:
            vendor, has_ts = m.group(1), False
        elif "recv: INFOTS(" in line:
            has_ts = INFOTS.search(line) is not None
        elif vendor == "1.18" and BUILTIN_DATA.search(line):
            if has_ts:
                stamped += 1
            else:
                unstamped.append(line)
    return stamped, unstamped


def send_base0_acknack(dp, domain_id):
    """One RTPS message from "vendor 1.18": INFO_DST (the Cyclone participant) and an
    ACKNACK from SEDP's publications reader to its writer with bitmapBase 0, numBits 0."""
    header = b"RTPS" + bytes([2, 3, 0x01, 0x12]) + bytes([0x01, 0x12]) + os.urandom(10)
    info_dst = struct.pack("<BBH", 0x0E, 0x01, 12) + dp.guid.bytes[:12]
    body = (bytes([0, 0, 3, 0xC7]) + bytes([0, 0, 3, 0xC2])  # reader id, writer id
            + struct.pack("<iII", 0, 0, 0)  # bitmapBase (high, low) = 0, numBits 0
            + struct.pack("<i", 1))  # count
    acknack = struct.pack("<BBH", 0x06, 0x01, len(body)) + body
    packet = header + info_dst + acknack
    base = 7400 + 250 * domain_id + 10  # metatraffic unicast port of participant index 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for index in range(8):
            s.sendto(packet, ("127.0.0.1", base + 2 * index))
    time.sleep(0.1)
