#!/usr/bin/env python3
"""Side by side: our 20 tool functions against the reference Python's, same frames, same run.

The reference (github.com/PointsCoder/Agent-Driver, the `agentdriver` package) is imported
at run time from a checkout outside this repository, named by AGENT_DRIVER_REFERENCE (the
folder holding `agentdriver/`). Nothing of it is copied here. Without it the script says so
and exits 0 (a skip).

What it does, in one process and one run:
1. generates synthetic frames (numpy, fixed seed) in the reference's per-frame layout
   (paper frame: x right, y forward; grids [row = y, col = x]) and the same frames in ours
   (base_link, REP 103: x forward, y left; grids row-major, row along base y);
2. times each reference function (the `FuncAgent` methods) on every frame: 3 untimed
   warm-up calls, then one `perf_counter_ns` sample per call, `--rounds` passes over the
   frames;
3. runs our half (`nodes/tools/benches/vs_reference.rs`, release) on the same frames with
   the same arguments and the same sampling, and reads its `RESULT {json}` lines;
4. prints (and with --markdown FILE writes) a table of medians and ratios ours / reference,
   with machine, CPU model, load average before and after, and the commit.

Run: AGENT_DRIVER_REFERENCE=/path/to/Agent-Driver .venv/bin/python tests/bench/tools_vs_reference.py
"""

import argparse
import gc
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import types

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# (ours, reference FuncAgent method). check_collision_for_planned_trajectory is our box +
# occupancy check; the reference's nearest tool, check_occupancy_for_planned_trajectory,
# looks up occupancy only (less work): the row says so.
PAIRS = [
    ("get_leading_object_detection", "get_leading_object_detection"),
    ("get_surrounding_object_detections", "get_surrounding_object_detections"),
    ("get_front_object_detections", "get_front_object_detections"),
    ("get_object_detections_in_range", "get_object_detections_in_range"),
    ("get_all_object_detections", "get_all_object_detections"),
    ("get_leading_object_future_trajectory", "get_leading_object_future_trajectory"),
    ("get_future_trajectories_for_specific_objects", "get_future_trajectories_for_specific_objects"),
    ("get_future_trajectories_in_range", "get_future_trajectories_in_range"),
    ("get_future_waypoint_of_specific_objects_at_timestep",
     "get_future_waypoint_of_specific_objects_at_timestep"),
    ("get_all_future_trajectories", "get_all_future_trajectories"),
    ("get_occupancy_at_locations_for_timestep", "get_occupancy_at_locations_for_timestep"),
    ("check_collision_for_planned_trajectory", "check_occupancy_for_planned_trajectory"),
    ("get_drivable_at_locations", "get_drivable_at_locations"),
    ("check_drivable_of_planned_trajectory", "check_drivable_of_planned_trajectory"),
    ("get_lane_category_at_locations", "get_lane_category_at_locations"),
    ("get_distance_to_shoulder_at_locations", "get_distance_to_shoulder_at_locations"),
    ("get_current_shoulder", "get_current_shoulder"),
    ("get_distance_to_lane_divider_at_locations", "get_distance_to_lane_divider_at_locations"),
    ("get_current_lane_divider", "get_current_lane_divider"),
    ("get_nearest_pedestrian_crossing", "get_nearest_pedestrian_crossing"),
]

CLASSES = [("car", 0.5, 1.9, 4.6), ("pedestrian", 0.2, 0.7, 0.7), ("truck", 0.1, 2.5, 7.0),
           ("barrier", 0.1, 0.5, 2.5), ("bicycle", 0.1, 0.6, 1.7)]
N = 200  # cells per side
RES = 0.5


def import_reference():
    """The reference's FuncAgent, or (None, why)."""
    root = os.environ.get("AGENT_DRIVER_REFERENCE")
    if not root:
        return None, "AGENT_DRIVER_REFERENCE is not set (point it at a checkout of the reference, the folder holding agentdriver/)"
    if not os.path.isdir(os.path.join(root, "agentdriver", "functional_tools")):
        return None, f"{root} has no agentdriver/functional_tools"
    sys.path.insert(0, root)
    stubbed = []
    # Modules the tool module imports but no timed function calls (skimage's polygon and
    # shapely serve the collision helpers, matplotlib debug plots). When they are not
    # installed, an empty stand-in lets the import succeed; any call into one raises.
    for mod, attrs in [("skimage", []), ("skimage.draw", ["polygon"]), ("matplotlib", []),
                       ("matplotlib.pyplot", []), ("shapely", []),
                       ("shapely.geometry", ["Polygon", "LineString"])]:
        try:
            __import__(mod)
        except ImportError:
            m = types.ModuleType(mod)
            for a in attrs:
                def unavailable(*_a, _name=f"{mod}.{a}", **_k):
                    raise RuntimeError(f"{_name} is a stand-in: not installed")
                setattr(m, a, unavailable)
            sys.modules[mod] = m
            stubbed.append(mod)
    try:
        from agentdriver.functional_tools.functional_agent import FuncAgent
    except Exception as e:  # the reference's own imports failed
        return None, f"importing the reference failed: {e!r}"
    return (FuncAgent, stubbed), None


def gen_frames(np, n_frames, seed):
    """(reference data_dicts, our frames as JSON-able dicts, per-frame arguments)."""
    rng = np.random.default_rng(seed)
    centres = -50.0 + (np.arange(N) + 0.5) * RES  # cell centre coordinate per index
    ref_frames, ours, args = [], [], []
    for _ in range(n_frames):
        # objects in the paper frame
        n_obj = int(rng.integers(20, 61))
        objs = []
        for i in range(n_obj):
            k = rng.choice(len(CLASSES), p=[c[1] for c in CLASSES])
            name, _, w, l = CLASSES[k]
            x, y = rng.uniform(-25, 25), rng.uniform(-20, 50)
            if i == 0:  # a leader in the ego lane
                x, y = rng.normal(0, 0.5), rng.uniform(4, 9)
            yaw = rng.normal(0, 0.1)
            v = np.array([rng.normal(0, 0.5), rng.uniform(0, 12)])
            traj = np.array([[x, y]]) + v[None, :] * (0.5 * np.arange(1, 7))[:, None]
            objs.append(dict(name=name, id=i, x=x, y=y, w=w * rng.uniform(0.9, 1.1),
                             l=l * rng.uniform(0.9, 1.1), yaw=yaw, v=v, traj=traj))
        # road along y: lanes of width lw, boundaries at the outer edges
        lw = rng.uniform(3.2, 3.7)
        n_left, n_right = int(rng.integers(0, 3)), int(rng.integers(1, 3))
        x0 = rng.normal(0, 0.3)  # offset of the ego in its lane
        left_edge, right_edge = x0 - lw / 2 - n_left * lw, x0 + lw / 2 + n_right * lw
        X, Y = np.meshgrid(centres, centres)  # [row = y, col = x]
        drivable = (X > left_edge) & (X < right_edge)
        lane = np.zeros((3, N, N), dtype=bool)
        for e in (left_edge, right_edge):
            lane[2] |= np.abs(X - e) < RES / 2
        for j in range(1, n_left + n_right + 1):
            lane[0] |= (np.abs(X - (left_edge + j * lw)) < RES / 2) & (np.mod(Y, 6.0) < 3.0)
        if rng.random() < 0.5:
            yc = rng.uniform(-10, 35)
            lane[1] |= drivable & (Y > yc) & (Y < yc + 4)
        probs = np.where(lane, rng.uniform(0.55, 0.99, lane.shape), 0.0).astype(np.float32)
        occ = np.zeros((5, N, N), dtype=np.float32)
        for o in objs:
            for t in range(5):
                cx, cy = (o["x"], o["y"]) if t == 0 else o["traj"][t - 1]
                box = (np.abs(X - cx) < o["w"] / 2) & (np.abs(Y - cy) < o["l"] / 2)
                occ[t][box] = 0.8
        ref = {
            "objects": [{"name": o["name"], "id": o["id"],
                         "bbox": np.array([o["x"], o["y"], 0.0, o["w"], o["l"], 1.5, o["yaw"], 0, 0]),
                         "traj": o["traj"]} for o in objs],
            "occupancy": occ,
            "map": {"drivable": drivable, "lane": lane, "lane_probs": probs},
        }
        ref_frames.append(ref)

        # ours: base_link = (paper y, -paper x); our grid[r, c] = paper[c, N-1-r]
        def to_ours(a):
            g = a.T[::-1, :]
            flat = np.ascontiguousarray(g).ravel()
            nz = np.flatnonzero(flat)
            return {"nonzero": [[int(i), round(float(flat[i]), 4)] for i in nz]}

        def b(p):
            return [float(p[1]), float(-p[0])]

        ours.append({
            "objects": [{"id": o["id"], "category": o["name"], "x": o["y"], "y": -o["x"],
                         "yaw": o["yaw"], "length": o["l"], "width": o["w"],
                         "vx": float(o["v"][1]), "vy": float(-o["v"][0])} for o in objs],
            "predictions": [{"id": o["id"], "category": o["name"], "x": o["y"], "y": -o["x"],
                             "modes": [{"confidence": 1.0, "time_step": 0.5,
                                        "waypoints": [b(p) for p in o["traj"]]}]} for o in objs],
            "occupancy": {"times": [0.0, 0.5, 1.0, 1.5, 2.0], "grids": [to_ours(g) for g in occ]},
            "map": {"drivable": to_ours(drivable.astype(np.float32)),
                    "lane_divider": to_ours(probs[0]), "ped_crossing": to_ours(probs[1]),
                    "boundary": to_ours(probs[2])},
        })
        # arguments, as the LLM would send them (paper frame, 2 decimals)
        r2 = lambda v: round(float(v), 2)
        rng_args = {"x_start": r2(-rng.uniform(5, 15)), "x_end": r2(rng.uniform(5, 15)),
                    "y_start": r2(-rng.uniform(0, 5)), "y_end": r2(rng.uniform(20, 40))}
        ids = [0] + [int(i) for i in rng.choice(np.arange(1, n_obj), 2, replace=False)]
        locs = [[r2(rng.normal(0, 1)), r2(2.0 * k)] for k in range(5)]
        traj = [[r2(rng.normal(0, 0.3)), r2(2.0 * (k + 1))] for k in range(6)]
        args.append(dict(range=rng_args, ids=ids, locs=locs, traj=traj,
                         occ_t=int(rng.integers(0, 5)), wp_t=int(rng.integers(1, 6))))
    return ref_frames, ours, args


def ref_call(agent, ref_name, a):
    """The reference method with this frame's arguments (bound, no arguments left)."""
    m = getattr(agent, ref_name)
    r = a["range"]
    table = {
        "get_object_detections_in_range": lambda: m(r["x_start"], r["x_end"], r["y_start"], r["y_end"]),
        "get_future_trajectories_in_range": lambda: m(r["x_start"], r["x_end"], r["y_start"], r["y_end"]),
        "get_future_trajectories_for_specific_objects": lambda: m(a["ids"]),
        "get_future_waypoint_of_specific_objects_at_timestep": lambda: m(a["ids"], a["wp_t"]),
        "get_occupancy_at_locations_for_timestep": lambda: m(a["locs"], a["occ_t"]),
        "check_occupancy_for_planned_trajectory": lambda: m(a["traj"]),
        "get_drivable_at_locations": lambda: m(a["locs"]),
        "check_drivable_of_planned_trajectory": lambda: m(a["traj"]),
        "get_lane_category_at_locations": lambda: m(a["locs"], return_score=True),
        "get_distance_to_shoulder_at_locations": lambda: m(a["locs"]),
        "get_distance_to_lane_divider_at_locations": lambda: m(a["locs"]),
    }
    return table.get(ref_name, m)


def our_args(name, a):
    """Our JSON arguments for the same call."""
    d = {
        "get_object_detections_in_range": a["range"],
        "get_future_trajectories_in_range": a["range"],
        "get_future_trajectories_for_specific_objects": {"object_ids": a["ids"]},
        "get_future_waypoint_of_specific_objects_at_timestep": {"object_ids": a["ids"], "timestep": a["wp_t"]},
        "get_occupancy_at_locations_for_timestep": {"locations": a["locs"], "timestep": a["occ_t"]},
        "check_collision_for_planned_trajectory": {"trajectory": a["traj"]},
        "get_drivable_at_locations": {"locations": a["locs"]},
        "check_drivable_of_planned_trajectory": {"trajectory": a["traj"]},
        "get_lane_category_at_locations": {"locations": a["locs"], "return_prob": True},
        "get_distance_to_shoulder_at_locations": {"locations": a["locs"]},
        "get_distance_to_lane_divider_at_locations": {"locations": a["locs"]},
    }.get(name, {})
    return json.dumps(d)


def time_reference(np, FuncAgent, ref_frames, args, rounds):
    agents = [FuncAgent(f) for f in ref_frames]
    out = {}
    for _, ref_name in PAIRS:
        calls = [ref_call(ag, ref_name, a) for ag, a in zip(agents, args)]
        for _ in range(3):
            calls[0]()
        gc.collect()
        samples, chars = [], 0
        for _ in range(rounds):
            for c in calls:
                t0 = time.perf_counter_ns()
                res = c()
                samples.append((time.perf_counter_ns() - t0) / 1e3)
                text = res[0] if isinstance(res, tuple) else res
                chars += len(text) if isinstance(text, str) else 0
        s = np.array(samples)
        out[ref_name] = {"n": len(samples), "median_us": float(np.percentile(s, 50)),
                         "p90_us": float(np.percentile(s, 90)), "p99_us": float(np.percentile(s, 99)),
                         "mean_chars": chars / len(samples)}
    return out


def run_ours(input_path, cmd):
    env = dict(os.environ, TOOLS_VS_REFERENCE_INPUT=input_path)
    p = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, shell=True)
    if p.returncode != 0:
        sys.exit(f"our half failed ({cmd}):\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")
    res = {}
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            r = json.loads(line[len("RESULT "):])
            res[r["function"]] = r
    return res


def machine():
    model = "?"
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO,
                            capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                           capture_output=True, text=True).stdout.strip()
    return model, commit + (" (tree has uncommitted changes)" if dirty else "")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=5, help="passes over the frames per function")
    ap.add_argument("--seed", type=int, default=20261220)
    ap.add_argument("--markdown", help="also write the table to this file")
    ap.add_argument("--json", help="also write all figures to this file")
    ap.add_argument("--ours-cmd", default="launch_scripts/cargo_patched.sh bench -q -p agent_driver_tools --bench vs_reference",
                    help="command that runs our half (reads TOOLS_VS_REFERENCE_INPUT)")
    ns = ap.parse_args()

    ref, why = import_reference()
    if ref is None:
        print(f"SKIP tools_vs_reference: {why}")
        return 0
    FuncAgent, stubbed = ref
    import numpy as np

    model, commit = machine()
    load_before = os.getloadavg()
    t_start = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    ref_frames, ours, args = gen_frames(np, ns.frames, ns.seed)
    for fr, a in zip(ours, args):
        fr["calls"] = [[o, our_args(o, a)] for o, _ in PAIRS]
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump({"rounds": ns.rounds, "frames": ours}, f)
        input_path = f.name
    try:
        # ours first builds (if needed) and runs; the reference runs right after it
        our = run_ours(input_path, ns.ours_cmd)
        theirs = time_reference(np, FuncAgent, ref_frames, args, ns.rounds)
    finally:
        os.unlink(input_path)
    load_after = os.getloadavg()

    lines = [
        f"Run {t_start}, commit {commit}; machine {platform.node()} ({os.cpu_count()} CPUs), "
        f"CPU {model}; load average before {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}, "
        f"after {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f}; Python {platform.python_version()}, "
        f"numpy {np.__version__}; {ns.frames} frames x {ns.rounds} rounds per function"
        + (f"; stand-ins for the uncalled imports {', '.join(stubbed)}" if stubbed else ""),
        "",
        "| function | ours median (µs) | reference median (µs) | ours / reference | ours p90 | reference p90 | chars ours / reference |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = []
    for o, r in PAIRS:
        a, b = our[o], theirs[r]
        ratio = a["median_us"] / b["median_us"]
        name = o if o == r else f"{o} (reference: {r}, occupancy only)"
        lines.append(f"| {name} | {a['median_us']:.2f} | {b['median_us']:.2f} | {ratio:.2f} | "
                     f"{a['p90_us']:.2f} | {b['p90_us']:.2f} | {a['mean_chars']:.0f} / {b['mean_chars']:.0f} |")
        rows.append({"function": o, "reference_function": r, "ours": a, "reference": b, "ratio": ratio})
    table = "\n".join(lines)
    print(table)
    slower = [x["function"] for x in rows if x["ratio"] > 1.0]
    print(f"\nours slower than the reference's median: {len(slower)} of {len(rows)}"
          + (f" ({', '.join(slower)})" if slower else ""))
    if ns.markdown:
        with open(ns.markdown, "w") as f:
            f.write(table + "\n")
    if ns.json:
        with open(ns.json, "w") as f:
            json.dump({"commit": commit, "cpu": model, "load_before": load_before,
                       "load_after": load_after, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
