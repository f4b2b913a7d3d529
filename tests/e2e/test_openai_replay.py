"""The `openai` reasoner through the whole multi-process graph, against the scripted
OpenAI-compatible server (a TEST FIXTURE over real HTTP on 127.0.0.1: it replays what
each test scripts and decides nothing itself).

`agent_driver demo --reasoner openai --scenes N` replays the first scenes of bags/val
through the four adapters, tool_server, memory_service and planner (separate processes
over DDS), records PlanResult and ReasoningTrace, and scores them. Asserted per run:

(b) a correct script: every keyframe gets one plan and one trace; the LLM's perception
    calls were answered by the tool server (`/agent_driver/call_tool`), the memory by the
    memory service; the trace holds every stage; at most 4 LLM calls per frame, and the
    server's own request count equals the planner's count;
(c) faults: garbage replies, 30 % of the replies slower than the stage deadline, and the
    tool server killed mid-replay (the supervisor restarts it): every keyframe still
    gets a trajectory, and `reason` names what went wrong.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("AGENT_DRIVER_BIN_DIR", REPO / "target" / "rustdds-patched" / "debug"))
BAG = REPO / "bags" / "val"

TOOL_STAGE = "Call the perception functions"
REASONING_STAGE = "Driving Plan: <BEHAVIOUR> WITH <SPEED>"
MOTION_STAGE = "Plan a safe 3-second trajectory"
REASONING = (
    "Thoughts:\n - Notable Objects: the leading vehicle\n   Potential Effects: keep the gap\n"
    "Driving Plan: MOVE FORWARD WITH A CONSTANT SPEED"
)
# straight ahead at 6 m/s in the paper's text frame (x right, y forward): plausible for
# keyframes near that speed, rejected (counted, then the embedded plan) for the others
MOTION = "[(0.00,3.00),(0.00,6.00),(0.00,9.00),(0.00,12.00),(0.00,15.00),(0.00,18.00)]"
CALL_TOOL = "/agent_driver/call_tool"
KEY_VAR = "AGENT_DRIVER_E2E_LLM_KEY"
STAGES = ["ego", "tools", "memory", "reasoning", "motion_plan", "reflection"]


def text(content: str, delay_ms: int = 0) -> dict:
    return {"kind": "text", "content": content, "delay_ms": delay_ms}


def tool_calls(delay_ms: int = 0) -> dict:
    return {
        "kind": "tool_calls",
        "delay_ms": delay_ms,
        "calls": [
            {"id": "c1", "name": "get_leading_object_detection", "arguments": {}},
            {"id": "c2", "name": "get_current_shoulder", "arguments": {}},
        ],
    }


def stage_rule(name: str, marker: str, replies: list[dict], cycle: bool = False) -> dict:
    return {"name": name, "when": {"last_user_contains": marker}, "replies": replies, "cycle": cycle}


def good_script() -> dict:
    return {
        "owned_by": "vllm",
        "rules": [
            stage_rule("tools", TOOL_STAGE, [tool_calls()]),
            stage_rule("reasoning", REASONING_STAGE, [text(REASONING)]),
            stage_rule("motion", MOTION_STAGE, [text(MOTION)]),
            # the one repair of a frame (a motion plan beyond the limits): the same answer
            stage_rule("repair", "Your answer was not valid", [text(MOTION)]),
        ],
    }


class ScriptedServer:
    """The scripted_llm_server binary on a free loopback port."""

    def __init__(self, script: dict, tmp: Path) -> None:
        path = tmp / "script.json"
        path.write_text(json.dumps(script))
        self.proc = subprocess.Popen(
            [str(BIN / "scripted_llm_server"), "--script", str(path)],
            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        )
        line = self.proc.stdout.readline()
        assert line.startswith("LISTENING "), line
        self.base_url = line.split()[1]

    def requests(self) -> list[dict]:
        root = self.base_url.removesuffix("/v1")
        with urllib.request.urlopen(f"{root}/_fixture/requests", timeout=10) as r:
            return [q for q in json.load(r)["requests"] if q["path"].endswith("/chat/completions")]

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=10)


@pytest.fixture
def server_factory(tmp_path: Path):
    started: list[ScriptedServer] = []

    def start(script: dict) -> ScriptedServer:
        s = ScriptedServer(script, tmp_path)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


def demo_cmd(out: Path, server: ScriptedServer, domain_id: int, scenes: int, extra: list[str]) -> list[str]:
    cmd = [
        str(BIN / "agent_driver"), "demo",
        "--bin-dir", str(BIN),
        "--params-dir", str(REPO / "params"),
        "--bag", str(BAG),
        "--scenes", str(scenes),
        "--out", str(out),
        "--domain-id", str(domain_id),
        "--lockstep-timeout", "30",
        "--reasoner", "openai",
        "--llm-base-url", server.base_url,
        "--llm-model", "scripted",
        "-p", "planner:llm.max_retries:=0",
    ]
    for rule in extra:
        cmd += ["-p", rule]
    return cmd


def check_demo(proc: subprocess.CompletedProcess | None, returncode: int, stdout: str, stderr: str) -> None:
    assert returncode == 0, f"demo failed ({returncode})\nstdout:\n{stdout[-4000:]}\nstderr:\n{stderr[-6000:]}"
    assert "agent_driver-openai" in stdout, stdout


def run_demo(out: Path, server: ScriptedServer, domain_id: int, scenes: int = 1, extra: list[str] = (),
             key: str | None = None) -> str:
    cmd = demo_cmd(out, server, domain_id, scenes, list(extra))
    env = dict(os.environ)
    if key is not None:
        cmd += ["--llm-api-key-env", KEY_VAR]
        env[KEY_VAR] = key
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900, env=env)
    check_demo(proc, proc.returncode, proc.stdout, proc.stderr)
    return proc.stdout + proc.stderr


def keyframes_in(bag: Path) -> int:
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/agent_driver/scene"]
        return sum(1 for _ in reader.messages(connections=conns))


def recorded(out: Path) -> tuple[list, dict]:
    """PlanResults in order, and the traces by stamp, read with rosbags."""
    plans, traces = [], {}
    with AnyReader([out / "worker-0" / "plans"]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            if conn.topic == "/agent_driver/plan":
                plans.append(msg)
            else:
                traces[stamp] = msg
    return plans, traces


def stamp(m) -> tuple[int, int]:
    return (m.header.stamp.sec, m.header.stamp.nanosec)


def one_plan_per_keyframe(out: Path) -> tuple[list, dict]:
    plans, traces = recorded(out)
    frames = keyframes_in(out / "scenario" / "shard-0")
    assert frames >= 10
    assert len(plans) == frames and len({stamp(p) for p in plans}) == frames
    assert set(traces) == {stamp(p) for p in plans}
    for p in plans:
        assert len(p.waypoints) == 6
        assert all(abs(w.x) < 1e3 and abs(w.y) < 1e3 for w in p.waypoints)
        assert p.source in {"llm", "reflected", "fallback", "embedded"}
        assert p.llm_calls <= 4, (p.llm_calls, p.reason)
    metrics = json.loads((out / "metrics.json").read_text())
    ours = {r["name"]: r for r in metrics["runs"]}["agent_driver-openai"]["metrics"]
    assert ours["missing"] == 0 and ours["invalid"] == 0
    return plans, traces


def test_the_openai_reasoner_plans_every_frame_through_the_services(server_factory, tmp_path: Path) -> None:
    server = server_factory(good_script())
    out = tmp_path / "good"
    key = "sk-e2e-" + os.urandom(12).hex()
    printed = run_demo(out, server, domain_id=80, key=key)
    plans, traces = one_plan_per_keyframe(out)
    # the key went to the server, and nowhere else: not in any log, bag or printed line
    assert all(r["headers"].get("authorization") == f"Bearer {key}" for r in server.requests())
    assert key not in printed
    for f in out.rglob("*"):
        if f.is_file():
            assert key.encode() not in f.read_bytes(), f
    # the server saw exactly the calls the planner counted, at most 4 per frame
    requests = server.requests()
    assert len(requests) == sum(p.llm_calls for p in plans)
    assert len(requests) <= 4 * len(plans)
    assert {r["rule"] for r in requests} - {"repair"} == {"tools", "reasoning", "motion"}
    # the scripted plan was taken where it is plausible, rejected (and counted) elsewhere;
    # a fallback is either such a rejected reply or the safety cascade after the proposal
    # was flagged (a later candidate, which must then be clear unless every candidate was
    # flagged); PlanResult.safety_candidate / safety_outcome say which
    by_source = {s: [p for p in plans if p.source == s] for s in ("llm", "reflected", "fallback")}
    assert by_source["llm"] or by_source["reflected"], [p.reason for p in plans]
    names = {"braking": "braking profile", "embedded": "embedded plan",
             "comfortable_stop": "comfortable stop", "emergency_stop": "emergency stop"}
    later = set(names)
    for p in by_source["fallback"]:
        invalid_reply = p.invalid_outputs >= 1 and "motion plan: invalid reply" in p.reason
        safety_rule = p.safety_candidate in later and p.safety_outcome in (1, 2)
        assert invalid_reply or safety_rule, (p.safety_candidate, p.safety_outcome, p.reason)
        if safety_rule:
            assert f"{names[p.safety_candidate]} (" in p.reason or p.reason.endswith(names[p.safety_candidate]), p.reason
        if safety_rule and p.safety_outcome == 1:
            assert not p.collision_after_reflection, p.reason
    for p in plans:
        assert p.safety_outcome in (0, 1, 2), p.safety_outcome
        if p.safety_outcome == 0:
            assert p.safety_candidate == "proposal" and not p.collision_before_reflection
        if p.collision_after_reflection:
            assert p.safety_outcome == 2 and "every candidate is flagged" in p.reason, p.reason
    for p in plans:
        trace = traces[stamp(p)]
        stages = [s.stage for s in trace.steps]
        for st in STAGES:
            assert st in stages, (st, stages)
        # the LLM's two calls were answered by the tool server over DDS
        tool_steps = [s for s in trace.steps if s.stage == "tools" and s.role == "tool"]
        assert {s.tool_name for s in tool_steps} == {"get_leading_object_detection", "get_current_shoulder"}
        assert all(s.ok and s.text.endswith(f"(answered by {CALL_TOOL})") for s in tool_steps), tool_steps
        memory = [s for s in trace.steps if s.stage == "memory"]
        assert len(memory) == 1 and memory[0].ok
        assert memory[0].tool_name == "query_memory via /agent_driver/memory/query"
        assert "Past Driving Experience" in memory[0].text
        # the prompts and replies are in the trace, readable
        texts = "\n".join(s.text for s in trace.steps)
        assert MOTION_STAGE in texts and "MOVE FORWARD WITH A CONSTANT SPEED" in texts
        assert "tools:" not in p.reason and "memory:" not in p.reason, p.reason


def test_garbage_replies_fall_back_on_every_frame_with_the_reason(server_factory, tmp_path: Path) -> None:
    server = server_factory({"default": {"kind": "garbage"}})
    out = tmp_path / "garbage"
    run_demo(out, server, domain_id=81)
    plans, traces = one_plan_per_keyframe(out)
    for p in plans:
        assert p.source == "fallback", p.source
        assert "tools: LLM call failed" in p.reason and "embedded tool selection used" in p.reason, p.reason
        assert "motion plan: LLM call failed" in p.reason, p.reason
        # the embedded fallback still used the tool server
        steps = traces[stamp(p)].steps
        assert any(s.role == "tool" and s.text.endswith(f"(answered by {CALL_TOOL})") for s in steps)


def test_thirty_percent_timeouts_cost_only_the_frames_they_hit(server_factory, tmp_path: Path) -> None:
    slow = 4000  # ms, beyond every stage deadline below

    def cycle(reply_ok: dict, reply_slow: dict) -> list[dict]:
        # 3 slow replies in 10, spread out
        return [reply_slow if i in (2, 5, 8) else reply_ok for i in range(10)]

    script = {
        "owned_by": "vllm",
        "rules": [
            stage_rule("tools", TOOL_STAGE, cycle(tool_calls(), tool_calls(slow)), cycle=True),
            stage_rule("reasoning", REASONING_STAGE, cycle(text(REASONING), text(REASONING, slow)), cycle=True),
            stage_rule("motion", MOTION_STAGE, cycle(text(MOTION), text(MOTION, slow)), cycle=True),
            # the repair of a reply beyond the emergency limits: the same answer, in time
            stage_rule("repair", "Your answer was not valid", [text(MOTION)]),
        ],
    }
    server = server_factory(script)
    out = tmp_path / "timeouts"
    run_demo(out, server, domain_id=82, extra=[
        "planner:llm.request_timeout_s:=1.0",
        "planner:deadlines.tools_ms:=1500",
        "planner:deadlines.reasoning_ms:=1000",
        "planner:deadlines.motion_ms:=1000",
    ])
    plans, _ = one_plan_per_keyframe(out)
    timed_out = [p for p in plans if "LLM call failed" in p.reason]
    clean = [p for p in plans if "LLM call failed" not in p.reason]
    assert timed_out and clean, [p.reason for p in plans]
    for p in timed_out:
        assert re.search(r"(tools|reasoning|motion plan): LLM call failed", p.reason), p.reason
        assert "time" in p.reason or "deadline" in p.reason, p.reason


def descendants(pid: int) -> dict[int, str]:
    """pid -> command name of every process below `pid`."""
    children: dict[int, list[int]] = {}
    names: dict[int, str] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        ppid = int(stat[stat.rindex(")") + 2:].split()[1])
        children.setdefault(ppid, []).append(int(d.name))
        names[int(d.name)] = name
    out, todo = {}, [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out[c] = names[c]
            todo.append(c)
    return out


def test_a_killed_tool_server_is_replaced_in_process_until_it_is_back(server_factory, tmp_path: Path) -> None:
    # Each motion reply takes 250 ms, so the ~40 keyframes after the kill last ~10 s:
    # time for the supervisor's restart (0.5 s), the new tool server's discovery and the
    # planner's retry (services.retry_after_ms, 2 s). Without it a quiet machine replays
    # them in about a second and the tool server cannot be back before the end.
    script = good_script()
    for rule in script["rules"]:
        if rule["name"] == "motion":
            rule["replies"] = [text(MOTION, delay_ms=250)]
    server = server_factory(script)
    out = tmp_path / "kill"
    proc = subprocess.Popen(
        demo_cmd(out, server, 83, scenes=3, extra=[]),
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    killed = threading.Event()
    player_log = out / "worker-0" / "player.log"

    def watch() -> None:
        # the player's own progress lines (every 0.2 s) say when keyframe 5 is done
        while proc.poll() is None and not killed.is_set():
            try:
                text = player_log.read_text()
            except OSError:
                text = ""
            done = [int(m) for m in re.findall(r"bag_player: keyframe (\d+)/", text)]
            if done and max(done) >= 5:
                pids = [p for p, n in descendants(proc.pid).items() if n == "tool_server"]
                for p in pids:
                    os.kill(p, signal.SIGKILL)
                if pids:
                    killed.set()
            time.sleep(0.05)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    stdout, stderr = proc.communicate(timeout=900)
    t.join(timeout=10)
    check_demo(None, proc.returncode, stdout, stderr)
    assert killed.is_set(), "the replay ended before the tool server could be killed"
    plans, traces = one_plan_per_keyframe(out)
    hit = [i for i, p in enumerate(plans) if "used in-process tool library" in p.reason]
    assert hit, [p.reason for p in plans]
    for i in hit:
        assert CALL_TOOL in plans[i].reason, plans[i].reason
        steps = traces[stamp(plans[i])].steps
        assert any(s.role == "tool" and s.text.endswith("(answered by in-process tool library)") for s in steps)
    # the supervisor restarted it, and the last frames are served by it again
    log = (out / "worker-0" / "graph.log").read_text()
    assert re.search(r"tool_server \(pid \d+\) died", log), log[-3000:]
    assert "restarting tool_server" in log, log[-3000:]
    assert hit[-1] < len(plans) - 1, "the tool server never came back"
    last = traces[stamp(plans[-1])].steps
    assert any(s.role == "tool" and s.text.endswith(f"(answered by {CALL_TOOL})") for s in last)
