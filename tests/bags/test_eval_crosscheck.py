"""Independent cross-check of `agent_driver eval` for the constant-velocity baseline.

The metric is recomputed here with numpy, written from the reference definitions
(shared reference facts, section 7: UniAD's `PlanningMetric` as Agent-Driver uses it),
on bags decoded by Python `rosbags`, and compared with `agent_driver eval --baselines
--json`, frame by frame and for the tables. The reference works in x-right / y-forward
metres on 200 x 200 maps; our bags are REP 103 (x forward, y left) with
`data[row * width + col]`, row along y and column along x (docs/bags.md). This file
converts *our grids into the reference's map layouts* (the stored ST-P3 layout with its
double flip, and the UniAD layout) and runs the reference's index arithmetic on those
arrays; the Rust side instead looks reference cells up in our grids, so the two paths
meet only in the numbers.

Bags: one written here with `rosbags` (an independent writer) with speeds up to 25 m/s
(boxes clipped onto the far border), lateral velocities (the lateral truncation differs
between the conventions), obstacles put on and near the planned and ground-truth paths
(counted collisions and excluded steps); and `bags/val` when it is there.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from conftest import agent_driver_binary

REPO = Path(__file__).resolve().parents[2]
OURS = REPO / 'msgs/agent_driver_msgs/msg'
T0 = 1_700_000_000_000_000_000
HALF = 500_000_000

# Reference constants (UniAD planning_metrics / Agent-Driver metric_*.py)
H, W = 4.084, 1.85
BX, DX, N = -49.75, 0.5, 200


def typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in ('OccupancyForecast', 'SceneFrame', 'StageLatency', 'PlanResult'):
        types.update(get_types_from_msg((OURS / f'{name}.msg').read_text(),
                                        f'agent_driver_msgs/msg/{name}'))
    store.register(types)
    return store


# ------------------------------------------------------------------ the reference metric

def ego_box_rc() -> np.ndarray:
    """The box rasterised once: integer (row, col) points strictly inside the corner
    polygon in index space (skimage `polygon`; no corner lies on an integer here)."""
    pts = np.array([[-H / 2 + 0.5, W / 2], [H / 2 + 0.5, W / 2],
                    [H / 2 + 0.5, -W / 2], [-H / 2 + 0.5, -W / 2]])
    pts = (pts - BX) / DX
    rr, cc = np.meshgrid(np.arange(N), np.arange(N), indexing='ij')
    inside = ((rr > pts[:, 0].min()) & (rr < pts[:, 0].max())
              & (cc > pts[:, 1].min()) & (cc < pts[:, 1].max()))
    rc = np.argwhere(inside)
    assert len(rc) == 32
    return rc


RC = ego_box_rc()


def single_coll(traj: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """evaluate_single_coll: traj (6, 2) as the metric receives it (lateral, forward)."""
    t = traj[:, None, ::-1] / DX + RC[None, :, :]
    r = np.clip(t[..., 0].astype(np.int32), 0, N - 1)
    c = np.clip(t[..., 1].astype(np.int32), 0, N - 1)
    return np.array([seg[k, r[k], c[k]].any() for k in range(traj.shape[0])])


def to_reference_xy(base_link: np.ndarray) -> np.ndarray:
    """REP 103 (x fwd, y left) -> the reference's (x right, y forward)."""
    return np.stack([-base_link[:, 1], base_link[:, 0]], axis=1)


def reference_metrics(frames: list[dict], plans: dict[int, np.ndarray]) -> dict:
    """Both conventions over frames; plans are base_link (6, 2) arrays by stamp."""
    out = {'per_frame': {}}
    l2_stp3 = {k: [] for k in (1, 2, 3)}
    l2_uniad = {k: [] for k in (1, 2, 3)}
    counts = {'stp3': np.zeros(6), 'uniad': np.zeros(6)}
    for f in frames:
        pred = to_reference_xy(plans[f['stamp']])
        gt = to_reference_xy(f['future'])
        l2 = np.sqrt(((pred - gt) ** 2).sum(-1))
        for k in (1, 2, 3):
            l2_stp3[k].append(l2[:2 * k].mean())
            l2_uniad[k].append(l2[2 * k - 1])
        # our grid (row = y left, col = x forward) -> map layouts
        veh = f['vehicles'] > 0
        ped = f['pedestrians'] > 0
        # ST-P3: stored with row 0 at the front and columns to the right, then flipped on
        # both axes by the evaluator -> [forward, left]; trajectories get x negated.
        stored_stp3 = np.transpose(veh | ped, (0, 2, 1))[:, ::-1, ::-1]
        seg_stp3 = np.flip(stored_stp3, (-2, -1))
        neg = np.array([-1.0, 1.0])
        s_pred, s_gt = single_coll(pred * neg, seg_stp3), single_coll(gt * neg, seg_stp3)
        # UniAD: [forward, right] as stored; x negated twice -> unchanged
        seg_uniad = np.transpose(veh, (0, 2, 1))[:, :, ::-1]
        u_pred, u_gt = single_coll(pred, seg_uniad), single_coll(gt, seg_uniad)
        counts['stp3'] += s_pred & ~s_gt
        counts['uniad'] += u_pred & ~u_gt
        out['per_frame'][f['stamp']] = dict(
            l2=l2, stp3_plan=s_pred, stp3_gt=s_gt, uniad_plan=u_pred, uniad_gt=u_gt)
    n = len(frames)
    for name, l2d in (('stp3', l2_stp3), ('uniad', l2_uniad)):
        rate = counts[name] / n
        if name == 'stp3':
            col = [rate[:2 * k].mean() * 100 for k in (1, 2, 3)]
        else:
            col = [rate[2 * k - 1] * 100 for k in (1, 2, 3)]
        l2v = [float(np.mean(l2d[k])) for k in (1, 2, 3)]
        out[name] = dict(l2=l2v + [np.mean(l2v)], col=col + [np.mean(col)])
    return out


# ------------------------------------------------------------------ reading the bags

def read_scenario(bag: Path) -> list[dict]:
    by_stamp: dict[int, dict] = {}
    topics = {'/localization/kinematic_state', '/ground_truth/ego_future',
              '/ground_truth/occupancy/vehicles', '/ground_truth/occupancy/pedestrians'}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            st = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            e = by_stamp.setdefault(st, {'stamp': st})
            if conn.topic == '/localization/kinematic_state':
                e['v'] = (msg.twist.twist.linear.x, msg.twist.twist.linear.y)
            elif conn.topic == '/ground_truth/ego_future':
                e['future'] = np.array([[p.pose.position.x, p.pose.position.y]
                                        for p in msg.poses])
            else:
                times = [round(float(t), 3) for t in msg.frame_times]
                grids = []
                for k in range(1, 7):
                    g = msg.frames[times.index(k * 0.5)]
                    i = g.info
                    assert (i.width, i.height, i.resolution) == (200, 200, 0.5)
                    assert (i.origin.position.x, i.origin.position.y) == (-50.0, -50.0)
                    assert i.origin.orientation.w == 1.0
                    grids.append(np.asarray(g.data, dtype=np.int8).reshape(200, 200))
                key = 'vehicles' if conn.topic.endswith('vehicles') else 'pedestrians'
                e[key] = np.stack(grids)
    frames = [e for _, e in sorted(by_stamp.items()) if 'future' in e]
    assert frames and all({'v', 'vehicles', 'pedestrians'} <= e.keys() for e in frames)
    return frames


def cv_plan(v) -> np.ndarray:
    t = 0.5 * np.arange(1, 7)
    return np.stack([v[0] * t, v[1] * t], axis=1)


# ------------------------------------------------------------------ a bag written by rosbags

def write_synthetic(path: Path, seed: int = 3) -> None:
    rng = np.random.default_rng(seed)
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

    def header(t, frame):
        return Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id=frame)

    def grid(t, cells):
        data = np.zeros((200, 200), dtype=np.int8)
        for x, y in cells:
            col, row = int(np.floor((x + 50) / 0.5)), int(np.floor((y + 50) / 0.5))
            if 0 <= col < 200 and 0 <= row < 200:
                data[row, col] = 100
        meta = Meta(map_load_time=Time(sec=0, nanosec=0), resolution=0.5, width=200,
                    height=200, origin=Pose(position=Point(x=-50.0, y=-50.0, z=0.0),
                                            orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)))
        return Grid(header=header(t, 'base_link'), info=meta, data=data.reshape(-1))

    def blob(cx, cy):
        """A car-sized block of cells around (cx, cy)."""
        return [(cx + dx, cy + dy) for dx in np.arange(-2.0, 2.01, 0.5)
                for dy in np.arange(-0.75, 0.76, 0.5)]

    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c = {name: w.add_connection(topic, typ.__msgtype__, typestore=store) for name, topic, typ in [
            ('odom', '/localization/kinematic_state', Odometry),
            ('future', '/ground_truth/ego_future', PathMsg),
            ('veh', '/ground_truth/occupancy/vehicles', Forecast),
            ('ped', '/ground_truth/occupancy/pedestrians', Forecast),
            ('scene', '/agent_driver/scene', Scene)]}

        def put(conn, t, msg):
            w.write(c[conn], t, bytes(store.serialize_cdr(msg, c[conn].msgtype)))

        for s, start in enumerate((0, 40)):
            for i in range(14):
                t = T0 + (start + i) * HALF
                vx = float(rng.uniform(0, 25)) if i % 3 else float(rng.uniform(0, 4))
                vy = float(rng.normal(0, 0.5))
                put('odom', t, Odometry(
                    header=header(t, 'map'), child_frame_id='base_link',
                    pose=PoseCov(pose=Pose(position=Point(x=float(i), y=0.0, z=0.0),
                                           orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)),
                                 covariance=np.zeros(36)),
                    twist=TwistCov(twist=Twist(linear=Vector3(x=vx, y=vy, z=0.0),
                                               angular=Vector3(x=0.0, y=0.0, z=0.0)),
                                   covariance=np.zeros(36))))
                ts = 0.5 * np.arange(1, 7)
                acc, drift = rng.normal(0, 1.5), rng.normal(0, 0.3)
                fut = np.stack([np.maximum(vx * ts + 0.5 * acc * ts ** 2, 0), drift * ts ** 2], 1)
                cv = cv_plan((vx, vy))
                put('future', t, PathMsg(header=header(t, 'base_link'), poses=[
                    PoseStamped(header=header(t + (k + 1) * HALF, 'base_link'),
                                pose=Pose(position=Point(x=float(p[0]), y=float(p[1]), z=0.0),
                                          orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0)))
                    for k, p in enumerate(fut)]))
                veh, ped = [], []
                for k in range(6):
                    cells = []
                    for _ in range(25):
                        cells += blob(rng.uniform(-50, 50), rng.uniform(-50, 50))
                    # near the constant-velocity waypoint (often a hit, near the box edges)
                    if rng.random() < 0.4:
                        cells += blob(cv[k, 0] + rng.normal(0, 2.5), cv[k, 1] + rng.normal(0, 1.5))
                    # under the ground truth (an excluded step)
                    if rng.random() < 0.1:
                        cells += blob(fut[k, 0], fut[k, 1])
                    # on the far border, where clipped boxes land
                    if rng.random() < 0.3:
                        cells += [(49.75, y) for y in np.arange(-2.0, 2.01, 0.5)]
                    veh.append(grid(t, cells))
                    pc = [(rng.uniform(-50, 50), rng.uniform(-50, 50)) for _ in range(40)]
                    if rng.random() < 0.3:
                        pc += [(cv[k, 0] + rng.normal(0, 1.5), cv[k, 1] + rng.normal(0, 1.5))]
                    ped.append(grid(t, pc))
                times = np.array([0.5 * k for k in range(1, 7)], dtype=np.float32)
                put('veh', t, Forecast(header=header(t, 'base_link'), frame_times=times, frames=veh))
                put('ped', t, Forecast(header=header(t, 'base_link'), frame_times=times, frames=ped))
                put('scene', t, Scene(header=header(t, 'base_link'), scene_token=f'syn-{s}',
                                      frame_token=f'syn-{s}-{i}', frame_index=i))


# ------------------------------------------------------------------ the comparison

def run_eval(bag: Path, out: Path) -> dict:
    proc = subprocess.run([str(agent_driver_binary()), 'eval', '--scenario', str(bag),
                           '--baselines', '--json', str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert 'constant_velocity' in proc.stdout
    return json.loads(out.read_text())


def check(bag: Path, tmp_path: Path) -> dict:
    frames = read_scenario(bag)
    ours = run_eval(bag, tmp_path / 'report.json')
    assert ours['frames'] == len(frames)
    runs = {r['name']: r for r in ours['runs']}
    ref = reference_metrics(frames, {f['stamp']: cv_plan(f['v']) for f in frames})
    cv = runs['constant_velocity']
    assert [f['stamp_ns'] for f in cv['frames']] == [f['stamp'] for f in frames]
    for f in cv['frames']:
        r = ref['per_frame'][f['stamp_ns']]
        np.testing.assert_allclose(f['l2'], r['l2'], rtol=0, atol=1e-9)
        assert f['stp3']['plan'] == r['stp3_plan'].tolist(), f['stamp_ns']
        assert f['stp3']['ground_truth'] == r['stp3_gt'].tolist(), f['stamp_ns']
        assert f['uniad']['plan'] == r['uniad_plan'].tolist(), f['stamp_ns']
        assert f['uniad']['ground_truth'] == r['uniad_gt'].tolist(), f['stamp_ns']
    for conv in ('stp3', 'uniad'):
        np.testing.assert_allclose(cv['metrics'][conv]['l2'], ref[conv]['l2'], atol=1e-9)
        np.testing.assert_allclose(cv['metrics'][conv]['collision_percent'], ref[conv]['col'],
                                   atol=1e-9)
    # the expert's own ground truth: 0 L2 and 0 collisions in both conventions
    for conv in ('stp3', 'uniad'):
        assert runs['expert']['metrics'][conv]['l2'] == [0.0] * 4
        assert runs['expert']['metrics'][conv]['collision_percent'] == [0.0] * 4
    return ref


def test_constant_velocity_matches_numpy_on_a_rosbags_written_bag(tmp_path: Path):
    bag = tmp_path / 'synthetic'
    write_synthetic(bag)
    ref = check(bag, tmp_path)
    # the synthetic bag must exercise what it is for, or the comparison proves little
    per = ref['per_frame'].values()
    assert sum(p['stp3_plan'].sum() for p in per) >= 10
    assert sum((p['uniad_plan'] & p['uniad_gt']).sum() for p in per) >= 1, 'no excluded step'
    assert any((p['stp3_plan'] != p['uniad_plan']).any() for p in per), \
        'the conventions never differ'
    assert ref['stp3']['col'][3] > 0 and ref['uniad']['col'][3] > 0


@pytest.mark.parametrize('name', ['val', 'val_extra'])
def test_constant_velocity_matches_numpy_on_bags_val(tmp_path: Path, name: str):
    bag = REPO / 'bags' / name
    if not (bag / 'metadata.yaml').is_file():
        pytest.skip(f'bags/{name} has not been generated')
    check(bag, tmp_path)


def write_plan_bag(path: Path, plans: dict[int, np.ndarray]) -> None:
    """PlanResults written by rosbags: `waypoints` in base_link, stamp = keyframe stamp."""
    store = typestore()
    T = store.types
    Time, Header = T['builtin_interfaces/msg/Time'], T['std_msgs/msg/Header']
    Point, PlanResult = T['geometry_msgs/msg/Point'], T['agent_driver_msgs/msg/PlanResult']
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/agent_driver/plan', PlanResult.__msgtype__, typestore=store)
        for t, wp in sorted(plans.items()):
            pts = [Point(x=float(p[0]), y=float(p[1]), z=0.0) for p in wp]
            msg = PlanResult(
                header=Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), frame_id='base_link'),
                waypoints=pts, text_frame_waypoints=[], waypoints_before_reflection=pts,
                driving_plan='move_forward with a constant speed', source='llm', reason='',
                collision_before_reflection=False, collision_after_reflection=False,
                latencies=[], llm_calls=1, prompt_tokens=0, completion_tokens=0,
                invalid_outputs=0, safety_candidate='proposal', safety_outcome=0)
            w.write(conn, t, bytes(store.serialize_cdr(msg, conn.msgtype)))


def test_a_planner_run_from_a_rosbags_plan_bag(tmp_path: Path):
    """A planner row (plans = GT plus noise, one keyframe left out) against numpy, and the
    missing-plan rule through the command's exit status."""
    bag = tmp_path / 'synthetic'
    write_synthetic(bag, seed=5)
    frames = read_scenario(bag)
    rng = np.random.default_rng(11)
    plans = {f['stamp']: f['future'] + rng.normal(0, 1.0, (6, 2)) for f in frames}
    left_out = frames[4]['stamp']
    del plans[left_out]
    plan_bag = tmp_path / 'plans'
    write_plan_bag(plan_bag, plans)
    exe = str(agent_driver_binary())
    cmd = [exe, 'eval', '--scenario', str(bag), f'agent={plan_bag}']
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1
    assert '1 of 28 keyframes have no usable plan' in proc.stderr
    out = tmp_path / 'r.json'
    proc = subprocess.run(cmd + ['--allow-missing', '--json', str(out)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    run = json.loads(out.read_text())['runs'][0]
    assert run['name'] == 'agent' and run['kind'] == 'planner'
    assert run['metrics']['missing'] == 1
    status = {f['stamp_ns']: f['status'] for f in run['frames']}
    assert status[left_out] == 'missing'
    assert sum(s == 'planned' for s in status.values()) == 27
    # numpy: the left-out keyframe is scored as constant velocity
    plans[left_out] = cv_plan(frames[4]['v'])
    ref = reference_metrics(frames, plans)
    for conv in ('stp3', 'uniad'):
        np.testing.assert_allclose(run['metrics'][conv]['l2'], ref[conv]['l2'], atol=1e-9)
        np.testing.assert_allclose(run['metrics'][conv]['collision_percent'], ref[conv]['col'],
                                   atol=1e-9)
    for f in run['frames']:
        r = ref['per_frame'][f['stamp_ns']]
        assert f['stp3']['plan'] == r['stp3_plan'].tolist()
        assert f['uniad']['plan'] == r['uniad_plan'].tolist()
