"""Fixtures for the bag oracle tests: our Rust tools, and bags written by them.

The Rust side is driven through three small programs of the `agent_driver_bag` crate:
`write_sample` (writes a bag with known values), `dump_bag` (prints what our reader
recovers, as JSON) and `bag_info`. `run_tests.sh` builds them and passes their paths in
BAG_WRITE_SAMPLE / BAG_DUMP / BAG_INFO; without those variables they are built here.
"""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@dataclass
class Tools:
    write_sample: Path
    dump_bag: Path
    bag_info: Path

    def write(self, out: Path, *args: str) -> Path:
        subprocess.run([str(self.write_sample), str(out), *args], check=True, capture_output=True)
        return out

    def dump(self, bag: Path, *args: str) -> tuple[int, dict]:
        proc = subprocess.run([str(self.dump_bag), str(bag), *args], capture_output=True, text=True)
        assert proc.returncode in (0, 2), f'dump_bag failed ({proc.returncode}): {proc.stderr}'
        return proc.returncode, json.loads(proc.stdout)

    def info(self, bag: Path) -> subprocess.CompletedProcess:
        return subprocess.run([str(self.bag_info), str(bag)], capture_output=True, text=True)


def _build() -> Tools:
    target = Path(os.environ.get('CARGO_TARGET_DIR', REPO / 'target'))
    subprocess.run(
        ['cargo', 'build', '-q', '-p', 'agent_driver_bag', '--example', 'write_sample',
         '--example', 'dump_bag', '--bin', 'bag_info'],
        cwd=REPO, check=True,
    )
    return Tools(target / 'debug/examples/write_sample', target / 'debug/examples/dump_bag',
                 target / 'debug/bag_info')


@pytest.fixture(scope='session')
def tools() -> Tools:
    env = ('BAG_WRITE_SAMPLE', 'BAG_DUMP', 'BAG_INFO')
    if all(os.environ.get(k) for k in env):
        return Tools(*(Path(os.environ[k]) for k in env))
    return _build()


@pytest.fixture(scope='session')
def sample_bag(tools: Tools, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Our writer's sample bag with default options (zstd chunks)."""
    return tools.write(tmp_path_factory.mktemp('ours') / 'sample')


def agent_driver_binary() -> Path:
    """The `agent_driver` command of this checkout's debug build (a plain function: the
    tests call it from helpers; `from conftest import agent_driver_binary`)."""
    candidates = []
    if os.environ.get('CARGO_TARGET_DIR'):
        candidates.append(Path(os.environ['CARGO_TARGET_DIR']) / 'debug/agent_driver')
    candidates += [REPO / 'target/rustdds-patched/debug/agent_driver',
                   REPO / 'target/debug/agent_driver']
    for c in candidates:
        if c.is_file():
            return c
    pytest.fail('no agent_driver binary; build it first: '
                'launch_scripts/cargo_patched.sh build -p agent_driver_cli')
