"""`agent_driver export` output read independently with Python's json module: the OpenAI
chat fine-tuning format (one object per line with only `messages`: system, user,
assistant, string contents), the answer against the generator's own ground truth
(bags/val.manifest.json, base_link x forward / y left), and seeded sampling.

Run: .venv/bin/python -m pytest tests/export (the agent_driver binary from
$AGENT_DRIVER_BIN_DIR, default target/rustdds-patched/debug).
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("AGENT_DRIVER_BIN_DIR", REPO / "target/rustdds-patched/debug")) / "agent_driver"


def export(tmp: Path, name: str, *args: str) -> list[str]:
    out = tmp / name
    r = subprocess.run(
        [str(BIN), "export", "bags/val", "--out", str(out), *args],
        cwd=REPO, capture_output=True, text=True, timeout=600,
    )
    assert r.returncode == 0, r.stderr
    assert "examples from" in r.stderr, r.stderr
    return out.read_text(encoding="utf-8").splitlines()


@pytest.fixture(scope="module")
def full(tmp_path_factory) -> list[str]:
    if not BIN.exists():
        pytest.fail(f"{BIN} missing: build agent_driver_cli first")
    return export(tmp_path_factory.mktemp("export"), "full.jsonl")


def test_every_line_is_an_openai_chat_example(full: list[str]) -> None:
    assert full, "no examples"
    for line in full:
        obj = json.loads(line)
        assert isinstance(obj, dict) and list(obj) == ["messages"]
        msgs = obj["messages"]
        assert isinstance(msgs, list) and len(msgs) == 3
        assert [m["role"] for m in msgs] == ["system", "user", "assistant"]
        for m in msgs:
            assert set(m) == {"role", "content"}
            assert isinstance(m["content"], str) and m["content"].strip()
        user = msgs[1]["content"]
        assert user.startswith("*****Ego States:*****")
        assert "*****Reasoning:*****\nThoughts:\n" in user and "Driving Plan: " in user


def test_answers_are_the_manifests_ground_truth_futures(full: list[str]) -> None:
    frames = json.loads((REPO / "bags/val.manifest.json").read_text())["frames"]
    truth = [f["gt_future"] for f in frames if f.get("gt_future")]
    assert len(full) == len(truth)
    for line, fut in zip(full, truth):
        answer = json.loads(line)["messages"][2]["content"]
        pairs = ast.literal_eval(answer)
        assert len(pairs) == 6
        for (x_text, y_text), (x_fwd, y_left) in zip(pairs, fut):
            # paper text frame: x lateral (positive right), y forward; 2 decimals
            assert abs(x_text - (-y_left)) <= 0.0051 and abs(y_text - x_fwd) <= 0.0051, (answer, fut)


def test_sampling_is_a_seeded_subset(full: list[str], tmp_path: Path) -> None:
    a = export(tmp_path, "a.jsonl", "--ratio", "0.5", "--seed", "3")
    again = export(tmp_path, "again.jsonl", "--ratio", "0.5", "--seed", "3")
    b = export(tmp_path, "b.jsonl", "--ratio", "0.5", "--seed", "4")
    assert (tmp_path / "a.jsonl").read_bytes() == (tmp_path / "again.jsonl").read_bytes()
    assert a == again and a != b
    for sub in (a, b):
        assert 0.3 * len(full) < len(sub) < 0.7 * len(full)
        it = iter(full)
        assert all(any(line == f for f in it) for line in sub), "not an ordered subset"


def test_a_ratio_out_of_range_is_refused(tmp_path: Path) -> None:
    r = subprocess.run(
        [str(BIN), "export", "bags/val", "--ratio", "2", "--out", str(tmp_path / "x.jsonl")],
        cwd=REPO, capture_output=True, text=True, timeout=60,
    )
    assert r.returncode != 0 and "the ratio must be in (0, 1]" in r.stderr
    assert not (tmp_path / "x.jsonl").exists()
