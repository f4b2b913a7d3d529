"""The committed validation bags (bags/val, bags/val_extra) read by independent
implementations and compared with what the scenario generator intended, as its manifest
(bags/<bag>.manifest.json) records it.

Oracles: `rosbags` (AnyReader, with our interface types registered from the .msg files in
msgs/, not from the bag) and `mcap` + `mcap-ros2-support` (decoding with the schema text
stored in the file). Every message of every topic is decoded by both, and both must agree.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

REPO = Path(__file__).resolve().parents[2]
# every validation bag the generator writes: the classic families (bags/val) and the
# families added for issue #16 (bags/val_extra); each module fixture runs once per bag
BAGS = ['val', 'val_extra']
# per bag: its families and how many standing objects near the ego it holds at least
EXPECTED = {
    'val': ({'lead_brake', 'cut_in', 'parked', 'crosswalk', 'jaywalk', 'intersection', 'curve'}, 100),
    'val_extra': ({'free_road', 'follow_faster', 'follow_slower', 'stop_and_go', 'lane_change',
                   'naive_collision'}, 40),
}

ORDER = [
    ('/localization/kinematic_state', 'nav_msgs/msg/Odometry'),
    ('/localization/acceleration', 'geometry_msgs/msg/AccelWithCovarianceStamped'),
    ('/planning/mission_goal', 'agent_driver_msgs/msg/MissionGoal'),
    ('/perception/object_recognition/detection/objects', 'autoware_perception_msgs/msg/DetectedObjects'),
    ('/perception/object_recognition/objects', 'autoware_perception_msgs/msg/PredictedObjects'),
    ('/perception/occupancy/forecast', 'agent_driver_msgs/msg/OccupancyForecast'),
    ('/perception/map/bev', 'agent_driver_msgs/msg/BevMap'),
    ('/ground_truth/ego_future', 'nav_msgs/msg/Path'),
    ('/ground_truth/occupancy/vehicles', 'agent_driver_msgs/msg/OccupancyForecast'),
    ('/ground_truth/occupancy/pedestrians', 'agent_driver_msgs/msg/OccupancyForecast'),
    ('/agent_driver/scene', 'agent_driver_msgs/msg/SceneFrame'),
]
LABELS = {'car': 1, 'truck': 2, 'bus': 3, 'bicycle': 6, 'pedestrian': 7}


def typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for pkg in ('msgs/agent_driver_msgs/msg', 'msgs/vendor/autoware_perception_msgs/msg'):
        name = Path(pkg).parent.name
        for f in sorted((REPO / pkg).glob('*.msg')):
            types.update(get_types_from_msg(f.read_text(), f'{name}/msg/{f.stem}'))
    store.register(types)
    return store


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def yaw_of(q) -> float:
    return 2.0 * math.atan2(q.z, q.w)


@pytest.fixture(scope='module', params=BAGS)
def bag(request) -> Path:
    return REPO / 'bags' / request.param


@pytest.fixture(scope='module')
def manifest(bag) -> list[dict]:
    return json.loads((bag.parent / f'{bag.name}.manifest.json').read_text())['frames']


@pytest.fixture(scope='module')
def rosbags_frames(bag) -> list[list[tuple[str, int, object]]]:
    """Keyframes as lists of (topic, log_time, message), decoded by rosbags."""
    frames: dict[int, list] = defaultdict(list)
    with AnyReader([bag], default_typestore=typestore()) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == dict(ORDER)
        for conn, log_time, raw in reader.messages():
            frames[log_time].append((conn.topic, log_time, reader.deserialize(raw, conn.msgtype)))
    return [frames[t] for t in sorted(frames)]


GRID_TOPICS = {'/perception/occupancy/forecast', '/perception/map/bev',
               '/ground_truth/occupancy/vehicles', '/ground_truth/occupancy/pedestrians'}
# mcap_ros2 decodes arrays element by element in Python (about 0.8 s per keyframe of
# 25 grids), so the four grid topics are decoded with it on one chosen keyframe per scene;
# every other message of every topic is decoded by it in full, and rosbags decodes all.
MCAP_GRID_FRAME = 7


@pytest.fixture(scope='module')
def mcap_frames(bag, manifest) -> list[list[tuple[str, int, object]]]:
    """Keyframes as lists of (topic, log_time, message or None where not decoded)."""
    chosen = {f['stamp_ns'] for f in manifest if f['frame_index'] == MCAP_GRID_FRAME}
    assert len(chosen) >= 7
    frames: dict[int, list] = defaultdict(list)
    factory = DecoderFactory()
    decoders = {}
    with next(bag.glob('*.mcap')).open('rb') as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert message.data[:4] == b'\x00\x01\x00\x00'
            assert message.log_time == message.publish_time
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            if schema.id not in decoders:
                decoders[schema.id] = factory.decoder_for(channel.message_encoding, schema)
            msg = None
            if channel.topic not in GRID_TOPICS or message.log_time in chosen:
                msg = decoders[schema.id](message.data)
            frames[message.log_time].append((channel.topic, message.log_time, msg))
    return [frames[t] for t in sorted(frames)]


def by_topic(frame):
    return {topic: msg for topic, _, msg in frame}


def test_every_message_decodes_in_contract_order_with_equal_stamps(rosbags_frames, mcap_frames, manifest):
    assert len(rosbags_frames) == len(mcap_frames) == len(manifest) >= 150
    for frames in (rosbags_frames, mcap_frames):
        for frame, truth in zip(frames, manifest):
            assert [t for t, _, _ in frame] == [t for t, _ in ORDER], 'file order within a keyframe'
            for topic, log_time, msg in frame:
                assert log_time == truth['stamp_ns'], topic
                if msg is not None:
                    assert stamp_ns(msg.header.stamp) == log_time, topic


def test_both_readers_agree(rosbags_frames, mcap_frames):
    grids = 0
    for a, b in zip(rosbags_frames, mcap_frames):
        a, b = by_topic(a), by_topic(b)
        p, q = a['/localization/kinematic_state'].pose.pose, b['/localization/kinematic_state'].pose.pose
        assert (p.position.x, p.position.y, p.orientation.z) == (q.position.x, q.position.y, q.orientation.z)
        da = a['/perception/object_recognition/detection/objects'].objects
        db = b['/perception/object_recognition/detection/objects'].objects
        assert [o.kinematics.pose_with_covariance.pose.position.x for o in da] == \
            [o.kinematics.pose_with_covariance.pose.position.x for o in db]
        assert b['/agent_driver/scene'].frame_token == a['/agent_driver/scene'].frame_token
        if b['/perception/map/bev'] is None:
            continue
        grids += 1
        for topic in GRID_TOPICS - {'/perception/map/bev'}:
            assert list(a[topic].frame_times) == list(b[topic].frame_times)
            for ga, gb in zip(a[topic].frames, b[topic].frames, strict=True):
                assert (ga.info.width, ga.info.height) == (gb.info.width, gb.info.height)
                assert np.array_equal(np.asarray(ga.data, dtype=np.int8), np.asarray(gb.data, dtype=np.int8))
        for la, lb in zip(a['/perception/map/bev'].layers, b['/perception/map/bev'].layers, strict=True):
            assert la.name == lb.name
            assert np.array_equal(np.asarray(la.grid.data, dtype=np.int8), np.asarray(lb.grid.data, dtype=np.int8))
    assert grids >= 7


def check_grid(g, stamp):
    assert g.header.frame_id == 'base_link'
    assert stamp_ns(g.header.stamp) == stamp
    assert (g.info.width, g.info.height) == (200, 200)
    assert g.info.resolution == pytest.approx(0.5)
    assert (g.info.origin.position.x, g.info.origin.position.y) == (-50.0, -50.0)
    assert g.info.origin.orientation.w == 1.0
    data = np.asarray(g.data, dtype=np.int8)
    assert data.shape == (40000,)
    assert data.min() >= 0 and data.max() <= 100
    return data.reshape(200, 200)  # [row = y, col = x]


def cell(x, y):
    return int(math.floor((y + 50) / 0.5)), int(math.floor((x + 50) / 0.5))


def test_values_match_the_generator_truth(bag, rosbags_frames, manifest):
    families = set()
    standing = 0
    for frame, truth in zip(rosbags_frames, manifest):
        m = by_topic(frame)
        stamp = truth['stamp_ns']
        families.add(truth['family'])
        # localisation
        odom = m['/localization/kinematic_state']
        assert (odom.header.frame_id, odom.child_frame_id) == ('map', 'base_link')
        ex, ey, eyaw, ev = truth['ego']
        assert odom.pose.pose.position.x == pytest.approx(ex, abs=1e-9)
        assert odom.pose.pose.position.y == pytest.approx(ey, abs=1e-9)
        assert math.sin(yaw_of(odom.pose.pose.orientation) - eyaw) == pytest.approx(0, abs=1e-9)
        assert odom.twist.twist.linear.x == pytest.approx(ev, abs=1e-9)
        assert m['/localization/acceleration'].header.frame_id == 'base_link'
        assert m['/planning/mission_goal'].command == truth['command']
        # ground-truth future
        fut = m['/ground_truth/ego_future']
        assert fut.header.frame_id == 'base_link' and len(fut.poses) == 6
        for j, (pose, (gx, gy)) in enumerate(zip(fut.poses, truth['gt_future'])):
            assert stamp_ns(pose.header.stamp) == stamp + (j + 1) * 500_000_000
            assert (pose.pose.position.x, pose.pose.position.y) == pytest.approx((gx, gy), abs=1e-9)
        # detections: every true detected object has a detection of its class near it
        dets = m['/perception/object_recognition/detection/objects'].objects
        assert m['/perception/object_recognition/detection/objects'].header.frame_id == 'base_link'
        assert len(dets) == truth['n_detected']
        true_detected = [o for o in truth['objects'] if o['detected']]
        assert len(dets) == len(true_detected) + truth['n_false_positive']
        used = set()
        for o in true_detected:
            ox, oy, _ = o['pose']
            best = None
            for k, d in enumerate(dets):
                if k in used or d.classification[0].label != LABELS[o['class']]:
                    continue
                p = d.kinematics.pose_with_covariance.pose.position
                dist = math.hypot(p.x - ox, p.y - oy)
                if best is None or dist < best[0]:
                    best = (dist, k)
            assert best is not None, f'no detection for object {o["id"]}'
            # 5 sigma of a 2-D normal position error
            assert best[0] <= 5 * o['sigma'], (o, best)
            used.add(best[1])
            d = dets[best[1]]
            assert d.shape.dimensions.x == pytest.approx(o['size'][0], rel=0.31)
            assert d.shape.dimensions.y == pytest.approx(o['size'][1], rel=0.31)
            assert 0.0 < d.existence_probability <= 1.0
        # predictions: one per detection, 12 steps of 0.5 s after the current pose
        preds = m['/perception/object_recognition/objects'].objects
        assert len(preds) == len(dets)
        for p in preds:
            assert 1 <= len(p.kinematics.predicted_paths) <= 3
            conf = [path.confidence for path in p.kinematics.predicted_paths]
            assert sum(conf) == pytest.approx(1.0, abs=0.01)
            assert conf == sorted(conf, reverse=True)
            for path in p.kinematics.predicted_paths:
                assert len(path.path) == 13
                assert (path.time_step.sec, path.time_step.nanosec) == (0, 500_000_000)
                p0 = path.path[0].position
                init = p.kinematics.initial_pose_with_covariance.pose.position
                assert (p0.x, p0.y) == pytest.approx((init.x, init.y), abs=1e-6)
        # grids
        fc = m['/perception/occupancy/forecast']
        assert list(fc.frame_times) == [0.0, 0.5, 1.0, 1.5, 2.0]
        for g in fc.frames:
            check_grid(g, stamp)
        bev = m['/perception/map/bev']
        assert [layer.name for layer in bev.layers] == ['drivable', 'lane_divider', 'ped_crossing', 'boundary']
        drivable = check_grid(bev.layers[0].grid, stamp)
        assert drivable[cell(0.0, 0.0)] == 100, 'the ego stands on the drivable area'
        veh = [check_grid(g, stamp) for g in m['/ground_truth/occupancy/vehicles'].frames]
        ped = [check_grid(g, stamp) for g in m['/ground_truth/occupancy/pedestrians'].frames]
        assert list(m['/ground_truth/occupancy/vehicles'].frame_times) == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
        for g in veh + ped:
            assert set(np.unique(g)) <= {0, 100}
        # standing objects are within 1 m of where they stand 0.5 s later, in their layer
        for o in truth['objects']:
            ox, oy, _ = o['pose']
            if o['speed'] > 0.0 or abs(ox) > 48 or abs(oy) > 48:
                continue
            layer = ped[0] if o['class'] == 'pedestrian' else veh[0]
            r, c = cell(ox, oy)
            assert layer[r - 2:r + 3, c - 2:c + 3].max() == 100, (truth['frame_index'], o)
            standing += 1
        scene = m['/agent_driver/scene']
        assert scene.scene_token == truth['scene_token']
        assert scene.frame_index == truth['frame_index']
        assert scene.frame_token == f"{truth['scene_token']}_{truth['frame_index']:03d}"
    want_families, want_standing = EXPECTED[bag.name]
    assert standing > want_standing
    assert families == want_families


def test_moving_objects_appear_in_ground_truth_where_they_go(rosbags_frames, manifest):
    """A moving object's next-step cell is occupied near its position advanced by its speed."""
    checked = 0
    for frame, truth in zip(rosbags_frames, manifest):
        veh = by_topic(frame)['/ground_truth/occupancy/vehicles'].frames[0]
        grid = np.asarray(veh.data, dtype=np.int8).reshape(200, 200)
        for o in truth['objects']:
            ox, oy, oyaw = o['pose']
            if o['class'] == 'pedestrian' or o['speed'] < 3.0:
                continue
            x = ox + math.cos(oyaw) * o['speed'] * 0.5
            y = oy + math.sin(oyaw) * o['speed'] * 0.5
            if abs(x) > 45 or abs(y) > 45:
                continue
            r, c = cell(x, y)
            # within 1 m of the constant-speed guess (the object may brake or turn)
            assert grid[r - 2:r + 3, c - 2:c + 3].max() == 100, (truth['frame_index'], o)
            checked += 1
    assert checked > 200
