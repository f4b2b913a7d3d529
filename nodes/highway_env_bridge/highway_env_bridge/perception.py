"""What a perception stack would output for one keyframe, as plain arrays.

Everything is in ``base_link`` of the ego at the keyframe (REP 103), as docs/bags.md asks
of every writer: detected boxes (with optional position/speed noise and misses), forecasts
from a constant-velocity predictor over the *detections* (never the simulator's own
future), the occupancy forecast rasterised from those forecasts, and the BEV map layers
rasterised from the road network's lanes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .frames import Pose2D, heading_to_yaw, to_map, wrap

#: highway-env's LineType values (highway_env.road.lane.LineType)
LINE_NONE, LINE_STRIPED, LINE_CONTINUOUS, LINE_CONTINUOUS_LINE = 0, 1, 2, 3
#: Height given to every box (highway-env is planar).
VEHICLE_HEIGHT = 1.5
#: Forecast horizon of the predictor: 12 steps of 0.5 s (docs/bags.md).
PREDICTION_STEPS = 12
PREDICTION_DT = 0.5
#: Frames of the occupancy forecast (s after the keyframe).
FORECAST_TIMES = (0.0, 0.5, 1.0, 1.5, 2.0)


@dataclass(frozen=True)
class GridSpec:
    """Geometry of every grid the bridge writes (BEV layers, occupancy frames), base_link.

    Sized for highway speeds: a 3 s plan at 30 m/s reaches 90 m, so the grid reaches
    ``x_max`` = 120 m ahead, 30 m behind, and 30 m to each side (seven 4 m lanes).
    Columns run along x, rows along y, ``data[row * width + col]`` (nav_msgs).
    """

    resolution: float = 0.5
    x_min: float = -30.0
    x_max: float = 120.0
    y_min: float = -30.0
    y_max: float = 30.0

    @property
    def width(self) -> int:
        """Columns (along x)."""
        return int(round((self.x_max - self.x_min) / self.resolution))

    @property
    def height(self) -> int:
        """Rows (along y)."""
        return int(round((self.y_max - self.y_min) / self.resolution))

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """base_link x and y of every cell centre, each (height, width)."""
        xs = self.x_min + (np.arange(self.width) + 0.5) * self.resolution
        ys = self.y_min + (np.arange(self.height) + 0.5) * self.resolution
        return np.meshgrid(xs, ys)

    def contains(self, x: float, y: float) -> bool:
        """Whether a base_link point lies on the grid."""
        return self.x_min <= x < self.x_max and self.y_min <= y < self.y_max


@dataclass(frozen=True)
class NoiseModel:
    """Perception errors: Gaussian position / speed / yaw noise and missed objects."""

    position_sigma: float = 0.1
    speed_sigma: float = 0.2
    yaw_sigma: float = 0.01
    miss_rate: float = 0.0

    @staticmethod
    def none() -> "NoiseModel":
        """Perfect perception."""
        return NoiseModel(0.0, 0.0, 0.0, 0.0)


@dataclass
class Box:
    """One perceived vehicle in base_link."""

    object_id: int
    label: str
    x: float
    y: float
    yaw: float
    length: float
    width: float
    height: float
    speed: float
    existence: float = 0.95

    def corners(self) -> np.ndarray:
        """The footprint's 4 corners (4 x 2), base_link."""
        return box_corners(self.x, self.y, self.yaw, self.length, self.width)


@dataclass
class Forecast:
    """One object's predicted path: ``poses[k]`` (x, y, yaw) at k * 0.5 s, base_link."""

    box: Box
    poses: np.ndarray
    confidence: float = 1.0


@dataclass
class Perception:
    """Everything perception reports for one keyframe."""

    boxes: list[Box] = field(default_factory=list)
    forecasts: list[Forecast] = field(default_factory=list)
    occupancy: list[np.ndarray] = field(default_factory=list)
    layers: dict[str, np.ndarray] = field(default_factory=dict)


def box_corners(x: float, y: float, yaw: float, length: float, width: float) -> np.ndarray:
    """The 4 corners of a box centred at (x, y) with heading ``yaw``, counter-clockwise
    from front-left."""
    c, s = math.cos(yaw), math.sin(yaw)
    half = np.array([[length / 2, width / 2], [-length / 2, width / 2],
                     [-length / 2, -width / 2], [length / 2, -width / 2]])
    rot = np.array([[c, -s], [s, c]])
    return half @ rot.T + np.array([x, y])


def label_of(vehicle) -> str:
    """Autoware class name for a highway-env vehicle: trucks by their size, else car."""
    return "truck" if getattr(vehicle, "LENGTH", 5.0) > 7.0 else "car"


def detect(ego_pose: Pose2D, others, ids: dict, grid: GridSpec, noise: NoiseModel,
           rng: np.random.Generator) -> list[Box]:
    """Boxes for the other vehicles on the grid, in base_link, with noise and misses.

    ``ids`` maps a vehicle object to its stable per-episode id (new vehicles get the next).
    """
    boxes = []
    for v in others:
        key = id(v)
        if key not in ids:
            ids[key] = len(ids)
        vx, vy = to_map(v.position[0], v.position[1])
        x, y = ego_pose.to_local(vx, vy)
        if not grid.contains(x, y):
            continue
        if noise.miss_rate > 0.0 and rng.random() < noise.miss_rate:
            continue
        yaw = ego_pose.local_yaw(heading_to_yaw(v.heading))
        if noise.position_sigma > 0.0:
            x += rng.normal(0.0, noise.position_sigma)
            y += rng.normal(0.0, noise.position_sigma)
        if noise.yaw_sigma > 0.0:
            yaw = wrap(yaw + rng.normal(0.0, noise.yaw_sigma))
        speed = float(v.speed)
        if noise.speed_sigma > 0.0:
            speed = max(0.0, speed + rng.normal(0.0, noise.speed_sigma))
        boxes.append(Box(ids[key], label_of(v), x, y, yaw, float(v.LENGTH), float(v.WIDTH),
                         VEHICLE_HEIGHT, speed))
    return boxes


def predict(boxes: list[Box]) -> list[Forecast]:
    """Constant velocity along each detected box's heading, 12 steps of 0.5 s.

    A deliberately simple predictor over the (noisy) detections: the planner must cope
    with its errors, as it would with a learnt one's.
    """
    out = []
    t = np.arange(PREDICTION_STEPS + 1) * PREDICTION_DT
    for b in boxes:
        poses = np.column_stack([b.x + b.speed * math.cos(b.yaw) * t,
                                 b.y + b.speed * math.sin(b.yaw) * t,
                                 np.full_like(t, b.yaw)])
        out.append(Forecast(b, poses, 1.0))
    return out


def rasterise_boxes(grid: GridSpec, boxes: list[tuple[np.ndarray, float]]) -> np.ndarray:
    """A grid (int8, percent) with each (corners, value) box filled; overlaps take the max."""
    out = np.zeros((grid.height, grid.width), dtype=np.int8)
    if not boxes:
        return out
    for corners, value in boxes:
        lo = corners.min(axis=0)
        hi = corners.max(axis=0)
        c0 = max(0, int(math.floor((lo[0] - grid.x_min) / grid.resolution)))
        c1 = min(grid.width, int(math.ceil((hi[0] - grid.x_min) / grid.resolution)))
        r0 = max(0, int(math.floor((lo[1] - grid.y_min) / grid.resolution)))
        r1 = min(grid.height, int(math.ceil((hi[1] - grid.y_min) / grid.resolution)))
        if c0 >= c1 or r0 >= r1:
            continue
        xs = grid.x_min + (np.arange(c0, c1) + 0.5) * grid.resolution
        ys = grid.y_min + (np.arange(r0, r1) + 0.5) * grid.resolution
        px, py = np.meshgrid(xs, ys)
        inside = np.ones(px.shape, dtype=bool)
        # a convex polygon, corners counter-clockwise: inside is left of every edge
        for i in range(4):
            ax, ay = corners[i]
            bx, by = corners[(i + 1) % 4]
            inside &= (bx - ax) * (py - ay) - (by - ay) * (px - ax) >= 0.0
        block = out[r0:r1, c0:c1]
        block[inside] = np.maximum(block[inside], np.int8(value))
    return out


def occupancy_forecast(grid: GridSpec, forecasts: list[Forecast]) -> list[np.ndarray]:
    """One grid per FORECAST_TIMES frame: each forecast box at that time, value =
    existence x confidence in percent."""
    frames = []
    for t in FORECAST_TIMES:
        k = int(round(t / PREDICTION_DT))
        boxes = []
        for f in forecasts:
            x, y, yaw = f.poses[min(k, len(f.poses) - 1)]
            value = int(round(100.0 * f.box.existence * f.confidence))
            boxes.append((box_corners(x, y, yaw, f.box.length, f.box.width), value))
        frames.append(rasterise_boxes(grid, boxes))
    return frames


def lane_coordinates(lane, hx: np.ndarray, hy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(longitudinal, lateral) of many highway-env points on one lane.

    Straight lanes are done in closed form; any other lane type point by point through
    its own ``local_coordinates`` (slow, but correct for every lane highway-env has).
    """
    if hasattr(lane, "direction") and hasattr(lane, "direction_lateral") and type(lane).__name__ == "StraightLane":
        dx = hx - lane.start[0]
        dy = hy - lane.start[1]
        lon = dx * lane.direction[0] + dy * lane.direction[1]
        lat = dx * lane.direction_lateral[0] + dy * lane.direction_lateral[1]
        return lon, lat
    lon = np.empty(hx.shape)
    lat = np.empty(hx.shape)
    for idx in np.ndindex(hx.shape):
        lon[idx], lat[idx] = lane.local_coordinates(np.array([hx[idx], hy[idx]]))
    return lon, lat


def bev_layers(grid: GridSpec, ego_pose: Pose2D, lanes) -> dict[str, np.ndarray]:
    """The BEV map from the road network: ``drivable`` (on any lane), ``lane_divider``
    (striped lines between lanes), ``boundary`` (continuous lines: the road's edges) and
    an empty ``ped_crossing`` (a highway has none). Values 0 or 100 (int8)."""
    bx, by = grid.centres()
    c, s = math.cos(ego_pose.yaw), math.sin(ego_pose.yaw)
    mx = ego_pose.x + c * bx - s * by
    my = ego_pose.y + s * bx + c * by
    hx, hy = mx, -my  # frames.from_map, for arrays
    drivable = np.zeros(bx.shape, dtype=bool)
    divider = np.zeros(bx.shape, dtype=bool)
    boundary = np.zeros(bx.shape, dtype=bool)
    # a line is drawn on the cells whose centre is within this of it (one or two cells)
    half_line = 0.75 * grid.resolution
    for lane in lanes:
        lon, lat = lane_coordinates(lane, hx, hy)
        length = float(getattr(lane, "length", np.inf))
        along = (lon >= 0.0) & (lon <= length)
        half_width = float(lane.width_at(0.0)) / 2.0
        drivable |= along & (np.abs(lat) <= half_width)
        # line_types[0] is the side at lateral -width/2, line_types[1] at +width/2
        for side, line in zip((-half_width, half_width), lane.line_types):
            near = along & (np.abs(lat - side) <= half_line)
            if int(line) == LINE_STRIPED:
                divider |= near
            elif int(line) in (LINE_CONTINUOUS, LINE_CONTINUOUS_LINE):
                boundary |= near
    as_grid = lambda m: np.where(m, 100, 0).astype(np.int8)  # noqa: E731
    return {
        "drivable": as_grid(drivable),
        "lane_divider": as_grid(divider & ~boundary),
        "ped_crossing": np.zeros(bx.shape, dtype=np.int8),
        "boundary": as_grid(boundary),
    }


def perceive(ego, others, lanes, ids: dict, grid: GridSpec, noise: NoiseModel,
             rng: np.random.Generator) -> tuple[Pose2D, Perception]:
    """The ego's map pose and everything perception reports at this instant."""
    pose = Pose2D.of_vehicle(ego)
    boxes = detect(pose, others, ids, grid, noise, rng)
    forecasts = predict(boxes)
    return pose, Perception(boxes=boxes, forecasts=forecasts,
                            occupancy=occupancy_forecast(grid, forecasts),
                            layers=bev_layers(grid, pose, lanes))
