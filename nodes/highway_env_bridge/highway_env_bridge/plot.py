"""The closed-loop summary as a plot: success rate vs traffic density, one line per variant."""

from __future__ import annotations

import json
from pathlib import Path


def plot_summary(summary_path: Path, out: Path) -> None:
    """Draws ``agent_driver closed-loop``'s summary.json (see docs/closed_loop.md) to a PNG.

    Accepts the runs as a list under ``runs`` (or the top-level list), each with
    ``variant``, ``density`` and ``success_rate`` (0..1) or ``successes`` / ``episodes``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = json.loads(Path(summary_path).read_text())
    runs = data.get("runs", data) if isinstance(data, dict) else data
    series: dict[str, list[tuple[float, float]]] = {}
    lanes = set()
    for r in runs:
        if "success_rate" in r:
            rate = float(r["success_rate"])
        else:
            rate = float(r["successes"]) / max(1, int(r["episodes"]))
        if rate > 1.0:  # a percentage
            rate /= 100.0
        series.setdefault(r["variant"], []).append((float(r["density"]), 100.0 * rate))
        if "lanes" in r:
            lanes.add(r["lanes"])
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    for variant, pts in sorted(series.items()):
        pts.sort()
        ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=variant)
    ax.set_xlabel("vehicles_density")
    ax.set_ylabel("success (%)")
    ax.set_ylim(-5, 105)
    title = "closed loop in highway-env"
    if lanes:
        title += f" ({', '.join(str(x) for x in sorted(lanes))} lanes)"
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
