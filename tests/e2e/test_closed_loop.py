"""Closed loop: `agent_driver closed-loop` drives the whole graph in highway-env through the
real-rclpy bridge (nodes/highway_env_bridge), on simulated time, in lockstep.

Asserted: every keyframe of every episode got a plan from the graph (no misses), the
table's summary lines are there and agree with the per-episode records, and the baseline
(highway-env's IDM + MOBIL ego) runs in the same command. The `openai` reasoner goes
through the same loop against the scripted OpenAI-compatible server (a TEST FIXTURE over
real HTTP on 127.0.0.1, see test_openai_replay.py). Counting of collisions and road
departures on scripted crashes is proven DDS-free in nodes/highway_env_bridge/tests.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

from test_openai_replay import BIN, REPO, server_factory, stage_rule, text, tool_calls  # noqa: F401  (fixture)

BRIDGE = REPO / "nodes" / "highway_env_bridge" / "bin" / "highway_env_bridge"
SUMMARY = re.compile(r"^(\w+) \((\d+) lanes, density (\d+\.\d)\): success (\d+\.\d) % \((\d+)/(\d+)\)$", re.M)


def closed_loop(out: Path, domain_id: int, extra: list[str]) -> subprocess.CompletedProcess:
    cmd = [str(BIN / "agent_driver"), "closed-loop",
           "--bin-dir", str(BIN), "--params-dir", str(REPO / "params"),
           "--python", sys.executable, "--bridge", str(BRIDGE),
           "--out", str(out), "--domain-id", str(domain_id), *extra]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900, env=dict(os.environ))
    assert proc.returncode == 0, f"closed-loop failed ({proc.returncode})\n{proc.stdout[-4000:]}\n{proc.stderr[-6000:]}"
    return proc


def episodes(out: Path, variant: str) -> list[dict]:
    rows = []
    for f in sorted((out / variant).rglob("episodes.jsonl")):
        rows += [json.loads(line) for line in f.read_text().splitlines() if line.strip()]
    return rows


def summaries(stdout: str) -> dict:
    return {m[0]: (int(m[1]), float(m[2]), float(m[3]), int(m[4]), int(m[5])) for m in SUMMARY.findall(stdout)}


def test_the_planner_and_the_idm_baseline_drive_two_short_episodes(tmp_path):
    out = tmp_path / "cl"
    proc = closed_loop(out, 61, ["--variants", "planner,idm_mobil", "--seeds", "5838,2421", "--steps", "10"])
    lines = summaries(proc.stdout)
    assert set(lines) == {"planner", "idm_mobil"}, proc.stdout
    for variant in ("planner", "idm_mobil"):
        rows = episodes(out, variant)
        assert sorted(r["seed"] for r in rows) == [2421, 5838], rows
        ok = sum(r["outcome"] == "success" for r in rows)
        lanes, density, pct, k, n = lines[variant]
        assert (lanes, density, k, n) == (4, 2.0, ok, 2)
        assert pct == round(100.0 * ok / 2, 1)
        for r in rows:
            assert r["outcome"] in ("success", "collision", "off_road"), r
            # an episode runs to its end unless it crashed or left the road
            assert (r["outcome"] == "success") == (r["sim_time"] == 10.0), r
    for r in episodes(out, "planner"):
        # every keyframe got its plan from the graph, none timed out
        assert r["keyframes"] == r["plans"] > 0 and r["plan_misses"] == 0, r
        assert len(r["latency_ms"]) == r["plans"]
        assert set(r["sources"]) <= {"embedded", "reflected", "llm", "fallback"}, r
        assert r["lateral_error_max"] is not None and r["speed_error_max"] is not None
    for r in episodes(out, "idm_mobil"):
        assert r["plans"] == 0 and r["keyframes"] > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary, "summary.json is empty"


def test_the_openai_reasoner_drives_through_the_same_loop(tmp_path, server_factory):
    # straight ahead at 25 m/s in the paper's text frame (x right, y forward)
    motion = "[(0.00,12.50),(0.00,25.00),(0.00,37.50),(0.00,50.00),(0.00,62.50),(0.00,75.00)]"
    reasoning = ("Thoughts:\n - Notable Objects: the leading vehicle\n   Potential Effects: keep the gap\n"
                 "Driving Plan: MOVE FORWARD WITH A CONSTANT SPEED")
    server = server_factory({"owned_by": "vllm", "rules": [
        stage_rule("tools", "Call the perception functions", [tool_calls()], cycle=True),
        stage_rule("reasoning", "Driving Plan: <BEHAVIOUR> WITH <SPEED>", [text(reasoning)], cycle=True),
        stage_rule("motion", "Plan a safe 3-second trajectory", [text(motion)], cycle=True),
    ]})
    out = tmp_path / "cl"
    closed_loop(out, 62, ["--variants", "planner", "--seeds", "9650", "--steps", "3",
                          "--reasoner", "openai", "--llm-base-url", server.base_url, "--llm-model", "scripted",
                          "-p", "planner:llm.max_retries:=0"])
    [r] = episodes(out, "planner")
    assert r["keyframes"] == r["plans"] > 0 and r["plan_misses"] == 0, r
    # the LLM was asked on every keyframe, over HTTP
    assert len(server.requests()) >= r["plans"], r


def test_a_recorded_episode_is_a_bag_pair_that_eval_scores_and_bag_player_replays(tmp_path):
    out = tmp_path / "cl"
    closed_loop(out, 63, ["--variants", "planner", "--seeds", "9650", "--steps", "4", "--record"])
    [ep] = list((out / "planner").rglob("episode-9650"))
    gif = ep / "episode.gif"
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    keyframes = [json.loads(line) for line in (ep / "keyframes.jsonl").read_text().splitlines()]
    assert len(keyframes) == 8 and all(k["plan"] is not None for k in keyframes)
    # our own reader and eval score the pair: ground truth for the keyframes with 3 s of
    # driven future (8 keyframes - 6), the plans matched to them by stamp
    ev = subprocess.run([str(BIN / "agent_driver"), "eval", "--scenario", str(ep / "scenario"),
                         "--json", str(tmp_path / "eval.json"), f"planner={ep / 'plans'}"],
                        capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stdout + ev.stderr
    assert re.search(r"^\| planner \| 2 \| 0 \|", ev.stdout, re.M), ev.stdout
    # and the scenario replays through a fresh graph in lockstep (the demo's path)
    demo = subprocess.run([str(BIN / "agent_driver"), "demo", "--bin-dir", str(BIN),
                           "--params-dir", str(REPO / "params"), "--bag", str(ep / "scenario"),
                           "--out", str(tmp_path / "demo"), "--domain-id", "64"],
                          cwd=REPO, capture_output=True, text=True, timeout=600)
    assert demo.returncode == 0, demo.stdout[-3000:] + demo.stderr[-3000:]
    assert "agent_driver-embedded" in demo.stdout


def test_learning_adds_each_finished_episode_to_the_runs_own_memory(tmp_path):
    import sqlite3

    out = tmp_path / "cl"
    proc = closed_loop(out, 65, ["--variants", "planner", "--seeds", "9650,7294", "--steps", "4", "--learn"])
    rows = sorted(episodes(out, "planner"), key=lambda r: r["experiences"])
    assert [r["experiences"] for r in rows] == [0, 1 if rows[0]["outcome"] == "success" else 0], rows
    [store] = list((out / "planner").rglob("experience.sqlite"))
    with sqlite3.connect(f"file:{store}?mode=ro", uri=True) as db:
        (n,) = db.execute("select count(*) from experience").fetchone()
        # each under its own request_token (docs/memory.md, "Exactly once")
        (tokened,) = db.execute("select count(distinct request_token) from experience "
                                "where request_token like 'highway-env:planner:%:kf%'").fetchone()
    # 8 keyframes each, the first 2 with 3 s of driven future, for every successful episode
    assert n == 2 * sum(r["outcome"] == "success" for r in rows), (n, rows)
    assert tokened == n, (tokened, n)
    assert "planner learning: 0-4 exp" in proc.stdout


def test_a_planner_killed_mid_episode_costs_counted_misses_not_the_run(tmp_path):
    import signal
    import time

    out = tmp_path / "cl"
    cmd = [str(BIN / "agent_driver"), "closed-loop", "--bin-dir", str(BIN), "--params-dir", str(REPO / "params"),
           "--python", sys.executable, "--bridge", str(BRIDGE), "--out", str(out), "--domain-id", "66",
           "--variants", "planner", "--seeds", "9650", "--steps", "15", "--plan-timeout", "5"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    planner = str(BIN / "planner")
    try:
        # once the episode is under way (plans are coming back), SIGKILL the planner
        log = out / "planner" / "density-2.0" / "worker-0" / "bridge.log"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if log.exists() and (out / "planner" / "density-2.0" / "worker-0" / "graph.log").exists():
                pids = subprocess.run(["pgrep", "-f", f"^{planner} "], capture_output=True, text=True).stdout.split()
                if pids and "planner ready" in (out / "planner" / "density-2.0" / "worker-0" / "graph.log").read_text():
                    time.sleep(3.0)
                    for pid in pids:
                        os.kill(int(pid), signal.SIGKILL)
                    break
            time.sleep(0.2)
        else:
            raise AssertionError("the planner never came up")
        output, _ = proc.communicate(timeout=600)
    finally:
        proc.kill()
    [r] = episodes(out, "planner")
    # the supervisor restarted the planner; every keyframe got a plan or is a counted miss
    graph_log = (out / "planner" / "density-2.0" / "worker-0" / "graph.log").read_text()
    assert "restart" in graph_log.lower(), graph_log[-3000:]
    assert r["outcome"] in ("success", "collision", "off_road", "error"), r
    if r["outcome"] != "error":
        assert r["plans"] + r["plan_misses"] == r["keyframes"] and r["plans"] > 0, r
        assert r["plans"] > r["plan_misses"], r  # it planned again after the restart
    print(f"planner killed: {r['outcome']}, {r['plans']} plans, {r['plan_misses']} misses; "
          f"closed-loop exit {proc.returncode}")
