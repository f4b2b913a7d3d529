"""The whole planner on an empty straight road, from a bag written by Python `rosbags`.

Issue #16: with the experience memory on, the embedded reasoner used to brake to about
8.9 m/s on every frame of an empty road at 12 m/s (the recalled experience, a braking
scene, was blended into the plan whatever the scene held). Here the scene is written by
an independent writer (rosbags with our .msg files and the vendored Autoware perception
messages registered in its typestore, not our generator): odometry at a constant
12 m/s straight ahead, empty detections and predictions (a perception stack that sees
nothing), the ground-truth future and empty ground-truth occupancy. The planner runs
in-process over every keyframe with the full system, its experience memory built from
`bags/train` (the `family_report` example of agent_driver_replay, which plans every
keyframe as `agent_driver ablate` does and writes each plan). Checked: every keyframe's
plan covers 36 +- 0.5 m in 3 s, ends at 12 +- 0.5 m/s and stays in its lane; with the
experience memory off the kinematics alone drive 36 m.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

REPO = Path(__file__).resolve().parents[2]
OURS = REPO / 'msgs/agent_driver_msgs/msg'
VENDOR = REPO / 'msgs/vendor'
T0 = 1_700_000_000_000_000_000
HALF = 500_000_000
SPEED = 12.0
FRAMES = 10


def typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in ('OccupancyForecast', 'SceneFrame'):
        types.update(get_types_from_msg((OURS / f'{name}.msg').read_text(),
                                        f'agent_driver_msgs/msg/{name}'))
    for pkg in ('unique_identifier_msgs', 'autoware_perception_msgs'):
        for f in sorted((VENDOR / pkg / 'msg').glob('*.msg')):
            types.update(get_types_from_msg(f.read_text(), f'{pkg}/msg/{f.stem}'))
    store.register(types)
    return store


def write_empty_road(path: Path) -> list[int]:
    """One scene of FRAMES keyframes at SPEED m/s along +x of `map`; returns the stamps."""
    store = typestore()
    T = store.types
    Time, Header = T['builtin_interfaces/msg/Time'], T['std_msgs/msg/Header']
    Point, Quat, Pose = (T['geometry_msgs/msg/Point'], T['geometry_msgs/msg/Quaternion'],
                         T['geometry_msgs/msg/Pose'])
    Vector3, Twist = T['geometry_msgs/msg/Vector3'], T['geometry_msgs/msg/Twist']
    PoseCov, TwistCov = (T['geometry_msgs/msg/PoseWithCovariance'],
                         T['geometry_msgs/msg/TwistWithCovariance'])
    Odometry, PathMsg = T['nav_msgs/msg/Odometry'], T['nav_msgs/msg/Path']
    PoseStamped = T['geometry_msgs/msg/PoseStamped']
    Grid, Meta = T['nav_msgs/msg/OccupancyGrid'], T['nav_msgs/msg/MapMetaData']
    Forecast = T['agent_driver_msgs/msg/OccupancyForecast']
    Scene = T['agent_driver_msgs/msg/SceneFrame']
    Detected = T['autoware_perception_msgs/msg/DetectedObjects']
    Predicted = T['autoware_perception_msgs/msg/PredictedObjects']

    def header(t, frame):
        return Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id=frame)

    ident = Quat(x=0.0, y=0.0, z=0.0, w=1.0)

    def empty_grid(t):
        meta = Meta(map_load_time=Time(sec=0, nanosec=0), resolution=0.5, width=200,
                    height=200, origin=Pose(position=Point(x=-50.0, y=-50.0, z=0.0),
                                            orientation=ident))
        return Grid(header=header(t, 'base_link'), info=meta,
                    data=np.zeros(200 * 200, dtype=np.int8))

    stamps = []
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c = {name: w.add_connection(topic, typ.__msgtype__, typestore=store) for name, topic, typ in [
            ('odom', '/localization/kinematic_state', Odometry),
            ('det', '/perception/object_recognition/detection/objects', Detected),
            ('pred', '/perception/object_recognition/objects', Predicted),
            ('future', '/ground_truth/ego_future', PathMsg),
            ('veh', '/ground_truth/occupancy/vehicles', Forecast),
            ('ped', '/ground_truth/occupancy/pedestrians', Forecast),
            ('scene', '/agent_driver/scene', Scene)]}

        def put(conn, t, msg):
            w.write(c[conn], t, bytes(store.serialize_cdr(msg, c[conn].msgtype)))

        for i in range(FRAMES):
            t = T0 + i * HALF
            stamps.append(t)
            put('odom', t, Odometry(
                header=header(t, 'map'), child_frame_id='base_link',
                pose=PoseCov(pose=Pose(position=Point(x=SPEED * 0.5 * i, y=-1.75, z=0.0),
                                       orientation=ident),
                             covariance=np.zeros(36)),
                twist=TwistCov(twist=Twist(linear=Vector3(x=SPEED, y=0.0, z=0.0),
                                           angular=Vector3(x=0.0, y=0.0, z=0.0)),
                               covariance=np.zeros(36))))
            put('det', t, Detected(header=header(t, 'base_link'), objects=[]))
            put('pred', t, Predicted(header=header(t, 'base_link'), objects=[]))
            put('future', t, PathMsg(header=header(t, 'base_link'), poses=[
                PoseStamped(header=header(t + k * HALF, 'base_link'),
                            pose=Pose(position=Point(x=SPEED * 0.5 * k, y=0.0, z=0.0),
                                      orientation=ident))
                for k in range(1, 7)]))
            times = np.array([0.5 * k for k in range(1, 7)], dtype=np.float32)
            for name in ('veh', 'ped'):
                put(name, t, Forecast(header=header(t, 'base_link'), frame_times=times,
                                      frames=[empty_grid(t) for _ in range(6)]))
            put('scene', t, Scene(header=header(t, 'base_link'), scene_token='empty-road',
                                  frame_token=f'empty-road_{i:03d}', frame_index=i))
    return stamps


def family_report() -> Path:
    target = Path(os.environ.get('CARGO_TARGET_DIR') or REPO / 'target/rustdds-patched')
    exe = target / 'debug/examples/family_report'
    if not exe.is_file():
        pytest.fail(f'{exe} is missing: launch_scripts/cargo_patched.sh build '
                    '-p agent_driver_replay --example family_report', pytrace=False)
    return exe


def test_empty_road_at_12_m_s_keeps_its_speed_with_experience_on(tmp_path: Path):
    train = REPO / 'bags/train'
    if not (train / 'metadata.yaml').is_file():
        pytest.skip('bags/train has not been generated')
    bag = tmp_path / 'empty_road'
    stamps = write_empty_road(bag)
    manifest = tmp_path / 'manifest.json'
    gt = [[SPEED * 0.5 * k, 0.0] for k in range(1, 7)]
    manifest.write_text(json.dumps({'frames': [
        {'stamp_ns': t, 'family': 'empty_road', 'frame_index': i, 'gt_future': gt}
        for i, t in enumerate(stamps)]}))
    out = tmp_path / 'report.json'
    proc = subprocess.run([str(family_report()), str(bag), str(manifest), str(out), str(train)],
                          cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(out.read_text())
    assert report['experiences'] > 100, 'the experience memory was not built'
    full = {f['stamp_ns']: f for f in report['full']['frames']}
    without = {f['stamp_ns']: f for f in report['no_experience']['frames']}
    assert sorted(full) == stamps
    for t in stamps:
        w = np.array(full[t]['waypoints'])
        reach = float(np.hypot(*w[5]))
        v3 = float(np.hypot(*(w[5] - w[4]))) / 0.5
        assert abs(reach - 36.0) <= 0.5, f'keyframe {t}: {reach:.2f} m in 3 s, plan {w.tolist()}'
        assert abs(v3 - SPEED) <= 0.5, f'keyframe {t}: {v3:.2f} m/s at 3 s, plan {w.tolist()}'
        assert full[t]['status'] == 'planned' and not full[t]['fallback']
        assert abs(w[5][1]) <= 0.5, f'keyframe {t}: {w[5][1]:.2f} m sideways at 3 s'
        # experience off: the kinematics alone drive exactly 36 m
        wo = np.array(without[t]['waypoints'])
        assert abs(float(np.hypot(*wo[5])) - 36.0) < 0.05
    # the run drives what the ground truth does: L2 at 3 s well under a metre
    assert report['full']['whole_bag']['uniad']['l2'][2] < 0.5
