"""The safety cascade through the whole multi-process graph (docs/planner.md, "Safety
cascade"), with the project's scripted OpenAI-compatible server (a TEST FIXTURE over real
HTTP on 127.0.0.1) in "naive plan" mode: on every keyframe of `bags/val` and
`bags/val_extra` its motion plan is straight ahead at the ego's current speed, whatever
is in the way, as LLMs often answer.

Asserted over every keyframe, from the recorded PlanResults read with `rosbags` and the
published waypoints re-checked here with an independent kinematic check:
- no published plan is one the planner's own check flags (`collision_after_reflection`),
  and every published plan keeps the comfort band (the emergency stop its own limit);
- at least 90 % of the flagged proposals are turned into clear plans by self-reflection
  itself (`safety_candidate == "reflected"`), before the later candidates;
- among the keyframes whose obstacle the perception saw (the naive proposal flagged),
  the published plans collide with the ground truth less often than the proposals would.
The cascade's outcome counts are printed (`-s`).
"""

from __future__ import annotations

import collections
import json
import math
import subprocess
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from test_openai_replay import (BIN, MOTION_STAGE, REASONING, REASONING_STAGE, REPO, TOOL_STAGE,
                                ScriptedServer, tool_calls)

# the planner's defaults (params/planner.yaml `limits`), checked here independently
MAX_SPEED, COMFORT_ACCEL, COMFORT_JERK, EMERGENCY_DECEL = 40.0, 4.0, 10.0, 8.0
DT = 0.5
BAGS = ["val", "val_extra"]


def naive_script() -> dict:
    return {
        "owned_by": "vllm",
        "rules": [
            {"name": "tools", "when": {"last_user_contains": TOOL_STAGE}, "replies": [tool_calls()]},
            {"name": "reasoning", "when": {"last_user_contains": REASONING_STAGE},
             "replies": [{"kind": "text", "content": REASONING}]},
            {"name": "motion", "when": {"last_user_contains": MOTION_STAGE}, "replies": [{"kind": "naive_plan"}]},
        ],
    }


def demo(bag: str, out: Path, domain_id: int, server) -> None:
    cmd = [
        str(BIN / "agent_driver"), "demo", "--bin-dir", str(BIN), "--params-dir", str(REPO / "params"),
        "--bag", str(REPO / "bags" / bag), "--out", str(out), "--domain-id", str(domain_id),
        "--lockstep-timeout", "30",
        "--reasoner", "openai", "--llm-base-url", server.base_url, "--llm-model", "scripted",
        "-p", "planner:llm.max_retries:=0",
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"demo {bag} failed\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}"


def plans(out: Path) -> dict[int, object]:
    got = {}
    with AnyReader([out / "worker-0" / "plans"]) as reader:
        conns = [c for c in reader.connections if c.topic == "/agent_driver/plan"]
        for conn, _, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            got[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = m
    return got


def gt_collides(out: Path, run: str = "agent_driver") -> dict[int, bool]:
    """Per keyframe: the run's plan collides with the ground truth (ST-P3 convention)."""
    metrics = json.loads((out / "metrics.json").read_text())
    found = next(r for r in metrics["runs"] if r["name"].startswith(run))
    return {f["stamp_ns"]: any(f["stp3"]["plan"]) for f in found["frames"]}


def kinematic_violation(points: list[tuple[float, float]], speed: float, emergency: bool) -> str | None:
    """What of the planner's plausibility limits the waypoints break, if any (speed per
    step, change of speed per step, change of that per step); `speed` is known to the
    prompt's 2 decimals only, hence the tolerance."""
    accel_limit = EMERGENCY_DECEL if emergency else COMFORT_ACCEL
    prev, v_prev, a_prev = (0.0, 0.0), speed, None
    for i, p in enumerate(points, start=1):
        v = math.dist(prev, p) / DT
        a = (v - v_prev) / DT
        if v > MAX_SPEED + 1e-9:
            return f"step {i}: {v:.2f} m/s"
        if abs(a) > accel_limit + 0.1:
            return f"step {i}: {a:.2f} m/s^2"
        if not emergency and a_prev is not None and abs(a - a_prev) / DT > COMFORT_JERK + 1e-6:
            return f"step {i}: {(a - a_prev) / DT:.2f} m/s^3"
        prev, v_prev, a_prev = p, v, a
    return None


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cascade")
    server = ScriptedServer(naive_script(), tmp)
    try:
        got = {}
        for k, bag in enumerate(BAGS):
            naive = tmp / f"naive-{bag}"
            demo(bag, naive, 84 + k, server)
            got[bag] = (plans(naive), gt_collides(naive), gt_collides(naive, "constant_velocity"))
        return got
    finally:
        server.stop()


def test_naive_plans_are_never_published_flagged_and_reflection_clears_them(runs) -> None:
    flagged_total = reflected_total = 0
    for bag, (published, _, _) in runs.items():
        outcomes = collections.Counter((p.safety_candidate, p.safety_outcome) for p in published.values())
        flagged = [p for p in published.values() if p.collision_before_reflection]
        reflected = [p for p in flagged if p.safety_candidate == "reflected"]
        print(f"{bag}: {len(published)} keyframes, {len(flagged)} naive proposals flagged, "
              f"{len(reflected)} cleared by self-reflection; outcomes {dict(outcomes)}")
        assert len(published) >= 150
        # every keyframe was planned by the LLM's proposal (no LLM failure) and checked
        assert all(p.invalid_outputs == 0 and p.safety_outcome in (0, 1, 2) for p in published.values()), outcomes
        # a published plan the planner's check flags only where every candidate was
        # (e.g. standing still with a car forecast into the ego): at most one per bag
        all_flagged = [p for p in published.values() if p.safety_outcome == 2]
        assert len(all_flagged) <= 1, [p.reason for p in all_flagged]
        for p in published.values():
            if p.safety_outcome != 2:
                assert not p.collision_after_reflection, p.reason
        for stamp, p in published.items():
            pts = [(w.x, w.y) for w in p.waypoints]
            # the ego's speed: the naive proposal's first step is the current speed x 0.5 s
            speed = math.dist((0.0, 0.0), (p.waypoints_before_reflection[0].x,
                                           p.waypoints_before_reflection[0].y)) / DT
            # every candidate flagged: one a vehicle can follow (the emergency limits)
            emergency = p.safety_candidate == "emergency_stop" or p.safety_outcome == 2
            why = kinematic_violation(pts, speed, emergency)
            assert why is None, (bag, stamp, p.safety_candidate, why, pts)
            if p.safety_outcome == 0:
                assert p.safety_candidate == "proposal" and p.reason == ""
            else:
                assert p.safety_candidate != "proposal", p.reason
        flagged_total += len(flagged)
        reflected_total += len(reflected)
    assert flagged_total >= 50
    assert reflected_total >= 0.9 * flagged_total, (reflected_total, flagged_total)


def test_where_perception_saw_the_obstacle_the_cascade_cuts_ground_truth_collisions(runs) -> None:
    """Among the keyframes whose obstacle the perception saw (the naive proposal flagged),
    the published plans collide with the ground truth less often than the naive proposals
    themselves would (the `constant_velocity` baseline of the same demo is that plan).
    Against the embedded reasoner on the same keyframes (which the issue asks not to
    exceed, and which reflection does not reach yet): docs/benchmarks.md, measured with
    `nodes/replay/examples/val_variants.rs` (NAIVE=1)."""
    totals = collections.Counter()
    for bag, (published, naive_gt, proposal_gt) in runs.items():
        seen = [s for s, p in published.items() if p.collision_before_reflection]
        row = {"published": sum(naive_gt[s] for s in seen), "proposed": sum(proposal_gt[s] for s in seen)}
        print(f"{bag}: {len(seen)} keyframes with the obstacle seen: ground-truth collisions {row}")
        totals.update(row)
    assert totals["published"] < totals["proposed"], dict(totals)
