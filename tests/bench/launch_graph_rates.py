#!/usr/bin/env python3
"""How often does a fresh rclpy process see the whole launched graph, by start order?

Figures, not a test (tests/interop/test_launch_graph.py is the test). Runs LAUNCHES
launches of the seven nodes (`agent_driver launch`, debug build of the patched RustDDS
unless AGENT_DRIVER_BIN_DIR says otherwise), each watched by PER_ORDER fresh rclpy
processes per start order (before / together / after, see
tests/interop/peers/launch_graph.py), and prints per order how many watchers saw all
nodes, topics, services and parameter answers within 5 s of the later of their start
and the graph's readiness, within their whole watch (25 s), and the latency quantiles.
Must run inside the private network namespace, with the rclpy environment:

    . tests/env.sh
    ../shared/tools/netns-run .venv/bin/python tests/bench/launch_graph_rates.py \\
        [--launches 10] [--per-order 2] [--json out.json]

The rates go in docs/interop.md.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "interop"))

from peers.launch_graph import NODES, ORDERS, run_launch  # noqa: E402

DEADLINE_S = 5.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--launches", type=int, default=10)
    ap.add_argument("--per-order", type=int, default=2, help="watchers per order and launch")
    ap.add_argument("--first-domain", type=int, default=60)
    ap.add_argument("--json", type=Path, help="write every watcher's result here")
    args = ap.parse_args()
    if sorted(n for _, n in socket.if_nameindex()) != ["lo"]:
        print("run inside ../shared/tools/netns-run (only 'lo' may exist)", file=sys.stderr)
        return 2
    bins = Path(os.environ.get("AGENT_DRIVER_BIN_DIR") or REPO / "target/rustdds-patched/debug")
    for exe in ["agent_driver", *NODES]:
        if not (bins / exe).is_file():
            print(f"{bins / exe} not built", file=sys.stderr)
            return 2
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}; bins {bins}")
    rows = []
    t_start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="launch_rates_") as tmp:
        for i in range(args.launches):
            domain = args.first_domain + i % 40
            res = run_launch(bins=bins, work=Path(tmp) / f"launch{i}", domain_id=domain,
                             per_order=args.per_order)
            line = []
            for w in res.watchers:
                rows.append({"launch": i, "order": w.order, "latency": w.latency,
                             "ready": res.ready, "start": (w.result or {}).get("start"),
                             "missing": (w.result or {}).get("missing"),
                             "detail": (w.result or {}).get("detail")})
                line.append(f"{w.tag} {'never' if w.latency is None else f'{w.latency:+.2f}'}")
            print(f"launch {i:2d} (domain {domain}, stop rc {res.launcher_rc}): " + ", ".join(line), flush=True)
    print(f"\n{args.launches} launches in {time.monotonic() - t_start:.0f} s; per order "
          f"(within {DEADLINE_S:.0f} s / within the watch / latency median, max):")
    for order in ORDERS:
        lat = [r["latency"] for r in rows if r["order"] == order]
        ok = [x for x in lat if x is not None and x <= DEADLINE_S]
        seen = [x for x in lat if x is not None]
        med = f"{statistics.median(seen):.2f}" if seen else "-"
        mx = f"{max(seen):.2f}" if seen else "-"
        print(f"  {order:8s} {len(ok):3d} of {len(lat):3d} / {len(seen):3d} of {len(lat):3d} / "
              f"{med} s, {mx} s")
    retried = [(r["launch"], r["order"], n) for r in rows for n, d in (r["detail"] or {}).items()
               if d.get("retries")]
    print(f"ListParameters calls sent again after 2 s without an answer: {len(retried)} {retried}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
