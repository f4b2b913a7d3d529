"""The main job end to end: `agent_driver demo` replays the validation bag (bags/val)
through the real multi-process graph (four adapters, tool_server, memory_service, planner
as separate processes over DDS), records the planner's results and scores them.

Asserted: one PlanResult (and one ReasoningTrace) per keyframe, read back with the
independent Python `rosbags` reader; the metrics are computed; the expert baseline scores
0; the embedded reasoner beats constant velocity on L2 and on collisions; and a two-worker
run (two graphs on two domain ids, scenes sharded) gives per-frame results identical to
the single-worker run.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("AGENT_DRIVER_BIN_DIR", REPO / "target" / "rustdds-patched" / "debug"))
BAG = REPO / "bags" / "val"
PLANNER_RUN = "agent_driver-embedded"


def run_demo(out: Path, workers: int, domain_id: int) -> dict:
    cmd = [
        str(BIN / "agent_driver"), "demo",
        "--bin-dir", str(BIN),
        "--params-dir", str(REPO / "params"),
        "--bag", str(BAG),
        "--out", str(out),
        "--workers", str(workers),
        "--domain-id", str(domain_id),
        "--lockstep-timeout", "20",
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, (
        f"demo failed ({proc.returncode})\nstdout:\n{proc.stdout[-4000:]}\nstderr:\n{proc.stderr[-6000:]}"
    )
    # the table is printed for the user
    assert "constant_velocity" in proc.stdout and PLANNER_RUN in proc.stdout, proc.stdout
    return json.loads((out / "metrics.json").read_text())


def keyframes_in(bag: Path) -> int:
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/agent_driver/scene"]
        return sum(1 for _ in reader.messages(connections=conns))


@pytest.fixture(scope="module")
def single(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("demo1") / "out"
    return out, run_demo(out, workers=1, domain_id=60)


def runs_by_name(report: dict) -> dict:
    return {r["name"]: r for r in report["runs"]}


def test_every_keyframe_gets_one_plan_and_one_trace(single: tuple[Path, dict]) -> None:
    out, report = single
    frames = keyframes_in(BAG)
    assert frames > 50
    assert report["frames"] == frames
    planner = runs_by_name(report)[PLANNER_RUN]
    assert planner["metrics"]["missing"] == 0
    assert planner["metrics"]["invalid"] == 0
    assert planner["duplicate_plans"] == 0
    with AnyReader([out / "worker-0" / "plans"]) as reader:
        counts: dict[str, int] = {}
        sources: set[str] = set()
        failures: list[str] = []
        stamps = set()
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/agent_driver/plan":
                assert len(msg.waypoints) == 6
                sources.add(msg.source)
                # a fallback only from the safety cascade (a later candidate, clear),
                # never from a failed service or stage
                if msg.source == "fallback" and not (
                        msg.safety_outcome == 1 and msg.safety_candidate not in ("proposal", "reflected")
                        and not msg.collision_after_reflection):
                    failures.append(msg.reason)
                stamps.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
            else:
                stages = [s.stage for s in msg.steps]
                # the trace holds the chain's steps, tool calls among them
                assert len(stages) >= 3, stages
    assert counts.get("/agent_driver/plan") == frames
    assert counts.get("/agent_driver/trace") == frames
    assert len(stamps) == frames
    assert sources <= {"embedded", "reflected", "fallback", "llm"}
    assert not failures, f"the embedded reasoner fell back with every node up: {failures}"


def test_expert_baseline_scores_zero(single: tuple[Path, dict]) -> None:
    expert = runs_by_name(single[1])["expert"]["metrics"]
    for conv in ("stp3", "uniad"):
        assert expert[conv]["l2"] == [0.0, 0.0, 0.0, 0.0]
        assert expert[conv]["collision_percent"] == [0.0, 0.0, 0.0, 0.0]


def test_embedded_reasoner_beats_constant_velocity(single: tuple[Path, dict]) -> None:
    runs = runs_by_name(single[1])
    ours = runs[PLANNER_RUN]["metrics"]
    cv = runs["constant_velocity"]["metrics"]
    for conv in ("stp3", "uniad"):
        assert ours[conv]["l2"][3] < cv[conv]["l2"][3], (conv, ours[conv]["l2"], cv[conv]["l2"])
    assert cv["stp3"]["collision_percent"][3] > 0, "the bag has no situation where a naive plan collides"
    assert ours["stp3"]["collision_percent"][3] < cv["stp3"]["collision_percent"][3], (
        ours["stp3"]["collision_percent"], cv["stp3"]["collision_percent"])


def test_two_workers_give_the_single_worker_table(single: tuple[Path, dict], tmp_path: Path) -> None:
    sharded = run_demo(tmp_path / "out2", workers=2, domain_id=70)
    one = runs_by_name(single[1])
    two = runs_by_name(sharded)
    assert one.keys() == two.keys()
    for name in one:
        assert one[name]["frames"] == two[name]["frames"], name
        assert one[name]["metrics"] == two[name]["metrics"], name
