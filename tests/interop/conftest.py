"""Shared fixtures for interop tests against real ROS 2 Jazzy (rclpy wheels on Fast DDS).

Every test here starts DDS participants, so the whole run must happen inside a private
network namespace that has only a loopback interface. Start it as (from the repo root):

    tests/setup_env.sh && . tests/env.sh
    ../shared/tools/netns-run .venv/bin/python -m pytest tests/interop -q

Fixtures offered to all interop tests:
  ros_domain_id   a ROS_DOMAIN_ID no other test of this run uses (also set in os.environ)
  rclpy_context   an initialised rclpy Context on that domain, shut down afterwards
  spawn           start a subprocess (a Rust node, an rclpy peer script) that is always
                  killed, with its whole process group, when the test ends
  repo_root       the repository root (pathlib.Path)
  python_exe      the interpreter running the tests (the venv's), for rclpy peer scripts
  interface_packages  fails clearly unless build/ros_install is built and on the paths
"""

from __future__ import annotations

import itertools
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
ROS_PREFIX = REPO_ROOT / "build" / "ros_install"

# Fast DDS derives UDP ports from the domain id; ids above 101 overflow the port range
# for more than a few participants, so hand out 1..101 (0 is every tool's default and
# stays free for a developer's own experiments).
_MAX_DOMAIN_ID = 101
_domain_ids = itertools.count(1)


def _interfaces() -> list[str]:
    """Names of the network interfaces of the current network namespace."""
    return sorted(name for _, name in socket.if_nameindex())


def pytest_configure(config: pytest.Config) -> None:
    # rosidl's parser (lark-parser 0.12) imports deprecated stdlib modules; not ours to fix.
    config.addinivalue_line("filterwarnings", "ignore:module 'sre_:DeprecationWarning")
    # Refuse to start any participant outside an isolated namespace: DDS discovery
    # would multicast on the host's real networks.
    names = _interfaces()
    if names != ["lo"]:
        pytest.exit(
            "tests/interop must run inside a network namespace with only 'lo' "
            f"(found interfaces: {', '.join(names)}). Run it as: "
            "../shared/tools/netns-run .venv/bin/python -m pytest tests/interop",
            returncode=3,
        )


@pytest.fixture(scope="session")
def interface_packages() -> None:
    """Fails with a clear message when our built interface packages are not importable."""
    lib = str(ROS_PREFIX / "lib")
    if not (ROS_PREFIX / ".agent_driver_build.stamp").is_file():
        pytest.fail(f"{ROS_PREFIX} is not built: run tests/setup_env.sh", pytrace=False)
    if lib not in os.environ.get("LD_LIBRARY_PATH", "").split(os.pathsep):
        pytest.fail("our interface packages are not on the paths: `. tests/env.sh` first", pytrace=False)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture
def ros_domain_id(monkeypatch: pytest.MonkeyPatch) -> int:
    """A domain id unique within this test run, exported as ROS_DOMAIN_ID for the test.

    Processes started with `spawn` inherit it; in-process rclpy should use
    `rclpy_context` (or pass `domain_id=` to rclpy.init) rather than rely on the env.
    """
    n = next(_domain_ids)
    if n > _MAX_DOMAIN_ID:
        pytest.fail(f"more than {_MAX_DOMAIN_ID} tests asked for a ROS domain id in one run")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(n))
    return n


@pytest.fixture
def rclpy_context(ros_domain_id: int):
    """A fresh rclpy Context on the test's domain; shut down (nodes with it) at the end."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain_id)
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


class Spawned:
    """A started subprocess whose stdout and stderr go to one log file."""

    def __init__(self, proc: subprocess.Popen, log_path: Path, argv: list[str]):
        self.proc = proc
        self.log_path = log_path
        self.argv = argv

    @property
    def pid(self) -> int:
        return self.proc.pid

    def output(self) -> str:
        """Everything the process wrote so far (stdout and stderr interleaved)."""
        return self.log_path.read_text(errors="replace")

    def wait(self, timeout: float) -> int:
        """Wait for exit; on timeout raise with the log, so the failure shows why."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"{self.argv[0]} still running after {timeout} s; output:\n{self.output()}"
            ) from None

    def wait_for_output(self, text: str, timeout: float) -> None:
        """Wait until `text` appears in the output; raise with the log if it does not."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        if text in self.output():
            return
        state = "running" if self.proc.poll() is None else f"exited {self.proc.returncode}"
        raise AssertionError(f"{text!r} not printed by {self.argv[0]} ({state}); output:\n{self.output()}")

    def kill(self, grace: float = 3.0) -> None:
        """SIGTERM the process group, then SIGKILL what is left after `grace` seconds."""
        if self.proc.poll() is None:
            _signal_group(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                pass
        # Children may outlive the leader; the group id stays the leader's pid.
        _signal_group(self.proc.pid, signal.SIGKILL)
        if self.proc.poll() is None:
            self.proc.wait(timeout=5)


def _signal_group(pgid: int, sig: signal.Signals) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


@pytest.fixture
def spawn(tmp_path: Path, ros_domain_id: int):
    """Start subprocesses that are always killed when the test ends.

    Usage: `p = spawn([sys.executable, "-c", code], env={"X": "1"}, name="peer")`.
    The child gets os.environ (with the test's ROS_DOMAIN_ID) updated by `env`, its own
    process group (so the kill reaches its children), stdin closed, and its output in
    `tmp_path/<name>.log` (see Spawned.output()).
    """
    started: list[Spawned] = []

    def start(argv, *, env: dict[str, str] | None = None, name: str | None = None,
              cwd: Path | None = None) -> Spawned:
        argv = [str(a) for a in argv]
        full_env = dict(os.environ)
        full_env["ROS_DOMAIN_ID"] = str(ros_domain_id)
        full_env.setdefault("PYTHONUNBUFFERED", "1")
        if env:
            full_env.update(env)
        label = name or Path(argv[0]).name
        log_path = tmp_path / f"{label}-{len(started)}.log"
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(
                argv, env=full_env, cwd=cwd or REPO_ROOT, stdin=subprocess.DEVNULL,
                stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
            )
        handle = Spawned(proc, log_path, argv)
        started.append(handle)
        return handle

    try:
        yield start
    finally:
        for handle in reversed(started):
            handle.kill()


@pytest.fixture(scope="session")
def python_exe() -> str:
    """The interpreter running the tests (the project venv's), for rclpy peer scripts."""
    return sys.executable
