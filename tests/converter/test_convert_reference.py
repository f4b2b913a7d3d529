"""The reference-data converter (nodes/reference_converter/convert_reference.py) on small
synthetic pickles made to the documented layout of the reference data (x right, y
forward; grids [row = forward, col = right]). The bag is read back with the independent
`rosbags` reader and with our Rust reader (`agent_driver info`).

Run: .venv/bin/python -m pytest tests/converter (the agent_driver binary from
$AGENT_DRIVER_BIN_DIR, default target/rustdds-patched/debug).
"""

from __future__ import annotations

import json
import math
import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "nodes" / "reference_converter"))
import convert_reference as cr  # noqa: E402

SCENE_A = ["tok_a0", "tok_a1", "tok_a2"]
SCENE_B = ["tok_b0", "tok_b1"]
SPEED = 5.0  # m/s forward in scene A: 2.5 m per keyframe


def ref_cell(x_right: float, y_fwd: float) -> tuple[int, int]:
    """(row, col) of the reference grid cell whose centre is at (x_right, y_fwd)."""
    return int(round((y_fwd + 49.75) / 0.5)), int(round((x_right + 49.75) / 0.5))


def ros_cell(x_fwd: float, y_left: float) -> int:
    """Index into nav_msgs data of the base_link point (x_fwd, y_left), origin -50,-50."""
    col = int(math.floor((x_fwd + 50.0) / 0.5))
    row = int(math.floor((y_left + 50.0) / 0.5))
    return row * 200 + col


def frame(moving: bool, goal: list[float]) -> dict:
    step = SPEED * 0.5 if moving else 0.0
    occupancy = np.zeros((5, 200, 200), dtype=np.float32)
    # one occupied cell at 10.25 m ahead and 9.75 m to the LEFT (x_right = -9.75), t = 0
    occupancy[0][ref_cell(-9.75, 10.25)] = 0.9
    drivable = np.zeros((200, 200), dtype=np.float32)
    drivable[ref_cell(4.75, 20.25)] = 1.0  # 20.25 m ahead, 4.75 m to the right
    lane = np.zeros((3, 200, 200), dtype=np.float32)
    lane[2][ref_cell(-30.25, -0.25)] = 1.0  # boundary 30.25 m to the left, 0.25 m behind
    car_yaw = -math.pi  # mmdet3d 0.17 yaw of a box heading forward (+y)
    ped_yaw = -math.pi / 2  # heading to the right (+x)
    return {
        "ego_states": np.array([0.0, SPEED if moving else 0.0, 0.8, -0.1, 0.05, 4.084, 1.85, SPEED if moving else 0.0, 0.01]),
        "ego_hist_traj": np.array([[0.0, -4 * step], [0.0, -3 * step], [0.0, -2 * step], [0.0, -step], [0.0, 0.0]]),
        "ego_hist_traj_diff": np.full((4, 2), [0.0, step]),
        "ego_fut_traj": np.array([[0.0, i * step] for i in range(7)]),
        "ego_fut_traj_diff": np.full((6, 2), [0.0, step]),
        "goal": np.array(goal),
        "objects": [
            {"id": 0, "name": "car", "bbox": np.array([3.0, 10.0, -1.0, 1.9, 4.6, 1.6, car_yaw, 0.0, 0.0]),
             "traj": np.array([[3.0, 10.0 + 2.0 * (i + 1)] for i in range(12)])},
            {"id": 1, "name": "pedestrian", "bbox": np.array([-2.0, 5.0, -1.2, 0.6, 0.7, 1.8, ped_yaw, 0.0, 0.0]),
             "traj": np.array([[-2.0 + 0.5 * (i + 1), 5.0] for i in range(12)])},
            {"id": 2, "name": "car", "bbox": np.array([np.nan, 1, 0, 1, 1, 1, 0, 0, 0]), "traj": np.zeros((12, 2))},
        ],
        "occupancy": occupancy,
        "map": {"drivable": drivable, "lane": lane, "lane_probs": lane.copy()},
    }


@pytest.fixture(scope="module")
def reference_data(tmp_path_factory) -> Path:
    data = tmp_path_factory.mktemp("ref") / "data"
    (data / "val").mkdir(parents=True)
    (data / "metrics").mkdir()
    tokens = SCENE_A + SCENE_B
    json.dump({"train": [], "val": tokens, "val_all": tokens}, (data / "split.json").open("w"))
    for t in SCENE_A:
        pickle.dump(frame(True, [0.0, 0.0, 1.0]), (data / "val" / f"{t}.pkl").open("wb"))
    for t in SCENE_B:  # standing still: does not continue scene A
        pickle.dump(frame(False, [0.0, 1.0, 0.0]), (data / "val" / f"{t}.pkl").open("wb"))
    gt_traj, uniad, stp3 = {}, {}, {}
    for t in tokens:
        gt_traj[t] = np.array([[[0.0, 0.0]] + [[0.1 * i, 2.5 * i] for i in range(1, 7)]])
        u = np.zeros((1, 7, 200, 200), dtype=np.uint8)  # leading current frame, dropped
        u[0, 1][ref_cell(1.75, 8.25)] = 1  # vehicle 8.25 m ahead, 1.75 m right at 0.5 s
        uniad[t] = u
        # ST-P3 as stored: rows front to back, columns to the right; vehicle + pedestrian
        s = np.zeros((1, 6, 200, 200), dtype=np.uint8)
        for x_right, y_fwd in ((1.75, 8.25), (-3.25, 12.25)):
            r, c = ref_cell(x_right, y_fwd)
            s[0, 0, 199 - r, c] = 1
        stp3[t] = s
    for name, obj in (("gt_traj", gt_traj), ("uniad_gt_seg", uniad), ("stp3_gt_seg", stp3)):
        pickle.dump(obj, (data / "metrics" / f"{name}.pkl").open("wb"))
    return data


@pytest.fixture(scope="module")
def bag(reference_data, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bag") / "val_bag"
    stats = cr.convert(reference_data, out, "val")
    assert (stats.frames, stats.scenes, stats.objects, stats.dropped_objects) == (5, 2, 10, 5)
    return out


@pytest.fixture(scope="module")
def messages(bag):
    from rosbags.rosbag2 import Reader

    builder = cr.Builder(REPO / "msgs")
    out = []
    import yaml

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (meta["version"], meta["storage_identifier"]) == (8, "mcap")
    with Reader(bag) as reader:
        for conn, ts, raw in reader.messages():
            out.append((conn.topic, ts, builder.ts.deserialize_cdr(raw, conn.msgtype)))
    return out


def by_topic(messages, topic):
    return [(ts, m) for t, ts, m in messages if t == topic]


def yaw_of(q) -> float:
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def stamp_ns(h) -> int:
    return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec


def test_keyframe_order_stamps_and_scenes(messages):
    topics = [t for t, _, _ in messages]
    per_frame = [t for t, _ in cr.TOPICS]
    assert topics == per_frame * 5
    scenes = by_topic(messages, "/agent_driver/scene")
    assert [m.frame_token for _, m in scenes] == SCENE_A + SCENE_B
    assert [m.frame_index for _, m in scenes] == [0, 1, 2, 0, 1]
    assert len({m.scene_token for _, m in scenes[:3]}) == 1
    assert scenes[3][1].scene_token != scenes[0][1].scene_token
    stamps = [ts for ts, _ in scenes]
    assert np.diff(stamps[:3]).tolist() == [500_000_000] * 2
    assert stamps[3] - stamps[2] >= 5_000_000_000
    # every message of a keyframe carries the keyframe stamp as header and log time
    for t, ts, m in messages:
        if hasattr(m, "header"):
            assert stamp_ns(m.header) == ts, t


def test_odometry_integrates_the_motion_in_map(messages):
    odo = by_topic(messages, "/localization/kinematic_state")
    assert odo[0][1].header.frame_id == "map" and odo[0][1].child_frame_id == "base_link"
    xs = [m.pose.pose.position.x for _, m in odo]
    ys = [m.pose.pose.position.y for _, m in odo]
    assert xs[:3] == pytest.approx([0.0, 2.5, 5.0]) and ys[:3] == pytest.approx([0, 0, 0], abs=1e-9)
    assert xs[3] == 0.0  # a new scene starts at the map origin
    assert yaw_of(odo[1][1].pose.pose.orientation) == pytest.approx(0.0, abs=1e-9)
    tw = odo[0][1].twist.twist
    assert (tw.linear.x, tw.linear.y, tw.angular.z) == pytest.approx((SPEED, 0.0, 0.05))
    acc = by_topic(messages, "/localization/acceleration")[0][1]
    assert (acc.accel.accel.linear.x, acc.accel.accel.linear.y) == pytest.approx((0.8, -0.1))


def test_mission_goal_from_the_one_hot(messages):
    goals = [m.command for _, m in by_topic(messages, "/planning/mission_goal")]
    assert goals == [0, 0, 0, 1, 1]  # FORWARD in scene A, LEFT in scene B


def test_objects_positions_sizes_yaws_in_base_link(messages):
    det = by_topic(messages, "/perception/object_recognition/detection/objects")[0][1]
    assert det.header.frame_id == "base_link"
    assert len(det.objects) == 2  # the NaN box is dropped
    car, ped = det.objects
    p = car.kinematics.pose_with_covariance.pose
    assert (p.position.x, p.position.y, p.position.z) == pytest.approx((10.0, -3.0, -0.2))
    assert yaw_of(p.orientation) == pytest.approx(0.0, abs=1e-9)  # heading forward
    d = car.shape.dimensions
    assert (car.shape.type, d.x, d.y, d.z) == (0, pytest.approx(4.6), pytest.approx(1.9), pytest.approx(1.6))
    assert car.classification[0].label == 1  # CAR
    pp = ped.kinematics.pose_with_covariance.pose
    assert (pp.position.x, pp.position.y) == pytest.approx((5.0, 2.0))
    assert yaw_of(pp.orientation) == pytest.approx(-math.pi / 2)  # heading right = -y
    assert ped.classification[0].label == 7  # PEDESTRIAN

    pred = by_topic(messages, "/perception/object_recognition/objects")[0][1]
    path = pred.objects[0].kinematics.predicted_paths[0]
    assert len(path.path) == 13  # now + 12 steps of 0.5 s
    assert (path.time_step.sec, path.time_step.nanosec) == (0, 500_000_000)
    assert (path.path[0].position.x, path.path[0].position.y) == pytest.approx((10.0, -3.0))
    assert (path.path[1].position.x, path.path[1].position.y) == pytest.approx((12.0, -3.0))
    ped_path = pred.objects[1].kinematics.predicted_paths[0]
    assert (ped_path.path[2].position.x, ped_path.path[2].position.y) == pytest.approx((5.0, 1.0))
    assert yaw_of(ped_path.path[2].orientation) == pytest.approx(-math.pi / 2)
    assert pred.objects[0].object_id.uuid.tolist() != pred.objects[1].object_id.uuid.tolist()


def occupied(grid) -> list[int]:
    return np.flatnonzero(np.asarray(grid.data) != 0).tolist()


def test_grid_orientation_single_cell(messages):
    fc = by_topic(messages, "/perception/occupancy/forecast")[0][1]
    assert fc.frame_times.tolist() == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])
    g = fc.frames[0]
    assert (g.info.width, g.info.height, g.info.resolution) == (200, 200, pytest.approx(0.5))
    assert (g.info.origin.position.x, g.info.origin.position.y) == (-50.0, -50.0)
    assert g.header.frame_id == "base_link"
    # 10.25 m ahead, 9.75 m to the left -> row 119, col 120
    assert occupied(g) == [ros_cell(10.25, 9.75)] == [119 * 200 + 120]
    assert int(np.asarray(g.data)[119 * 200 + 120]) == 90
    assert all(not occupied(f) for f in fc.frames[1:])

    bev = by_topic(messages, "/perception/map/bev")[0][1]
    assert [layer.name for layer in bev.layers] == cr.MAP_LAYERS
    grids = {layer.name: layer.grid for layer in bev.layers}
    assert occupied(grids["drivable"]) == [ros_cell(20.25, -4.75)]
    assert np.asarray(grids["drivable"].data)[ros_cell(20.25, -4.75)] == 100
    assert occupied(grids["boundary"]) == [ros_cell(-0.25, 30.25)]
    assert not occupied(grids["lane_divider"]) and not occupied(grids["ped_crossing"])


def test_ground_truth_topics(messages):
    ts, fut = by_topic(messages, "/ground_truth/ego_future")[1]
    assert len(fut.poses) == 6 and fut.header.frame_id == "base_link"
    # gt_traj.pkl wins over ego_fut_traj: (0.1 i right, 2.5 i forward) -> (2.5 i, -0.1 i)
    for i, p in enumerate(fut.poses, start=1):
        assert (p.pose.position.x, p.pose.position.y) == pytest.approx((2.5 * i, -0.1 * i))
        assert stamp_ns(p.header) == ts + i * 500_000_000
    veh = by_topic(messages, "/ground_truth/occupancy/vehicles")[0][1]
    ped = by_topic(messages, "/ground_truth/occupancy/pedestrians")[0][1]
    assert veh.frame_times.tolist() == pytest.approx([0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    assert len(veh.frames) == len(ped.frames) == 6
    # UniAD: the leading current frame dropped, so the cell is in the 0.5 s frame
    assert occupied(veh.frames[0]) == [ros_cell(8.25, -1.75)]
    assert np.asarray(veh.frames[0].data)[ros_cell(8.25, -1.75)] == 100
    # ST-P3 (stored front to back) minus the vehicles: the pedestrian only
    assert occupied(ped.frames[0]) == [ros_cell(12.25, 3.25)]
    assert all(not occupied(f) for f in veh.frames[1:] + ped.frames[1:])


def test_our_rust_reader_reads_the_bag(bag):
    bin_dir = Path(os.environ.get("AGENT_DRIVER_BIN_DIR", REPO / "target/rustdds-patched/debug"))
    exe = bin_dir / "agent_driver"
    assert exe.is_file(), f"{exe} missing: launch_scripts/cargo_patched.sh build -p agent_driver_cli"
    res = subprocess.run([str(exe), "info", str(bag)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    for topic, typ in cr.TOPICS:
        assert topic in res.stdout, res.stdout
    assert re.search(r"Messages:\s+55\n", res.stdout), res.stdout  # 11 topics x 5 keyframes


def test_scene_lists_in_split_json_are_used(reference_data, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / "val").symlink_to(reference_data / "val")
    json.dump({"val": {"scene-0001": ["tok_a0", "tok_a1"], "scene-0002": ["tok_a2", "tok_b0"]}},
              (data / "split.json").open("w"))
    out = tmp_path / "bag"
    notes = []
    stats = cr.convert(data, out, "val", log=notes.append)
    assert (stats.frames, stats.scenes, stats.gt_occupancy_missing) == (4, 2, 4)
    assert any("gt_traj.pkl not found" in n for n in notes)
    from rosbags.rosbag2 import Reader

    builder = cr.Builder(REPO / "msgs")
    with Reader(out) as reader:
        conns = [c for c in reader.connections if c.topic == "/agent_driver/scene"]
        scenes = [builder.ts.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    assert [(s.scene_token, s.frame_index) for s in scenes] == [
        ("scene-0001", 0), ("scene-0001", 1), ("scene-0002", 0), ("scene-0002", 1)]


def test_bad_input_gives_clear_errors(reference_data, tmp_path):
    with pytest.raises(cr.ConvertError, match="no split 'test'"):
        cr.convert(reference_data, tmp_path / "b1", "test")
    data = tmp_path / "broken"
    (data / "val").mkdir(parents=True)
    json.dump({"val": ["t0"]}, (data / "split.json").open("w"))
    pickle.dump({"ego_states": np.zeros(9)}, (data / "val" / "t0.pkl").open("wb"))
    with pytest.raises(cr.ConvertError, match="frame t0: key 'ego_fut_traj' missing|frame t0: key 'goal' missing"):
        cr.convert(data, tmp_path / "b2", "val")
    (data / "val" / "t0.pkl").write_bytes(b"not a pickle")
    with pytest.raises(cr.ConvertError, match="t0.pkl: cannot be read"):
        cr.convert(data, tmp_path / "b3", "val")
    # the command line says so too, with exit code 1 and no traceback
    res = subprocess.run([sys.executable, str(REPO / "nodes/reference_converter/convert_reference.py"),
                          str(data), str(tmp_path / "b4")], capture_output=True, text=True)
    assert res.returncode == 1 and "error:" in res.stderr and "Traceback" not in res.stderr
