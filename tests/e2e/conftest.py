"""The end-to-end replay tests start the whole multi-process graph, so they refuse to run
outside a network namespace that has only a loopback interface (see tests/run_all.sh)."""

from __future__ import annotations

import socket

import pytest


def pytest_configure(config: pytest.Config) -> None:
    names = sorted(name for _, name in socket.if_nameindex())
    if names != ["lo"]:
        pytest.exit(
            "tests/e2e must run inside a network namespace with only 'lo' "
            f"(found: {', '.join(names)}); run it as ../shared/tools/netns-run "
            ".venv/bin/python -m pytest tests/e2e",
            returncode=3,
        )
