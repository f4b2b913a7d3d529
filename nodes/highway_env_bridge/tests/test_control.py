"""The tracker: signs, the bicycle-model steering, and closed-loop tracking in highway-env's
own vehicle model."""
import math

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle

from highway_env_bridge.control import Plan, Tracker, constant_velocity_plan, project
from highway_env_bridge.frames import Pose2D

STRAIGHT = [(10.0 * k, 0.0) for k in range(1, 7)]  # 20 m/s straight ahead


def test_a_plan_is_fixed_in_map_with_its_speeds():
    p = Plan.from_waypoints(Pose2D(100.0, 5.0, math.pi / 2), 3.0, 18.0, STRAIGHT)
    # base_link x is map +y for this ego
    assert p.points[1] == pytest.approx((100.0, 15.0))
    assert p.position(3.25) == pytest.approx((100.0, 10.0))
    assert p.position(6.5) == pytest.approx((100.0, 75.0))  # beyond: the last segment continued
    assert p.speeds[0] == 18.0 and p.speeds[3] == pytest.approx(20.0)
    assert p.speed(3.0) == 18.0 and p.acceleration(3.1) == pytest.approx(4.0)


def test_projection_is_signed_left_positive():
    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert project(line, np.array([4.0, 1.0])) == pytest.approx((4.0, 1.0))
    assert project(line, np.array([4.0, -2.0])) == pytest.approx((4.0, -2.0))


def test_on_the_plan_it_neither_steers_nor_accelerates():
    plan = Plan.from_waypoints(Pose2D(0, 0, 0), 0.0, 20.0, STRAIGHT)
    c = Tracker().command(plan, Pose2D(0, 0, 0), 20.0, 0.0)
    assert (c.acceleration, c.steering, c.lateral_error, c.speed_error) == pytest.approx((0, 0, 0, 0))


def test_it_steers_back_towards_the_plan_and_tracks_speed():
    plan = Plan.from_waypoints(Pose2D(0, 0, 0), 0.0, 20.0, STRAIGHT)
    right = Tracker().command(plan, Pose2D(0.0, -1.0, 0.0), 20.0, 0.0)
    assert right.steering > 0 and right.lateral_error == pytest.approx(-1.0)  # left turn
    slow = Tracker().command(plan, Pose2D(0, 0, 0), 15.0, 0.0)
    assert slow.acceleration > 0 and slow.speed_error == pytest.approx(-5.0)
    fast = Tracker().command(plan, Pose2D(0, 0, 0), 25.0, 0.0)
    assert fast.acceleration < 0


def test_the_steering_angle_gives_the_curvature_in_highway_envs_model():
    # a circle of radius 50 m to the left; pure pursuit's curvature through the bicycle model
    t = Tracker(lookahead_time=0.0, lookahead_min=10.0)
    r = 50.0
    pts = [(r * math.sin(s / r), r * (1 - math.cos(s / r))) for s in np.arange(1, 7) * 10.0]
    c = t.command(Plan.from_waypoints(Pose2D(0, 0, 0), 0.0, 20.0, pts), Pose2D(0, 0, 0), 20.0, 0.0)
    beta = math.atan(math.tan(c.steering) / 2)
    yaw_rate = 20.0 * math.sin(beta) / 2.5
    assert yaw_rate == pytest.approx(20.0 / r, rel=0.02)


def drive(waypoints_fn, seconds, dt=0.1, speed=20.0):
    """highway-env's own kinematic vehicle, replanned every 0.5 s, tracked by the Tracker."""
    road = Road(RoadNetwork.straight_road_network(3))
    v = Vehicle(road, [0.0, 4.0], heading=0.0, speed=speed)
    tracker, plan, errors = Tracker(), None, []
    for k in range(int(seconds / dt)):
        t = k * dt
        pose = Pose2D.of_vehicle(v)
        if k % 5 == 0:
            plan = Plan.from_waypoints(pose, t, v.speed, waypoints_fn(pose, t))
        c = tracker.command(plan, pose, v.speed, t)
        errors.append(abs(c.lateral_error))
        v.act({"acceleration": c.acceleration, "steering": -c.steering})  # highway-env's sign
        v.step(dt)
    return v, errors


def test_a_lane_change_to_the_left_is_tracked():
    # the plan: the lane 4 m to the left (map y = -4 + 4 = 0), reached along a smooth path
    def plan(pose, t):
        out = []
        for k in range(1, 7):
            x = pose.x + 20.0 * 0.5 * k
            target_y = 0.0
            y = pose.y + (target_y - pose.y) * min(1.0, (k * 0.5) / 2.0)
            out.append(pose.to_local(x, y))
        return out
    v, errors = drive(plan, 8.0)
    assert -v.position[1] == pytest.approx(0.0, abs=0.3)  # in the left lane (map y 0)
    assert abs(v.heading) < 0.05
    assert max(errors) < 1.0
    assert v.speed == pytest.approx(20.0, abs=0.5)


def test_a_stop_is_tracked():
    def plan(pose, t):
        v = max(0.0, 20.0 - 4.0 * t)
        pts, x, s = [], 0.0, v
        for _ in range(6):
            nxt = max(0.0, s - 2.0)
            x += (s + nxt) / 2 * 0.5
            s = nxt
            pts.append((x, 0.0))
        return pts
    v, _ = drive(plan, 8.0)
    assert v.speed < 1.0
    assert v.position[0] == pytest.approx(50.0, abs=6.0)  # 20²/(2·4)


def test_the_constant_velocity_plan_returns_to_the_lane_centre():
    pts = constant_velocity_plan(Pose2D(0, 0, 0), 20.0, lane_lateral=1.0, lane_yaw=0.0)
    assert pts[0] == pytest.approx((10.0, -0.25))
    assert pts[3] == pytest.approx((40.0, -1.0)) and pts[5] == pytest.approx((60.0, -1.0))
