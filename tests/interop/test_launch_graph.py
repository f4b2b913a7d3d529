"""`agent_driver launch` seen from real ROS 2 Jazzy rclpy, whatever starts first.

Three launches of the seven nodes; each is watched by six fresh rclpy processes
(peers/graph_watcher.py, Fast DDS): two started 1 s before the launcher, two within
0.5 s of it, two 1 s after the graph is ready (peers/launch_graph.py defines readiness).
Every watcher must see, within 5 s of the later of its own start and the graph's
readiness, all seven node names, each node's topics (publishers and subscriptions) and
services attributed to that node, its six parameter services, and an answer to
`ros2 param list` (rcl_interfaces/srv/ListParameters) that lists the expected
parameters (a call unanswered after 2 s is sent again, as a user would re-run it:
see docs/interop.md on a reply lost in the service server). SIGINT to the launcher then
stops every node (exit code 0).

Before launch_scripts/patches/rustdds-0.15.1-discovery-timestamps.patch, a watcher
started before the graph missed some nodes' first endpoints for good (0 of 6 runs saw
the whole graph): RustDDS sent its discovery data without source timestamps, and Fast
DDS's timestamp-ordered built-in reader history skipped resent early samples
(docs/interop.md). tests/bench/launch_graph_rates.py runs many more launches and
reports the rates per order.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from peers.launch_graph import NODES, ORDERS, run_launch

LAUNCHES = 3
DEADLINE_S = 5.0
# fresh rclpy watchers per start order and launch: 6 per launch, 18 in all
PER_ORDER = 2


def bin_dir(repo_root: Path) -> Path:
    return Path(os.environ.get("AGENT_DRIVER_BIN_DIR", repo_root / "target/rustdds-patched/debug"))


@pytest.mark.parametrize("launch", range(LAUNCHES))
def test_rclpy_sees_the_whole_launched_graph_whatever_starts_first(launch, ros_domain_id, repo_root,
                                                                   tmp_path, capsys):
    bins = bin_dir(repo_root)
    for exe in ["agent_driver", *NODES]:
        assert (bins / exe).is_file(), f"{bins / exe} not built"
    result = run_launch(bins=bins, work=tmp_path, domain_id=ros_domain_id, per_order=PER_ORDER)
    with capsys.disabled():
        print(f"\nlaunch {launch}: " + ", ".join(
            f"{w.order} {'never' if w.latency is None else f'{w.latency:+.2f} s'}" for w in result.watchers))
    assert result.ready is not None, f"the graph never got ready:\n{result.launcher_output[-4000:]}"
    assert sorted(w.order for w in result.watchers) == sorted(ORDERS * PER_ORDER)
    late = [w for w in result.watchers if w.latency is None or w.latency > DEADLINE_S]
    assert not late, (f"watchers that did not see the whole graph within {DEADLINE_S} s:\n"
                      + result.describe())
    assert result.launcher_rc == 0, result.launcher_output[-4000:]
    for n in NODES:
        assert f"{n} stopped (exit code 0)" in result.launcher_output, result.launcher_output[-4000:]
    assert "all nodes stopped" in result.launcher_output
