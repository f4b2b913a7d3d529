"""Learning requests: every AddExperience request of an episode carries a request_token
that names the keyframe by what was driven (variant, scene token with the seed, keyframe
index), so a retried learning step is stored once by memory_service.

Needs our interface packages on the Python path (tests/env.sh)."""
import math

from highway_env_bridge.episode import Keyframe, Reply
from highway_env_bridge.frames import Pose2D
from highway_env_bridge.learning import experiences_of
from highway_env_bridge.perception import Perception

KEY = {"ego_state": [0.0] * 9, "mission_goal": [0.0, 0.0, 1.0], "history": [0.0] * 10}


def episode(base_ns: int, scene: str, n: int = 9):
    out = []
    for k in range(n):
        t = 0.5 * k
        kf = Keyframe(k, t, base_ns + int(t * 1e9), scene, Pose2D(0.0, 20.0 * t, math.pi / 2), 20.0,
                      0.0, 0.0, Perception(), 0.0, 0.0)
        out.append((kf, Reply([(10.0 * j, 0.0) for j in range(1, 7)], source="embedded",
                              driving_plan="MOVE FORWARD")))
    return out


def requests(base_ns, scene, variant="llm"):
    kfs = episode(base_ns, scene)
    keys = {kf.stamp_ns: KEY for kf, _ in kfs}
    return list(experiences_of(kfs, {"variant": variant}, keys))


def test_each_keyframe_has_its_own_token_naming_the_scene_and_index():
    reqs = requests(1_600_000_000 * 10**9, "hw_l3_d1_s7")
    # 9 keyframes, 6 of future needed: keyframes 0, 1, 2 are learnt
    assert [r.request_token for r in reqs] == [
        "highway-env:llm:hw_l3_d1_s7:kf0", "highway-env:llm:hw_l3_d1_s7:kf1",
        "highway-env:llm:hw_l3_d1_s7:kf2"]
    assert [r.driving_plan for r in reqs] == ["MOVE FORWARD"] * 3


def test_the_token_does_not_depend_on_the_episode_position_in_the_run():
    # the same seed run as the 1st or the 5th episode has other stamps, the same tokens
    first = requests(1_600_000_000 * 10**9, "hw_l3_d1_s7")
    later = requests(1_600_000_400 * 10**9, "hw_l3_d1_s7")
    assert [r.source_stamp.sec for r in first] != [r.source_stamp.sec for r in later]
    assert [r.request_token for r in first] == [r.request_token for r in later]
    # another seed or variant: other tokens
    assert not {r.request_token for r in first} & {r.request_token for r in requests(0, "hw_l3_d1_s8")}
    assert not {r.request_token for r in first} & {
        r.request_token for r in requests(1_600_000_000 * 10**9, "hw_l3_d1_s7", variant="idm")}
    assert all(len(r.request_token.encode()) <= 256 for r in first)


class _Future:
    def __init__(self, answer):
        self.answer = answer

    def done(self):
        return self.answer is not None

    def result(self):
        return self.answer


class _Client:
    """An AddExperience client whose first `lost` calls are never answered."""

    def __init__(self, lost):
        self.lost, self.sent, self.removed = lost, [], []

    def call_async(self, req):
        self.sent.append(req)
        return _Future(None if len(self.sent) <= self.lost else f"answer to {req}")

    def remove_pending_request(self, future):
        self.removed.append(future)

    def wait_for_service(self, timeout_sec):
        return True


def _bridge(client):
    from types import SimpleNamespace

    return SimpleNamespace(add_experience=client,
                           executor=SimpleNamespace(spin_once=lambda timeout_sec: None))


def test_an_unanswered_learning_call_is_sent_again_with_the_same_request():
    from highway_env_bridge.node import GraphBridge

    client = _Client(lost=2)
    r = GraphBridge._add_experience(_bridge(client), "req-1", attempts=3, timeout=0.01)
    assert r == "answer to req-1"
    # the same request object each time: the same request_token, stored once by the service
    assert client.sent == ["req-1"] * 3 and len(client.removed) == 2
    client = _Client(lost=5)
    assert GraphBridge._add_experience(_bridge(client), "req-2", attempts=3, timeout=0.01) is None
    assert len(client.sent) == 3
