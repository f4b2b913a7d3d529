"""Helpers for Python `cyclonedds` peers that talk to our nodes the way rmw_cyclonedds does:
loopback configuration, ROS's default QoS, and a service client that puts the
`{uint64 guid; int64 seq}` request header in front of the payload and matches replies by it.
"""

import time

from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

# Reliable / volatile / keep-last 10, ROS's default and its services' QoS (Cyclone's own
# reader default is best effort).
ROS_QOS = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=200)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(10),
)
U64 = 0xFFFF_FFFF_FFFF_FFFF
# Loopback only; ParticipantIndex auto puts Cyclone on the well-known unicast ports that
# RustDDS's localhost SPDP targets, so discovery does not wait for multicast on lo.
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
# A reply written right after both endpoints match can be skipped by a fresh Cyclone
# volatile reader; give discovery a moment to settle before the first call.
SETTLE_S = 0.5


def valid(samples):
    """Drops the InvalidSample that Cyclone returns when a writer goes away."""
    return [s for s in samples if not isinstance(s, InvalidSample)]


def wait_until(cond, timeout, what, diag=None, step=0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(step)
    if not cond():
        raise AssertionError(f"timed out after {timeout} s waiting for {what}" + ("" if diag is None else "\n" + diag()))


class ServiceClient:
    """A client of ROS service `service` in rmw_cyclonedds' wire format."""

    def __init__(self, dp, service, req_type, resp_type):
        self.service = service
        self.req_type = req_type
        self.writer = DataWriter(dp, Topic(dp, f"rq{service}Request", req_type), qos=ROS_QOS)
        self.reader = DataReader(dp, Topic(dp, f"rr{service}Reply", resp_type), qos=ROS_QOS)
        # rmw_cyclonedds uses the request writer's instance handle; the binding returns it signed.
        self.guid = self.writer.instance_handle & U64
        self.seq = 0
        self.ready = False

    def matched(self):
        return (self.writer.get_publication_matched_status().current_count > 0
                and self.reader.get_subscription_matched_status().current_count > 0)

    def wait_for_service(self, timeout=20.0, diag=None):
        if not self.ready:
            wait_until(self.matched, timeout, f"service {self.service} to match", diag)
            time.sleep(SETTLE_S)
            self.ready = True

    def send(self, **fields):
        """Writes one request; returns its sequence number (for `receive`)."""
        self.seq += 1
        self.writer.write(self.req_type(guid=self.guid, seq=self.seq, **fields))
        return self.seq

    def receive(self, seq, timeout=10.0, diag=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for reply in valid(self.reader.take(N=16)):
                if reply.guid == self.guid and reply.seq == seq:
                    return reply
            time.sleep(0.002)
        raise AssertionError(f"no reply to {self.service} seq {seq} within {timeout} s"
                             + ("" if diag is None else "\n" + diag()))

    def call(self, timeout=10.0, diag=None, **fields):
        self.wait_for_service(diag=diag)
        return self.receive(self.send(**fields), timeout, diag)
