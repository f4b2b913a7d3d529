#!/usr/bin/env python3
"""Convert the reference Agent-Driver data (per-frame pickles) into scenario bags.

The input is the reference project's `data/` folder:

    data/split.json                 {"train": [token...], "val": [...], "val_all": [...]}
    data/{train,val}/<token>.pkl    one dict per keyframe (ego_states, ego_hist_traj,
                                    ego_fut_traj, goal, objects, occupancy, map, ...)
    data/metrics/gt_traj.pkl        token -> (1,6|7,2) ground-truth future
    data/metrics/stp3_gt_seg.pkl    token -> (1,T,200,200) ST-P3 GT occupancy
    data/metrics/uniad_gt_seg.pkl   token -> (1,T,200,200) UniAD GT occupancy (vehicles)

The output is one rosbag2 bag (metadata.yaml version 8 + MCAP, zstd chunks, CDR) that
follows docs/bags.md: the same topics, messages, frames and grid layout as the scenario
generator's bags, so the player, the graph and `agent_driver eval` take it unchanged.

Frames: the reference uses x = right, y = forward (nuScenes LIDAR_TOP); our messages use
REP 103 base_link (x forward, y left), so a reference point (x, y) is (y, -x) here.
Grids: the reference indexes [row = y forward, col = x right]; ours (nav_msgs) index
[row = y left, col = x forward], so ours[r, c] = ref[c, W-1-r].

Run `convert_reference.py --help` for the options; docs/converter.md has the walk-through.
Pickles can run code when loaded: convert only data you trust (the reference release).
"""

from __future__ import annotations

import argparse
import json
import math
import pickle
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

REPO = Path(__file__).resolve().parents[2]
DEFAULT_MSGS = REPO / "msgs"

DT = 0.5  # keyframe period and trajectory step of the reference data (s)
CELL = 0.5  # grid cell size of the reference data (m)
SCENE_GAP_S = 10.0  # bag-time gap between scenes (docs/bags.md: at least 5 s)
# A new scene starts where the previous keyframe's 0.5 s future displacement and this
# keyframe's last 0.5 s history displacement differ by more than this (m).
CONTINUITY_TOL_M = 1.0

# goal one-hot order in the reference: [right, left, forward]
GOAL_RIGHT, GOAL_LEFT, GOAL_FORWARD = 0, 1, 2
# agent_driver_msgs/MissionGoal constants
CMD_FORWARD, CMD_LEFT, CMD_RIGHT = 0, 1, 2

# nuScenes detection class names -> autoware_perception_msgs/ObjectClassification labels
LABELS = {
    "car": 1, "truck": 2, "construction_vehicle": 2, "bus": 3, "trailer": 4,
    "motorcycle": 5, "bicycle": 6, "pedestrian": 7,
}
UNKNOWN_LABEL = 0

# Topic order inside a keyframe (docs/bags.md), with message types.
TOPICS = [
    ("/localization/kinematic_state", "nav_msgs/msg/Odometry"),
    ("/localization/acceleration", "geometry_msgs/msg/AccelWithCovarianceStamped"),
    ("/planning/mission_goal", "agent_driver_msgs/msg/MissionGoal"),
    ("/perception/object_recognition/detection/objects", "autoware_perception_msgs/msg/DetectedObjects"),
    ("/perception/object_recognition/objects", "autoware_perception_msgs/msg/PredictedObjects"),
    ("/perception/occupancy/forecast", "agent_driver_msgs/msg/OccupancyForecast"),
    ("/perception/map/bev", "agent_driver_msgs/msg/BevMap"),
    ("/ground_truth/ego_future", "nav_msgs/msg/Path"),
    ("/ground_truth/occupancy/vehicles", "agent_driver_msgs/msg/OccupancyForecast"),
    ("/ground_truth/occupancy/pedestrians", "agent_driver_msgs/msg/OccupancyForecast"),
    ("/agent_driver/scene", "agent_driver_msgs/msg/SceneFrame"),
]
MAP_LAYERS = ["drivable", "lane_divider", "ped_crossing", "boundary"]


class ConvertError(Exception):
    """Input that cannot be converted; the message names the file, token and key."""


# ---------------------------------------------------------------- frames and grids

def to_base_link(p: Iterable[float]) -> tuple[float, float]:
    """A reference point (x right, y forward) in base_link (x forward, y left)."""
    x, y = (float(v) for v in list(p)[:2])
    return (y, -x)


def heading_from_bbox_yaw(yaw: float, convention: str) -> float:
    """The base_link heading (counter-clockwise from x forward) of a reference box yaw.

    `mmdet3d`: the boxes come from UniAD (mmdet3d 0.17, LiDAR boxes), whose yaw relates to
    the nuScenes heading h (CCW from lidar x = right) by yaw = -h - pi/2; h is then
    rotated into base_link (h - pi/2), giving -yaw - pi.
    `heading`: bbox[6] already is a CCW heading from the reference x axis (right).
    """
    if convention == "mmdet3d":
        h = -yaw - math.pi
    elif convention == "heading":
        h = yaw - math.pi / 2
    else:
        raise ValueError(convention)
    return math.atan2(math.sin(h), math.cos(h))


def grid_to_ros(ref: np.ndarray) -> np.ndarray:
    """A reference grid [row = forward, col = right] as a nav_msgs grid [row = left, col = forward]."""
    return np.ascontiguousarray(np.asarray(ref)[:, ::-1].T)


def percent(values: np.ndarray) -> np.ndarray:
    """Probabilities 0..1 as int8 percent 0..100 (non-finite -> -1, unknown)."""
    v = np.asarray(values, dtype=np.float64)
    out = np.clip(np.rint(v * 100.0), 0, 100)
    out = np.where(np.isfinite(v), out, -1)
    return out.astype(np.int8)


def binary_percent(values: np.ndarray) -> np.ndarray:
    """A 0/1 (or bool) mask as 0/100."""
    return np.where(np.asarray(values) > 0, 100, 0).astype(np.int8)


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def path_headings(points: list[tuple[float, float]], start: tuple[float, float], first: float) -> list[float]:
    """Heading at each point: direction from the previous point (from `start` for the
    first); a point that does not move keeps the previous heading."""
    out, prev, h = [], start, first
    for p in points:
        dx, dy = p[0] - prev[0], p[1] - prev[1]
        if math.hypot(dx, dy) > 1e-3:
            h = math.atan2(dy, dx)
        out.append(h)
        prev = p
    return out


# ---------------------------------------------------------------- message building

class Builder:
    """Builds rosbags message objects by type name, defaults for every unset field."""

    def __init__(self, msgs_dir: Path):
        from rosbags.typesys import Stores, get_typestore
        from rosbags.typesys.msg import get_types_from_msg

        self.ts = get_typestore(Stores.ROS2_JAZZY)
        types: dict[str, Any] = {}
        dirs = [msgs_dir / "agent_driver_msgs" / "msg",
                msgs_dir / "vendor" / "autoware_perception_msgs" / "msg",
                msgs_dir / "vendor" / "autoware_planning_msgs" / "msg"]
        for d in dirs:
            if not d.is_dir():
                raise ConvertError(f"message definitions not found: {d} (give --msgs)")
            for f in sorted(d.glob("*.msg")):
                types.update(get_types_from_msg(f.read_text(), f"{d.parent.name}/msg/{f.stem}"))
        self.ts.register(types)

    def _default_field(self, nodetype: int, detail: Any) -> Any:
        from rosbags.typesys.base import Nodetype

        if nodetype == Nodetype.BASE:
            t = detail[0]
            return "" if t == "string" else False if t == "bool" else 0.0 if t.startswith("float") else 0
        if nodetype == Nodetype.NAME:
            return self.default(detail)
        sub, length = detail
        if sub[0] == Nodetype.BASE and sub[1][0] != "string":
            dtype = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8}.get(sub[1][0], sub[1][0])
            return np.zeros(length if nodetype == Nodetype.ARRAY else 0, dtype=dtype)
        if nodetype == Nodetype.ARRAY:
            return [self._default_field(*sub) for _ in range(length)]
        return []

    def default(self, name: str) -> Any:
        _, fields = self.ts.fielddefs[name]
        return self.ts.types[name](**{f: self._default_field(nt, d) for f, (nt, d) in fields})

    def make(self, typename: str, /, **values: Any) -> Any:
        msg = self.default(typename)
        for k, v in values.items():
            if not hasattr(msg, k):
                raise AttributeError(f"{typename} has no field {k}")
            setattr(msg, k, v)
        return msg

    def serialize(self, msg: Any, name: str) -> bytes:
        return bytes(self.ts.serialize_cdr(msg, name))

    # small helpers for the common types
    def time(self, ns: int) -> Any:
        return self.make("builtin_interfaces/msg/Time", sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))

    def header(self, ns: int, frame: str) -> Any:
        return self.make("std_msgs/msg/Header", stamp=self.time(ns), frame_id=frame)

    def pose(self, x: float, y: float, z: float, yaw: float) -> Any:
        qx, qy, qz, qw = yaw_quaternion(yaw)
        return self.make("geometry_msgs/msg/Pose",
                         position=self.make("geometry_msgs/msg/Point", x=x, y=y, z=z),
                         orientation=self.make("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw))

    def vec3(self, x: float, y: float, z: float = 0.0) -> Any:
        return self.make("geometry_msgs/msg/Vector3", x=x, y=y, z=z)

    def grid(self, ns: int, data: np.ndarray, cell: float) -> Any:
        """A nav_msgs/OccupancyGrid in base_link centred on the ego, from an int8 grid
        already in ROS layout [row = y, col = x]."""
        rows, cols = data.shape
        info = self.make("nav_msgs/msg/MapMetaData", map_load_time=self.time(ns), resolution=cell,
                         width=cols, height=rows,
                         origin=self.pose(-cols * cell / 2.0, -rows * cell / 2.0, 0.0, 0.0))
        return self.make("nav_msgs/msg/OccupancyGrid", header=self.header(ns, "base_link"), info=info,
                         data=np.ascontiguousarray(data, dtype=np.int8).reshape(-1))


# ---------------------------------------------------------------- reading the reference

def need(frame: dict, key: str, token: str) -> Any:
    if key not in frame:
        raise ConvertError(f"frame {token}: key {key!r} missing")
    return frame[key]


def as_array(value: Any, shape_tail: tuple[int, ...], what: str, token: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ConvertError(f"frame {token}: {what} is not numeric ({e})") from None
    if a.ndim != len(shape_tail) or any(t is not None and a.shape[i] != t for i, t in enumerate(shape_tail)):
        raise ConvertError(f"frame {token}: {what} has shape {a.shape}, expected {shape_tail}")
    return a


def load_pickle(path: Path) -> Any:
    try:
        with path.open("rb") as f:
            return pickle.load(f)
    except FileNotFoundError:
        raise ConvertError(f"{path}: not found") from None
    except Exception as e:  # a damaged pickle raises almost anything
        raise ConvertError(f"{path}: cannot be read ({type(e).__name__}: {e})") from None


@dataclass
class Scene:
    token: str
    frames: list[tuple[str, dict]] = field(default_factory=list)


def continuous(prev: dict, cur: dict) -> bool:
    """Whether `cur` follows `prev` by one keyframe in the same scene: the distance `prev`
    will travel in 0.5 s equals the one `cur` travelled in its last 0.5 s (both are
    rotation-free, so no heading is needed)."""
    fut = np.asarray(prev.get("ego_fut_traj", np.zeros((7, 2))), dtype=np.float64).reshape(-1, 2)
    hist = np.asarray(cur.get("ego_hist_traj", np.zeros((5, 2))), dtype=np.float64).reshape(-1, 2)
    if fut.shape[0] < 2 or hist.shape[0] < 2:
        return False
    step_ahead = np.linalg.norm(fut[1] - fut[0])
    step_behind = np.linalg.norm(hist[-1] - hist[-2])
    return abs(step_ahead - step_behind) <= CONTINUITY_TOL_M


def group_scenes(tokens: list[str], frames: dict[str, dict], split_scenes: dict[str, list[str]] | None) -> list[Scene]:
    """Scenes from, in this order: split.json's scene lists, a `scene_token` key in the
    pickles, else runs of consecutive tokens that continue each other."""
    if split_scenes:
        return [Scene(s, [(t, frames[t]) for t in toks if t in frames]) for s, toks in split_scenes.items()]
    scenes: list[Scene] = []
    for t in tokens:
        f = frames[t]
        key = f.get("scene_token")
        if scenes:
            last = scenes[-1]
            same = (key == last.token) if key is not None else continuous(last.frames[-1][1], f)
            if same:
                last.frames.append((t, f))
                continue
        scenes.append(Scene(str(key) if key is not None else f"ref-{t}", [(t, f)]))
    return [s for s in scenes if s.frames]


# ---------------------------------------------------------------- conversion

@dataclass
class Options:
    yaw_convention: str = "mmdet3d"
    cell: float = CELL
    start_ns: int = 1_600_000_000 * 1_000_000_000
    scene_gap_s: float = SCENE_GAP_S


@dataclass
class Stats:
    frames: int = 0
    scenes: int = 0
    objects: int = 0
    dropped_objects: int = 0
    gt_occupancy_missing: int = 0


class Converter:
    def __init__(self, builder: Builder, metrics: dict[str, dict], opts: Options):
        self.b = builder
        self.metrics = metrics
        self.opts = opts
        self.stats = Stats()

    # one keyframe -> [(topic, type, message)] in the contract's order
    def keyframe(self, scene: str, index: int, token: str, frame: dict, ns: int,
                 map_pose: tuple[float, float, float]) -> list[tuple[str, str, Any]]:
        b, out = self.b, []
        ego = as_array(need(frame, "ego_states", token), (9,), "ego_states", token)
        mx, my, myaw = map_pose
        # odometry: pose in map (integrated along the scene), twist in base_link
        vx_right, vy_fwd = ego[0], ego[1]
        twist = b.make("geometry_msgs/msg/Twist", linear=b.vec3(vy_fwd, -vx_right), angular=b.vec3(0.0, 0.0, ego[4]))
        odom = b.make("nav_msgs/msg/Odometry", header=b.header(ns, "map"), child_frame_id="base_link",
                      pose=b.make("geometry_msgs/msg/PoseWithCovariance", pose=b.pose(mx, my, 0.0, myaw)),
                      twist=b.make("geometry_msgs/msg/TwistWithCovariance", twist=twist))
        out.append(odom)
        # acceleration: the CAN bus values, in the vehicle frame (x forward, y left)
        accel = b.make("geometry_msgs/msg/AccelWithCovarianceStamped", header=b.header(ns, "base_link"),
                       accel=b.make("geometry_msgs/msg/AccelWithCovariance",
                                    accel=b.make("geometry_msgs/msg/Accel", linear=b.vec3(ego[2], ego[3]))))
        out.append(accel)
        goal = as_array(need(frame, "goal", token), (3,), "goal", token)
        command = CMD_FORWARD
        for i, cmd in ((GOAL_RIGHT, CMD_RIGHT), (GOAL_LEFT, CMD_LEFT), (GOAL_FORWARD, CMD_FORWARD)):
            if goal[i] > 0:
                command = cmd
                break
        out.append(b.make("agent_driver_msgs/msg/MissionGoal", header=b.header(ns, "base_link"), command=command))
        det, pred = self.objects(need(frame, "objects", token), token, ns)
        out += [det, pred]
        out.append(self.forecast(need(frame, "occupancy", token), token, ns))
        out.append(self.bev_map(need(frame, "map", token), token, ns))
        out.append(self.ego_future(token, frame, ns))
        veh, ped = self.gt_occupancy(token, ns)
        out += [veh, ped]
        out.append(b.make("agent_driver_msgs/msg/SceneFrame", header=b.header(ns, "base_link"),
                          scene_token=scene, frame_token=token, frame_index=index))
        return [(topic, typ, msg) for (topic, typ), msg in zip(TOPICS, out)]

    def objects(self, objects: Any, token: str, ns: int) -> tuple[Any, Any]:
        b = self.b
        detected, predicted = [], []
        for n, o in enumerate(objects or []):
            try:
                bbox = np.asarray(o["bbox"], dtype=np.float64).reshape(-1)
                traj = np.asarray(o.get("traj", np.zeros((0, 2))), dtype=np.float64).reshape(-1, 2)
                name = str(o.get("name", ""))
                oid = int(o.get("id", n))
            except (KeyError, TypeError, ValueError):
                self.stats.dropped_objects += 1
                continue
            if bbox.size < 7 or not np.all(np.isfinite(bbox[:7])) or not np.all(np.isfinite(traj)):
                self.stats.dropped_objects += 1
                continue
            self.stats.objects += 1
            x, y = to_base_link(bbox[:2])
            width, length, height = bbox[3], bbox[4], bbox[5]
            z = bbox[2] + height / 2.0  # the reference's z is the box bottom
            yaw = heading_from_bbox_yaw(bbox[6], self.opts.yaw_convention)
            classification = [b.make("autoware_perception_msgs/msg/ObjectClassification",
                                     label=LABELS.get(name, UNKNOWN_LABEL), probability=1.0)]
            shape = b.make("autoware_perception_msgs/msg/Shape", type=0, dimensions=b.vec3(length, width, height))
            pose = b.pose(x, y, z, yaw)
            kin = b.make("autoware_perception_msgs/msg/DetectedObjectKinematics",
                         pose_with_covariance=b.make("geometry_msgs/msg/PoseWithCovariance", pose=pose),
                         orientation_availability=2)
            detected.append(b.make("autoware_perception_msgs/msg/DetectedObject", existence_probability=1.0,
                                   classification=classification, kinematics=kin, shape=shape))
            # predicted path: pose 0 = now, then the reference's absolute future centres
            pts = [(x, y)] + [to_base_link(p) for p in traj]
            heads = path_headings(pts[1:], pts[0], yaw)
            path = [b.pose(x, y, z, yaw)] + [b.pose(px, py, z, h) for (px, py), h in zip(pts[1:], heads)]
            paths = [b.make("autoware_perception_msgs/msg/PredictedPath", path=path,
                            time_step=b.make("builtin_interfaces/msg/Duration", sec=0, nanosec=500_000_000),
                            confidence=1.0)] if len(traj) else []
            uuid = np.zeros(16, dtype=np.uint8)
            uuid[:8] = np.frombuffer(np.int64(oid).tobytes(), dtype=np.uint8)
            pkin = b.make("autoware_perception_msgs/msg/PredictedObjectKinematics",
                          initial_pose_with_covariance=b.make("geometry_msgs/msg/PoseWithCovariance", pose=pose),
                          predicted_paths=paths)
            predicted.append(b.make("autoware_perception_msgs/msg/PredictedObject",
                                    object_id=b.make("unique_identifier_msgs/msg/UUID", uuid=uuid),
                                    existence_probability=1.0, classification=classification,
                                    kinematics=pkin, shape=shape))
        det = b.make("autoware_perception_msgs/msg/DetectedObjects", header=b.header(ns, "base_link"), objects=detected)
        pred = b.make("autoware_perception_msgs/msg/PredictedObjects", header=b.header(ns, "base_link"), objects=predicted)
        return det, pred

    def forecast_msg(self, ns: int, frames: list[np.ndarray], times: list[float]) -> Any:
        b = self.b
        return b.make("agent_driver_msgs/msg/OccupancyForecast", header=b.header(ns, "base_link"),
                      frame_times=np.asarray(times, dtype=np.float32),
                      frames=[b.grid(ns, f, self.opts.cell) for f in frames])

    def forecast(self, occ: Any, token: str, ns: int) -> Any:
        a = as_array(occ, (None, None, None), "occupancy", token)
        return self.forecast_msg(ns, [percent(grid_to_ros(g)) for g in a], [DT * i for i in range(a.shape[0])])

    def bev_map(self, m: Any, token: str, ns: int) -> Any:
        b = self.b
        if not isinstance(m, dict):
            raise ConvertError(f"frame {token}: map is not a dict")
        drivable = as_array(need(m, "drivable", token), (None, None), "map.drivable", token)
        lane = as_array(need(m, "lane", token), (3, None, None), "map.lane", token)
        grids = [drivable, lane[0], lane[1], lane[2]]
        layers = [b.make("agent_driver_msgs/msg/MapLayer", name=n, grid=b.grid(ns, binary_percent(grid_to_ros(g)), self.opts.cell))
                  for n, g in zip(MAP_LAYERS, grids)]
        return b.make("agent_driver_msgs/msg/BevMap", header=b.header(ns, "base_link"), layers=layers)

    def ego_future(self, token: str, frame: dict, ns: int) -> Any:
        b = self.b
        gt = self.metrics.get("gt_traj", {}).get(token)
        src = gt if gt is not None else need(frame, "ego_fut_traj", token)
        pts = np.asarray(src, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] % 2 == 1:  # a leading current position (0, 0)
            pts = pts[1:]
        if pts.shape[0] < 6:
            raise ConvertError(f"frame {token}: ground-truth future has {pts.shape[0]} steps, need 6")
        bl = [to_base_link(p) for p in pts[:6]]
        heads = path_headings(bl, (0.0, 0.0), 0.0)
        poses = [b.make("geometry_msgs/msg/PoseStamped", header=b.header(ns + int(round((i + 1) * DT * 1e9)), "base_link"),
                        pose=b.pose(x, y, 0.0, h)) for i, ((x, y), h) in enumerate(zip(bl, heads))]
        return b.make("nav_msgs/msg/Path", header=b.header(ns, "base_link"), poses=poses)

    def gt_occupancy(self, token: str, ns: int) -> tuple[Any, Any]:
        """Vehicles = UniAD GT; pedestrians = ST-P3 GT cells that are not vehicles (ST-P3
        counts both, UniAD vehicles only). 6 frames at 0.5 ... 3.0 s; absent tokens give
        empty forecasts (no frames)."""
        times = [DT * (i + 1) for i in range(6)]
        uniad = self.metrics.get("uniad_gt_seg", {}).get(token)
        stp3 = self.metrics.get("stp3_gt_seg", {}).get(token)
        if uniad is None or stp3 is None:
            self.stats.gt_occupancy_missing += 1
            return self.forecast_msg(ns, [], []), self.forecast_msg(ns, [], [])

        def frames(seg: Any, what: str) -> np.ndarray:
            a = np.asarray(seg)
            a = a.reshape((-1,) + a.shape[-2:])
            if a.shape[0] % 2 == 1:
                a = a[1:]
            if a.shape[0] < 6:
                raise ConvertError(f"{what} of {token} has {a.shape[0]} future frames, need 6")
            return a[:6] > 0

        veh = frames(uniad, "uniad_gt_seg")
        # stored ST-P3 maps run front-to-back along rows (the metric flips them on load)
        allg = frames(stp3, "stp3_gt_seg")[:, ::-1, :]
        ped = allg & ~veh
        return (self.forecast_msg(ns, [binary_percent(grid_to_ros(g)) for g in veh], times),
                self.forecast_msg(ns, [binary_percent(grid_to_ros(g)) for g in ped], times))


def next_pose(pose: tuple[float, float, float], prev: dict, cur: dict) -> tuple[float, float, float]:
    """The map pose of `cur` from that of `prev`: `prev`'s 0.5 s future gives the
    displacement; the heading change makes `cur`'s last history point agree with it
    (yaw rate x 0.5 s when the ego barely moves)."""
    x, y, yaw = pose
    fut = np.asarray(prev["ego_fut_traj"], dtype=np.float64).reshape(-1, 2)
    d = np.array(to_base_link(fut[1] - fut[0]))
    hist = np.asarray(cur["ego_hist_traj"], dtype=np.float64).reshape(-1, 2)
    e = np.array(to_base_link(hist[-2] - hist[-1]))  # where prev is, seen from cur
    if np.linalg.norm(d) > 0.2 and np.linalg.norm(e) > 0.2:
        dyaw = math.atan2(-d[1], -d[0]) - math.atan2(e[1], e[0])
    else:
        dyaw = float(np.asarray(prev["ego_states"]).reshape(-1)[4]) * DT
    c, s = math.cos(yaw), math.sin(yaw)
    nyaw = yaw + dyaw
    return (x + c * d[0] - s * d[1], y + s * d[0] + c * d[1], math.atan2(math.sin(nyaw), math.cos(nyaw)))


def convert(data: Path, out: Path, split: str = "val", limit: int | None = None,
            msgs: Path = DEFAULT_MSGS, opts: Options | None = None, log=print) -> Stats:
    """Converts `split` of the reference data folder `data` into the bag `out`."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    opts = opts or Options()
    split_file = data / "split.json"
    try:
        splits = json.loads(split_file.read_text())
    except FileNotFoundError:
        raise ConvertError(f"{split_file}: not found") from None
    except json.JSONDecodeError as e:
        raise ConvertError(f"{split_file}: not JSON ({e})") from None
    if split not in splits:
        raise ConvertError(f"{split_file}: no split {split!r} (has {', '.join(sorted(splits))})")
    entry = splits[split]
    split_scenes = {str(k): list(v) for k, v in entry.items()} if isinstance(entry, dict) else None
    tokens = [t for toks in split_scenes.values() for t in toks] if split_scenes else list(entry)
    if limit is not None:
        tokens = tokens[:limit]
    frame_dir = data / ("train" if split == "train" else "val")
    frames = {}
    for t in tokens:
        f = load_pickle(frame_dir / f"{t}.pkl")
        if not isinstance(f, dict):
            raise ConvertError(f"{frame_dir / (t + '.pkl')}: not a dict")
        frames[t] = f
    if split_scenes and limit is not None:
        split_scenes = {s: [t for t in toks if t in frames] for s, toks in split_scenes.items()}
        split_scenes = {s: toks for s, toks in split_scenes.items() if toks}
    metrics = {}
    for name in ("gt_traj", "stp3_gt_seg", "uniad_gt_seg"):
        p = data / "metrics" / f"{name}.pkl"
        if p.is_file():
            m = load_pickle(p)
            if not isinstance(m, dict):
                raise ConvertError(f"{p}: not a dict of token -> array")
            metrics[name] = m
        else:
            log(f"note: {p} not found; {'ego_fut_traj used' if name == 'gt_traj' else 'GT occupancy left empty'}")
    builder = Builder(msgs)
    conv = Converter(builder, metrics, opts)
    scenes = group_scenes(tokens, frames, split_scenes)

    writer = Writer(out, version=8, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        conns = {topic: writer.add_connection(topic, typ, typestore=builder.ts) for topic, typ in TOPICS}
        ns = opts.start_ns
        step = int(round(DT * 1e9))
        for scene in scenes:
            pose = (0.0, 0.0, 0.0)
            for i, (token, frame) in enumerate(scene.frames):
                if i > 0:
                    pose = next_pose(pose, scene.frames[i - 1][1], frame)
                for topic, typ, msg in conv.keyframe(scene.token, i, token, frame, ns, pose):
                    writer.write(conns[topic], ns, builder.serialize(msg, typ))
                conv.stats.frames += 1
                ns += step
            conv.stats.scenes += 1
            ns += int(round(opts.scene_gap_s * 1e9)) - step
    return conv.stats


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", type=Path, help="the reference data folder (holding split.json, val/, train/, metrics/)")
    ap.add_argument("out", type=Path, help="bag directory to create (must not exist)")
    ap.add_argument("--split", default="val", help="split.json key: val (default), val_all or train")
    ap.add_argument("--limit", type=int, help="convert only the first N tokens")
    ap.add_argument("--msgs", type=Path, default=DEFAULT_MSGS, help="the repository's msgs/ folder")
    ap.add_argument("--yaw-convention", choices=["mmdet3d", "heading"], default="mmdet3d",
                    help="meaning of bbox[6]: mmdet3d 0.17 LiDAR box yaw (UniAD output, default) or a CCW heading from x right")
    ap.add_argument("--start-time", type=float, default=1_600_000_000.0, help="bag time of the first keyframe (s)")
    args = ap.parse_args(argv)
    if args.out.exists():
        print(f"error: {args.out} exists already", file=sys.stderr)
        return 1
    opts = Options(yaw_convention=args.yaw_convention, start_ns=int(round(args.start_time * 1e9)))
    try:
        stats = convert(args.data, args.out, args.split, args.limit, args.msgs, opts,
                        log=lambda m: print(m, file=sys.stderr))
    except ConvertError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}: {stats.frames} keyframes in {stats.scenes} scenes, {stats.objects} objects"
          f" ({stats.dropped_objects} dropped as malformed), GT occupancy missing for {stats.gt_occupancy_missing} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
