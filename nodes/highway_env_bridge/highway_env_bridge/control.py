"""Trajectory tracking: pure pursuit for steering, a speed loop with feed-forward.

The controller tracks the planned trajectory as it is. It has no notion of obstacles and
never brakes or swerves on its own: safety is the planner's (the rule the product lives by).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .frames import Pose2D

#: Waypoint spacing of a plan (s): 6 waypoints at 0.5 ... 3.0 s.
PLAN_DT = 0.5


@dataclass
class Plan:
    """A planned trajectory fixed in ``map``: the ego at t0 and the 6 waypoints after it."""

    t0: float
    times: np.ndarray      # (7,) s after t0: 0, 0.5, ..., 3.0
    points: np.ndarray     # (7, 2) map
    speeds: np.ndarray     # (7,) m/s at the knots

    @staticmethod
    def from_waypoints(origin: Pose2D, t0: float, speed0: float, waypoints) -> "Plan":
        """A plan from base_link waypoints at 0.5 ... 3.0 s of the ego at ``origin``.

        Knot speeds: the ego's speed at t0, then the mean speed of the segments on either
        side of each waypoint (the last takes its own segment's).
        """
        local = np.array([[0.0, 0.0]] + [[float(w[0]), float(w[1])] for w in waypoints])
        points = origin.points_to_world(local)
        times = np.arange(len(local)) * PLAN_DT
        seg = np.linalg.norm(np.diff(points, axis=0), axis=1) / PLAN_DT
        speeds = np.empty(len(local))
        speeds[0] = max(0.0, float(speed0))
        speeds[1:-1] = (seg[:-1] + seg[1:]) / 2.0
        speeds[-1] = seg[-1]
        return Plan(t0, times, points, speeds)

    def position(self, t: float) -> np.ndarray:
        """The planned map position at absolute time ``t`` (held beyond the end, as
        the plan's last segment continued)."""
        tau = t - self.t0
        if tau >= self.times[-1]:
            v = (self.points[-1] - self.points[-2]) / PLAN_DT
            return self.points[-1] + v * (tau - self.times[-1])
        tau = max(0.0, tau)
        return np.array([np.interp(tau, self.times, self.points[:, 0]),
                         np.interp(tau, self.times, self.points[:, 1])])

    def speed(self, t: float) -> float:
        """The planned speed at absolute time ``t``."""
        return float(np.interp(t - self.t0, self.times, self.speeds))

    def acceleration(self, t: float) -> float:
        """The planned speed's slope at ``t`` (0 beyond the plan)."""
        tau = t - self.t0
        if tau < 0.0 or tau >= self.times[-1]:
            return 0.0
        i = min(int(tau / PLAN_DT), len(self.times) - 2)
        return float((self.speeds[i + 1] - self.speeds[i]) / PLAN_DT)

    def polyline(self) -> np.ndarray:
        """The plan's points extended 50 m along its last segment (for pure pursuit)."""
        d = self.points[-1] - self.points[-2]
        n = np.linalg.norm(d)
        if n < 1e-6:
            return self.points
        return np.vstack([self.points, self.points[-1] + d / n * 50.0])


def project(polyline: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """(arc length of the nearest point, signed lateral offset: + when ``p`` is left of the
    path) of a point on a polyline."""
    best = (math.inf, 0.0, 0.0)
    s0 = 0.0
    for a, b in zip(polyline[:-1], polyline[1:]):
        d = b - a
        n2 = float(d @ d)
        if n2 < 1e-12:
            continue
        u = min(1.0, max(0.0, float((p - a) @ d) / n2))
        q = a + u * d
        dist = float(np.linalg.norm(p - q))
        if dist < best[0]:
            side = d[0] * (p[1] - a[1]) - d[1] * (p[0] - a[0])
            best = (dist, s0 + u * math.sqrt(n2), math.copysign(dist, side) if dist > 0 else 0.0)
        s0 += math.sqrt(n2)
    return best[1], best[2]


def point_at(polyline: np.ndarray, s: float) -> np.ndarray:
    """The point at arc length ``s`` along a polyline (its end beyond it)."""
    for a, b in zip(polyline[:-1], polyline[1:]):
        n = float(np.linalg.norm(b - a))
        if s <= n and n > 0:
            return a + (b - a) * (s / n)
        s -= n
    return polyline[-1]


@dataclass
class Command:
    """One control output: physical acceleration (m/s²) and front-wheel angle (rad, REP
    103 sign: + turns left), and the tracking errors at this instant."""

    acceleration: float
    steering: float
    lateral_error: float
    speed_error: float


@dataclass
class Tracker:
    """Pure pursuit + speed loop for highway-env's kinematic bicycle.

    highway-env's vehicle turns at ``yaw rate = v sin(beta) / (L/2)`` with
    ``beta = atan(tan(delta) / 2)``; the curvature pure pursuit asks for is turned into
    ``delta`` through that model.
    """

    wheelbase_half: float = 2.5    # LENGTH / 2 of highway-env's vehicles
    lookahead_time: float = 0.9    # s of travel to the pursuit point
    lookahead_min: float = 6.0     # m
    lookahead_max: float = 30.0    # m
    speed_gain: float = 1.5        # 1/s on the speed error
    position_gain: float = 0.4     # 1/s² on the along-track error
    max_accel: float = 5.0         # m/s², the vehicle's limits (episode.ACCELERATION_RANGE)
    max_decel: float = 9.0
    max_steer: float = math.pi / 4

    def command(self, plan: Plan, pose: Pose2D, speed: float, t: float) -> Command:
        """The command at time ``t`` for the ego at ``pose`` going ``speed``."""
        path = plan.polyline()
        p = np.array([pose.x, pose.y])
        s_now, lateral = project(path, p)
        # along-track error to where the plan says the ego should be now
        s_ref, _ = project(path, plan.position(t))
        v_ref = plan.speed(t)
        accel = (plan.acceleration(t) + self.speed_gain * (v_ref - speed)
                 + self.position_gain * (s_ref - s_now))
        accel = max(-self.max_decel, min(self.max_accel, accel))
        # steering: pursue a point ahead along the path
        ld = min(self.lookahead_max, max(self.lookahead_min, self.lookahead_time * max(speed, 0.0)))
        target = point_at(path, s_now + ld)
        tx, ty = pose.to_local(float(target[0]), float(target[1]))
        dist = math.hypot(tx, ty)
        steer = 0.0
        if dist > 1e-3 and float(np.linalg.norm(path[-1] - path[0])) > 0.5:
            curvature = 2.0 * ty / (dist * dist)
            sin_beta = max(-1.0, min(1.0, curvature * self.wheelbase_half))
            beta = math.asin(sin_beta)
            steer = math.atan(2.0 * math.tan(beta))
        steer = max(-self.max_steer, min(self.max_steer, steer))
        return Command(accel, steer, lateral, speed - v_ref)


def constant_velocity_plan(origin: Pose2D, speed: float, lane_lateral: float,
                           lane_yaw: float) -> list[tuple[float, float]]:
    """Keep-lane, keep-speed waypoints (base_link): along the lane's direction at the
    current speed, steering back to its centre line over the plan.

    ``lane_lateral``: the ego's offset from the lane centre (m, + left), ``lane_yaw``: the
    lane's direction relative to the ego (rad).
    """
    out = []
    c, s = math.cos(lane_yaw), math.sin(lane_yaw)
    for k in range(1, 7):
        t = k * PLAN_DT
        along = speed * t
        back = -lane_lateral * min(1.0, t / 2.0)
        # lane frame (along, back) -> base_link
        out.append((c * along - s * back, s * along + c * back))
    return out
