"""memory_service with real ROS 2 Jazzy rclpy (rmw_fastrtps_cpp, Enhanced service mapping).

rclpy adds the experiences of peers/memory_scene.py through `/agent_driver/memory/add_experience`,
queries `/agent_driver/memory/query` and checks, against the hand-computed stage-one
ranking: the commonsense text (default set, and a set picked by a context keyword), the
chosen experience field for field, the candidates and scores, the path (stage_one, and
stage_one_fallback when re-ranking is asked of a node that has it off), and the bad
requests (wrong vector lengths, unknown set, top_k above the maximum) answered ok = false.
"""

import math
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from agent_driver_msgs.srv import AddExperience, QueryMemory

from peers import memory_scene as ms
from peers.agent_nodes import REPO, start_node


class MemoryPeer:
    def __init__(self, context, proc):
        self.proc = proc
        self.node = rclpy.create_node("memory_peer", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.query_client = self.node.create_client(QueryMemory, "/agent_driver/memory/query")
        self.add_client = self.node.create_client(AddExperience, "/agent_driver/memory/add_experience")

    def call(self, client, request, timeout=15.0):
        assert client.wait_for_service(timeout_sec=15.0), self.proc.output()
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        assert future.done(), f"no answer from {client.srv_name} in {timeout} s\n{self.proc.output()[-3000:]}"
        return future.result()

    def add(self, e, **override):
        fields = dict(e, **override)
        request = AddExperience.Request(
            ego_state=fields["ego_state"], mission_goal=fields["mission_goal"], history=fields["history"],
            description=fields["description"], driving_plan=fields["driving_plan"],
            trajectory=[Point(x=x, y=y, z=z) for x, y, z in fields["trajectory"]],
            source_bag=fields["source_bag"],
            source_stamp=Time(sec=fields["source_stamp"][0], nanosec=fields["source_stamp"][1]),
            request_token=fields.get("request_token", ""),
        )
        return self.call(self.add_client, request)

    def query(self, **fields):
        q = dict(ms.QUERY, top_k=3, rerank=False, context="", commonsense_sets=[])
        q.update(fields)
        request = QueryMemory.Request(stamp=Time(sec=1_700_000_500, nanosec=0), **q)
        return self.call(self.query_client, request)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def memory(rclpy_context, spawn, tmp_path, interface_packages):
    proc = start_node(
        spawn, "memory_service", f"store_path:={tmp_path / 'experience.sqlite'}", "create_if_missing:=true",
        f"commonsense.dir:={REPO / 'params' / 'commonsense'}", ready_text="memory_service ready",
    )
    peer = MemoryPeer(rclpy_context, proc)
    yield peer
    peer.close()


def assert_experience(got, e, id_, score):
    assert got.id == id_
    assert (got.description, got.driving_plan, got.source_bag) == (e["description"], e["driving_plan"], e["source_bag"])
    assert [(p.x, p.y, p.z) for p in got.trajectory] == e["trajectory"]
    assert (got.source_stamp.sec, got.source_stamp.nanosec) == e["source_stamp"]
    assert math.isclose(got.score, score, rel_tol=1e-9), (got.score, score)


def test_empty_store_answers_commonsense_only(memory):
    r = memory.query()
    assert (r.ok, r.error, r.has_experience, list(r.candidates), r.path) == (True, "", False, [], "stage_one")
    assert r.commonsense == ms.commonsense_text(REPO, "default")


def test_add_then_query_finds_the_nearest(memory):
    ids = {}
    for e in ms.EXPERIENCES:
        r = memory.add(e)
        assert (r.ok, r.error) == (True, ""), r.error
        ids[e["name"]] = r.id
    assert len(set(ids.values())) == 3 and all(i > 0 for i in ids.values()), ids
    by_name = {e["name"]: e for e in ms.EXPERIENCES}

    r = memory.query()
    assert (r.ok, r.error, r.has_experience, r.path) == (True, "", True, "stage_one")
    assert r.commonsense == ms.commonsense_text(REPO, "default")
    assert [c.id for c in r.candidates] == [ids[n] for n in ms.ORDER]
    for c, name in zip(r.candidates, ms.ORDER):
        assert_experience(c, by_name[name], ids[name], ms.SCORES[name])
    assert_experience(r.chosen, by_name["E1"], ids["E1"], ms.SCORES["E1"])

    # top_k 1: only the nearest; a query equal to E2's key finds E2 at distance 0
    r = memory.query(top_k=1, ego_state=by_name["E2"]["ego_state"], mission_goal=ms.LEFT)
    assert [c.id for c in r.candidates] == [ids["E2"]]
    assert_experience(r.chosen, by_name["E2"], ids["E2"], 1.0)


def test_context_keyword_adds_a_rule_set_and_rerank_off_falls_back(memory):
    for e in ms.EXPERIENCES:
        assert memory.add(e).ok
    r = memory.query(context="Ego at 3 m/s in a school zone, children on the pavement.", rerank=True)
    assert r.ok is True
    assert r.commonsense == ms.commonsense_text(REPO, "default", "school_zone")
    # re-ranking asked of a node with rerank.enabled false: stage-one best, reason given
    assert (r.path, r.error) == ("stage_one_fallback", "re-ranking is disabled on this node (parameter rerank.enabled)")
    assert r.chosen.description == ms.EXPERIENCES[0]["description"]
    r = memory.query(commonsense_sets=["night"])
    assert r.commonsense == ms.commonsense_text(REPO, "night")


def test_bad_requests_are_ok_false(memory):
    assert memory.add(ms.EXPERIENCES[0]).ok
    r = memory.query(ego_state=[0.0] * 8)
    assert (r.ok, r.error, r.has_experience) == (False, "invalid query: ego_state has 8 values, expected 9", False)
    r = memory.query(mission_goal=[1.0, 0.0])
    assert (r.ok, r.error) == (False, "invalid query: mission_goal has 2 values, expected 3")
    r = memory.query(history=[0.0] * 12)
    assert (r.ok, r.error) == (False, "invalid query: history has 12 values, expected 10")
    r = memory.query(ego_state=[float("nan")] + [0.0] * 8)
    assert r.ok is False and r.error.startswith("invalid query: ego_state[0] is not finite")
    r = memory.query(commonsense_sets=["no_such_set"])
    assert r.ok is False and r.error.startswith("unknown commonsense set `no_such_set`")
    r = memory.query(top_k=33)
    assert (r.ok, r.error) == (False, "top_k 33 exceeds the maximum 32 (parameter search.max_top_k)")

    r = memory.add(ms.EXPERIENCES[1], history=[0.0] * 9)
    assert (r.ok, r.id) == (False, 0)
    assert r.error == "invalid experience record: history has 9 values, expected 10"
    r = memory.add(ms.EXPERIENCES[1], trajectory=ms.EXPERIENCES[1]["trajectory"][:5])
    assert (r.ok, r.error) == (False, "invalid experience record: trajectory has 5 values, expected 6")
    # nothing of the refused inserts was stored
    assert [c.description for c in memory.query(top_k=32).candidates] == [ms.EXPERIENCES[0]["description"]]


def test_a_repeated_request_token_is_stored_once_over_rclpy(memory):
    e = ms.EXPERIENCES[0]
    first = memory.add(e, request_token="rclpy:E1")
    assert (first.ok, first.error) == (True, ""), first.error
    again = memory.add(e, request_token="rclpy:E1")
    assert (again.ok, again.error, again.id) == (True, "", first.id)
    other = memory.add(e, request_token="")
    assert other.ok and other.id != first.id
    r = memory.add(e, description="something else", request_token="rclpy:E1")
    assert (r.ok, r.id) == (False, 0)
    assert f"already stored as experience id {first.id}" in r.error
    r = memory.query(top_k=8)
    assert sorted(c.id for c in r.candidates) == sorted([first.id, other.id])
