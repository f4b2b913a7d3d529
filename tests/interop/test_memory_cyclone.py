"""memory_service with Python `cyclonedds` as an rmw_cyclonedds-style client.

memory_service runs with RMW_IMPLEMENTATION=rmw_cyclonedds_cpp (Cyclone service mapping:
the `{guid, seq}` request header in band). The peer's types are typed by hand
(peers/cyclone_agent_types.py). Same checks as test_memory_rclpy.py: add, query and find
(commonsense text, chosen fields, candidates, path), bad requests ok = false.
"""

import math
import os

import pytest
from cyclonedds.domain import DomainParticipant

import cyclone_types as ct
from peers import cyclone_agent_types as at
from peers import memory_scene as ms
from peers.agent_nodes import REPO, start_node
from peers.cyclone_peer import CYCLONE_XML, ServiceClient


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
def memory(ros_domain_id, spawn, tmp_path):
    proc = start_node(
        spawn, "memory_service", f"store_path:={tmp_path / 'experience.sqlite'}", "create_if_missing:=true",
        f"commonsense.dir:={REPO / 'params' / 'commonsense'}", rmw="rmw_cyclonedds_cpp",
        ready_text="memory_service ready",
    )
    dp = DomainParticipant(ros_domain_id)
    query = ServiceClient(dp, "/agent_driver/memory/query", at.QueryMemory_Request, at.QueryMemory_Response)
    add = ServiceClient(dp, "/agent_driver/memory/add_experience", at.AddExperience_Request,
                        at.AddExperience_Response)

    class Peer:
        def diag(self):
            return proc.output()[-3000:]

        def add(self, e, **override):
            f = dict(e, **override)
            return add.call(
                diag=self.diag, ego_state=f["ego_state"], mission_goal=f["mission_goal"], history=f["history"],
                description=f["description"], driving_plan=f["driving_plan"],
                trajectory=[ct.Point(x=x, y=y, z=z) for x, y, z in f["trajectory"]], source_bag=f["source_bag"],
                source_stamp=ct.Time(sec=f["source_stamp"][0], nanosec=f["source_stamp"][1]),
                request_token=f.get("request_token", ""),
            )

        def query(self, **fields):
            q = dict(ms.QUERY, top_k=3, rerank=False, context="", commonsense_sets=[])
            q.update(fields)
            return query.call(diag=self.diag, stamp=ct.Time(sec=1_700_000_500, nanosec=0), **q)

    yield Peer()
    dp.__del__()


def check_experience(got, e, id_, score):
    assert got.id == id_
    assert (got.description, got.driving_plan, got.source_bag) == (e["description"], e["driving_plan"], e["source_bag"])
    assert [(p.x, p.y, p.z) for p in got.trajectory] == e["trajectory"]
    assert (got.source_stamp.sec, got.source_stamp.nanosec) == e["source_stamp"]
    assert math.isclose(got.score, score, rel_tol=1e-9), (got.score, score)


def test_add_then_query_over_cyclone(memory):
    r = memory.query()
    assert (r.ok, r.has_experience, r.candidates, r.path) == (True, False, [], "stage_one")
    ids = {}
    for e in ms.EXPERIENCES:
        r = memory.add(e)
        assert (r.ok, r.error) == (True, ""), r.error
        ids[e["name"]] = r.id
    by_name = {e["name"]: e for e in ms.EXPERIENCES}
    r = memory.query()
    assert (r.ok, r.error, r.has_experience, r.path) == (True, "", True, "stage_one")
    assert r.commonsense == ms.commonsense_text(REPO, "default")
    assert [c.id for c in r.candidates] == [ids[n] for n in ms.ORDER]
    for c, name in zip(r.candidates, ms.ORDER):
        check_experience(c, by_name[name], ids[name], ms.SCORES[name])
    check_experience(r.chosen, by_name["E1"], ids["E1"], ms.SCORES["E1"])

    r = memory.query(context="Night, wet road: rain since an hour.", rerank=True)
    assert r.ok is True and r.path == "stage_one_fallback"
    assert r.commonsense.startswith(ms.commonsense_text(REPO, "default") + "\n*****")
    assert r.commonsense != ms.commonsense_text(REPO, "default")


def test_bad_requests_over_cyclone(memory):
    r = memory.query(ego_state=[0.0] * 10)
    assert (r.ok, r.error) == (False, "invalid query: ego_state has 10 values, expected 9")
    r = memory.query(history=[])
    assert (r.ok, r.error) == (False, "invalid query: history has 0 values, expected 10")
    r = memory.add(ms.EXPERIENCES[0], mission_goal=[0.0, 1.0])
    assert (r.ok, r.id, r.error) == (False, 0, "invalid experience record: mission_goal has 2 values, expected 3")
    r = memory.query()
    assert (r.ok, r.has_experience) == (True, False)


def test_a_repeated_request_token_is_stored_once_over_cyclone(memory):
    e = ms.EXPERIENCES[0]
    first = memory.add(e, request_token="cyclone:E1")
    assert (first.ok, first.error) == (True, ""), first.error
    again = memory.add(e, request_token="cyclone:E1")
    assert (again.ok, again.error, again.id) == (True, "", first.id)
    other = memory.add(e, request_token="cyclone:E1-second")
    assert other.ok and other.id != first.id
    r = memory.add(e, driving_plan="STOP", request_token="cyclone:E1")
    assert (r.ok, r.id) == (False, 0)
    assert f"request_token `cyclone:E1` is already stored as experience id {first.id}" in r.error
    r = memory.query(top_k=8)
    assert sorted(c.id for c in r.candidates) == sorted([first.id, other.id])
