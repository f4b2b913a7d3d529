"""The bridge's command line and episode loop, DDS-free (baseline policies)."""
import json
import time

from highway_env_bridge import episode, node


def test_the_baseline_run_writes_one_record_per_seed(tmp_path, capsys):
    rc = node.main(["--seeds", "1,2", "--policy", "constant_velocity", "--steps", "1",
                    "--variant", "cv", "--out", str(tmp_path)])
    rows = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert rc == 0 and [r["seed"] for r in rows] == [1, 2]
    assert {r["variant"] for r in rows} == {"cv"} and all(r["experiences"] == 0 for r in rows)
    out = capsys.readouterr().out
    assert "highway_env_bridge: episode 2/2 seed 2 " in out


def test_a_hung_episode_ends_as_an_error_by_the_watchdog(tmp_path, monkeypatch):
    monkeypatch.setattr(node, "episode_budget_s", lambda a: 1)
    monkeypatch.setattr(episode, "run_episode", lambda *a, **k: time.sleep(30))
    started = time.monotonic()
    rc = node.main(["--seeds", "1,2", "--policy", "constant_velocity", "--out", str(tmp_path)])
    rows = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert rc == 1 and [r["outcome"] for r in rows] == ["error", "error"]
    assert "watchdog" in rows[0]["error"] and time.monotonic() - started < 10


def test_the_usage_error_needs_no_third_party_package(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(__file__).resolve().parents[1] / "bin" / "highway_env_bridge"
    # -S -I: no site-packages at all, so numpy / rclpy / highway-env cannot be imported
    r = subprocess.run([sys.executable, "-S", "-I", str(exe)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "--seeds and --out are required" in r.stderr


def test_misses_in_a_row_end_the_episode_past_the_limit():
    import pytest

    m = node.MissesInARow(3)
    m.miss()
    m.miss()
    m.answer()  # an answer starts the count again
    m.miss()
    m.miss()
    with pytest.raises(node.GraphNotAnswering, match="none of the last 3 keyframes"):
        m.miss()
