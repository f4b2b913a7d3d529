"""One `install.sh --debug` prefix for every test of the ament layout (one build, shared)."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def prefix(tmp_path_factory) -> Path:
    """A fresh install prefix laid out by launch_scripts/install.sh (debug build)."""
    prefix = tmp_path_factory.mktemp("install")
    subprocess.run([str(REPO / "launch_scripts" / "install.sh"), "--debug", "--prefix", str(prefix)],
                   check=True, timeout=1800)
    return prefix
