"""One closed-loop episode in highway-env, DDS-free: the environment, the keyframe loop,
the policies' common shape, and the episode's metrics (the bridge's results contract)."""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Protocol

import numpy as np

from . import control
from .frames import Pose2D, heading_to_yaw, wrap
from .perception import GridSpec, NoiseModel, Perception, perceive

# No display, ever: SDL's offscreen driver (highway-env turns its viewer off altogether
# under the "dummy" driver, so that one would render black frames)
if os.environ.get("SDL_VIDEODRIVER") in (None, "", "dummy"):
    os.environ["SDL_VIDEODRIVER"] = "offscreen"

#: Keyframe period (s): the planner plans every 0.5 s of simulated time, as in the bags.
KEYFRAME_DT = 0.5
#: First stamp of episode i: EPOCH + i * EPISODE_GAP s (a scene gap > 5 s, docs/bags.md).
EPOCH_S = 1_600_000_000
EPISODE_GAP_S = 1000
#: The ego's physical acceleration range (m/s²): a passenger car brakes up to about 9 m/s²
#: on dry asphalt. highway-env's default (+-5) is weaker than its own IDM traffic brakes
#: (6 m/s²), which would make a car ahead that brakes hard unavoidable whatever is planned.
ACCELERATION_RANGE = (-9.0, 5.0)
#: Front-wheel angle limit (rad), highway-env's default.
STEERING_LIMIT = math.pi / 4
#: Speed the IDM + MOBIL baseline ego aims for (the lanes' speed limit).
IDM_TARGET_SPEED = 30.0


@dataclass(frozen=True)
class Setting:
    """What an episode runs in (DiLu's protocol: highway-v0, IDM traffic, 1 decision per
    simulated second; see docs/closed_loop.md)."""

    lanes: int = 4
    density: float = 2.0
    steps: int = 30            # decision seconds
    vehicles: int = 50
    sim_hz: int = 10           # simulation and control rate


def make_env(setting: Setting, render: bool = False):
    """A highway-v0 environment with ContinuousAction (acceleration, steering)."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the environments)

    config = {
        "lanes_count": setting.lanes,
        "vehicles_density": setting.density,
        "vehicles_count": setting.vehicles,
        "other_vehicles_type": "highway_env.vehicle.behavior.IDMVehicle",
        "ego_spacing": 4,
        "initial_lane_id": None,
        "duration": setting.steps + 5,  # the bridge ends the episode, not the time limit
        "simulation_frequency": setting.sim_hz,
        "policy_frequency": setting.sim_hz,
        "action": {"type": "ContinuousAction", "longitudinal": True, "lateral": True,
                   "acceleration_range": list(ACCELERATION_RANGE),
                   "steering_range": [-STEERING_LIMIT, STEERING_LIMIT]},
        "observation": {"type": "Kinematics"},
        "offroad_terminal": True,
        "offscreen_rendering": True,
        "screen_width": 900,
        "screen_height": 240,
        "scaling": 4.5,
        "centering_position": [0.3, 0.5],
    }
    return gym.make("highway-v0", render_mode="rgb_array" if render else None, config=config)


@dataclass
class Keyframe:
    """What the planner gets at one keyframe."""

    index: int
    sim_time: float
    stamp_ns: int
    scene_token: str
    ego: Pose2D
    speed: float
    yaw_rate: float
    acceleration: float
    perception: Perception
    lane_lateral: float        # ego offset from its lane's centre (m, + left)
    lane_yaw: float            # lane direction relative to the ego (rad)
    #: The simulator's true state of the other vehicles, (x, y, yaw, length, width) in
    #: map: ground truth for recorded bags only, never shown to the planner.
    truth: list = field(default_factory=list)

    @property
    def frame_token(self) -> str:
        """``<scene_token>_<index, 3 digits>`` (docs/bags.md)."""
        return f"{self.scene_token}_{self.index:03d}"


@dataclass
class Reply:
    """A planner's answer to one keyframe."""

    waypoints: list            # 6 (x, y) base_link at 0.5 ... 3.0 s
    source: str = ""
    reason: str = ""
    driving_plan: str = ""
    latency_ms: Optional[float] = None
    # the planner's safety cascade: which candidate went out (PlanResult.safety_candidate)
    safety_candidate: str = ""


class Planner(Protocol):
    """Anything that answers keyframes (the graph over DDS, or a baseline)."""

    def plan(self, kf: Keyframe) -> Optional[Reply]:
        """The plan for ``kf``, or ``None`` (a miss: no answer in time)."""


class ConstantVelocityPlanner:
    """Baseline: keep the lane, keep the speed."""

    def plan(self, kf: Keyframe) -> Reply:
        """A keep-lane, keep-speed plan."""
        return Reply(control.constant_velocity_plan(kf.ego, kf.speed, kf.lane_lateral, kf.lane_yaw),
                     source="constant_velocity")


@dataclass
class Metrics:
    """Running metrics of one episode."""

    speeds: list = field(default_factory=list)
    distance: float = 0.0
    lane_changes: int = 0
    max_abs_accel: float = 0.0
    max_abs_jerk: float = 0.0
    lateral_errors: list = field(default_factory=list)
    speed_errors: list = field(default_factory=list)
    latencies: list = field(default_factory=list)
    sources: dict = field(default_factory=dict)
    safety: dict = field(default_factory=dict)
    keyframes: int = 0
    plans: int = 0
    misses: int = 0
    fallbacks: int = 0


def lane_frame(env_u, vehicle) -> tuple[float, float, tuple]:
    """The ego's (lateral offset from its lane centre, + left in REP 103; the lane's
    direction relative to the ego; the lane index)."""
    index = env_u.road.network.get_closest_lane_index(vehicle.position, vehicle.heading)
    lane = env_u.road.network.get_lane(index)
    lon, lat = lane.local_coordinates(vehicle.position)
    lane_heading = lane.heading_at(lon)
    # highway-env's lateral grows to the right: left in REP 103 is its negative
    return -float(lat), wrap(heading_to_yaw(lane_heading) - heading_to_yaw(vehicle.heading)), index


def all_lanes(env_u) -> list:
    """Every lane of the road network."""
    out = []
    for _from, tos in env_u.road.network.graph.items():
        for _to, lanes in tos.items():
            out.extend(lanes)
    return out


def use_idm_ego(env_u) -> None:
    """Replaces the controlled ego with highway-env's IDM + MOBIL vehicle (the rule-based
    baseline); the environment is then stepped with no action."""
    from highway_env.vehicle.behavior import IDMVehicle

    old = env_u.vehicle
    new = IDMVehicle(env_u.road, old.position, heading=old.heading, speed=old.speed,
                     target_speed=IDM_TARGET_SPEED)
    env_u.road.vehicles[env_u.road.vehicles.index(old)] = new
    env_u.controlled_vehicles[0] = new


def run_episode(setting: Setting, seed: int, episode_index: int, policy: str,
                planner: Optional[Planner], *, noise: NoiseModel = NoiseModel(),
                grid: GridSpec = GridSpec(), tracker: Optional[control.Tracker] = None,
                on_step: Optional[Callable[[int], None]] = None,
                frames: Optional[list] = None, keyframes_out: Optional[list] = None,
                scene_prefix: str = "hw") -> dict:
    """Runs one episode and returns its record (the keys of docs/closed_loop.md).

    ``policy``: ``graph`` / ``constant_velocity`` (``planner`` answers each keyframe and the
    tracker drives) or ``idm`` (highway-env's IDM + MOBIL drives, no planner).
    ``on_step(stamp_ns)`` runs after every simulation step (the node publishes /clock);
    ``frames`` collects rendered RGB frames with the plan drawn (``--record``);
    ``keyframes_out`` collects (keyframe, reply) pairs (for learning).
    """
    tracker = tracker or control.Tracker(max_accel=ACCELERATION_RANGE[1], max_decel=-ACCELERATION_RANGE[0],
                                         max_steer=STEERING_LIMIT)
    env = make_env(setting, render=frames is not None)
    try:
        return _run(env, setting, seed, episode_index, policy, planner, noise, grid, tracker,
                    on_step, frames, keyframes_out, scene_prefix)
    finally:
        env.close()


def _run(env, setting, seed, episode_index, policy, planner, noise, grid, tracker, on_step,
         frames, keyframes_out, scene_prefix) -> dict:
    env.reset(seed=seed)
    u = env.unwrapped
    if policy == "idm":
        use_idm_ego(u)
    rng = np.random.default_rng(seed)
    lanes = all_lanes(u)
    ids: dict = {}
    dt = 1.0 / setting.sim_hz
    per_keyframe = int(round(KEYFRAME_DT * setting.sim_hz))
    base_ns = (EPOCH_S + episode_index * EPISODE_GAP_S) * 1_000_000_000
    scene = f"{scene_prefix}_l{setting.lanes}_d{setting.density:g}_s{seed}"
    m = Metrics()
    outcome, error = "success", ""
    plan: Optional[control.Plan] = None
    ego = u.vehicle
    prev_speed, prev_accel, prev_yaw = float(ego.speed), None, heading_to_yaw(ego.heading)
    prev_pos = np.array(ego.position, dtype=float)
    yaw_rate, accel_now = 0.0, 0.0
    _, _, lane_index = lane_frame(u, ego)
    # the graph reads perception, and so do recording and learning; the baselines do not
    wants_perception = policy == "graph" or frames is not None or keyframes_out is not None
    step = 0
    total_steps = setting.steps * setting.sim_hz
    started = time.monotonic()
    while step < total_steps and outcome == "success":
        ego = u.vehicle
        if step % per_keyframe == 0:
            k = step // per_keyframe
            t = step * dt
            stamp_ns = base_ns + int(round(t * 1e9))
            lateral, lane_yaw, _ = lane_frame(u, ego)
            others = [v for v in u.road.vehicles if v is not ego]
            if wants_perception:
                pose, perception = perceive(ego, others, lanes, ids, grid, noise, rng)
            else:  # nobody reads it: the baselines drive without perception
                pose, perception = Pose2D.of_vehicle(ego), Perception()
            truth = [(float(v.position[0]), -float(v.position[1]), heading_to_yaw(v.heading),
                      float(v.LENGTH), float(v.WIDTH)) for v in others]
            kf = Keyframe(k, t, stamp_ns, scene, pose, float(ego.speed), yaw_rate, accel_now,
                          perception, lateral, lane_yaw, truth)
            m.keyframes += 1
            reply = None
            if planner is not None:
                reply = planner.plan(kf)
                if reply is None:
                    m.misses += 1
                else:
                    m.plans += 1
                    m.sources[reply.source] = m.sources.get(reply.source, 0) + 1
                    if reply.safety_candidate:
                        m.safety[reply.safety_candidate] = m.safety.get(reply.safety_candidate, 0) + 1
                    if reply.source == "fallback":
                        m.fallbacks += 1
                    if reply.latency_ms is not None:
                        m.latencies.append(round(reply.latency_ms, 3))
                    plan = control.Plan.from_waypoints(pose, t, float(ego.speed), reply.waypoints)
                if plan is None:  # no plan yet: keep the lane and the speed
                    plan = control.Plan.from_waypoints(
                        pose, t, float(ego.speed),
                        control.constant_velocity_plan(pose, float(ego.speed), lateral, lane_yaw))
            if keyframes_out is not None:
                keyframes_out.append((kf, reply))
            if frames is not None:
                frames.append(render_with_plan(env, plan))
        t = step * dt
        action = None
        if policy != "idm":
            pose = Pose2D.of_vehicle(ego)
            cmd = tracker.command(plan, pose, float(ego.speed), t)
            m.lateral_errors.append(abs(cmd.lateral_error))
            m.speed_errors.append(abs(cmd.speed_error))
            action = to_action(cmd)
        try:
            env.step(action)
        except Exception as e:  # noqa: BLE001 — a simulator failure ends the episode, recorded
            outcome, error = "error", f"highway-env step failed: {e!r}"
            break
        step += 1
        ego = u.vehicle
        if on_step is not None:
            on_step(base_ns + int(round(step * dt * 1e9)))
        speed = float(ego.speed)
        accel_now = (speed - prev_speed) / dt
        if prev_accel is not None:
            m.max_abs_jerk = max(m.max_abs_jerk, abs(accel_now - prev_accel) / dt)
        m.max_abs_accel = max(m.max_abs_accel, abs(accel_now))
        yaw = heading_to_yaw(ego.heading)
        yaw_rate = wrap(yaw - prev_yaw) / dt
        prev_speed, prev_accel, prev_yaw = speed, accel_now, yaw
        pos = np.array(ego.position, dtype=float)
        m.distance += float(np.linalg.norm(pos - prev_pos))
        prev_pos = pos
        m.speeds.append(speed)
        _, _, idx = lane_frame(u, ego)
        if idx[2] != lane_index[2]:
            m.lane_changes += 1
        lane_index = idx
        if ego.crashed:
            outcome = "collision"
        elif not ego.on_road:
            outcome = "off_road"
    if frames is not None and outcome != "error":
        frames.append(render_with_plan(env, plan))
    return {
        "seed": seed,
        "policy": policy,
        "lanes": setting.lanes,
        "density": setting.density,
        "steps": setting.steps,
        "outcome": outcome,
        "error": error,
        "sim_time": round(step * dt, 3),
        "wall_time": round(time.monotonic() - started, 3),
        "mean_speed": round(float(np.mean(m.speeds)), 3) if m.speeds else None,
        "distance": round(m.distance, 2),
        "lane_changes": m.lane_changes,
        "max_abs_accel": round(m.max_abs_accel, 3),
        "max_abs_jerk": round(m.max_abs_jerk, 3),
        "keyframes": m.keyframes,
        "plans": m.plans,
        "plan_misses": m.misses,
        "fallbacks": m.fallbacks,
        "sources": m.sources,
        "safety_candidates": m.safety,
        "latency_ms": m.latencies,
        "lateral_error_mean": _mean(m.lateral_errors),
        "lateral_error_max": _max(m.lateral_errors),
        "speed_error_mean": _mean(m.speed_errors),
        "speed_error_max": _max(m.speed_errors),
        "scene_token": scene,
    }


def to_action(cmd: control.Command) -> np.ndarray:
    """highway-env's ContinuousAction for a command: each in [-1, 1], mapped linearly onto
    ACCELERATION_RANGE and the steering range; its steering sign is REP 103's mirror image."""
    lo, hi = ACCELERATION_RANGE
    a = 2.0 * (cmd.acceleration - lo) / (hi - lo) - 1.0
    return np.clip(np.array([a, -cmd.steering / STEERING_LIMIT]), -1.0, 1.0)


def _mean(xs):
    return round(float(np.mean(xs)), 3) if xs else None


def _max(xs):
    return round(float(np.max(xs)), 3) if xs else None


def render_with_plan(env, plan: Optional[control.Plan]) -> np.ndarray:
    """The simulator's render with the planned trajectory drawn on it (RGB array)."""
    from PIL import Image, ImageDraw

    frame = env.render()
    if frame is None:
        raise RuntimeError("highway-env rendered nothing (render_mode must be rgb_array)")
    if plan is None:
        return frame
    viewer = env.unwrapped.viewer
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    # the plan's map points in highway-env's road frame, then in the viewer's pixels
    pix = [viewer.sim_surface.pos2pix(float(x), float(-y)) for x, y in plan.points]
    draw.line(pix, fill=(220, 30, 30), width=3)
    for px, py in pix[1:]:
        draw.ellipse([px - 3, py - 3, px + 3, py + 3], fill=(220, 30, 30))
    return np.asarray(img)
