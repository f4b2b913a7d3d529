"""highway-env's road frame -> REP 103 map / base_link, against hand-computed values."""
import math

import pytest

from highway_env_bridge.frames import Pose2D, heading_to_yaw, quaternion_to_yaw, to_map, wrap, yaw_to_quaternion


class V:
    def __init__(self, x, y, heading):
        self.position = (x, y)
        self.heading = heading


def test_road_frame_is_mirrored_into_map():
    # highway-env's y grows towards the right-hand lanes; REP 103's y is left
    assert to_map(10.0, 4.0) == (10.0, -4.0)
    # a heading towards the right-hand lanes (clockwise from above) is a negative yaw
    assert heading_to_yaw(0.1) == pytest.approx(-0.1)
    assert heading_to_yaw(-math.pi / 2) == pytest.approx(math.pi / 2)


def test_a_car_in_the_lane_to_the_left_is_at_positive_y_in_base_link():
    # ego in lane 2 (y = 8), the other car in lane 1 (y = 4), 10 m ahead: lane 1 is left
    ego = Pose2D.of_vehicle(V(100.0, 8.0, 0.0))
    assert (ego.x, ego.y, ego.yaw) == (100.0, -8.0, 0.0)
    x, y = ego.to_local(*to_map(110.0, 4.0))
    assert (x, y) == pytest.approx((10.0, 4.0))


def test_base_link_of_a_turned_ego():
    ego = Pose2D(0.0, 0.0, math.pi / 2)  # facing map +y
    assert ego.to_local(0.0, 5.0) == pytest.approx((5.0, 0.0))
    assert ego.to_local(-3.0, 0.0) == pytest.approx((0.0, 3.0))
    assert ego.to_world(5.0, 0.0) == pytest.approx((0.0, 5.0))
    assert ego.local_yaw(math.pi) == pytest.approx(math.pi / 2)


def test_quaternions_and_wrapping():
    for yaw in (0.0, 0.3, -2.0, math.pi - 1e-9):
        assert quaternion_to_yaw(*yaw_to_quaternion(yaw)) == pytest.approx(yaw)
    assert wrap(3 * math.pi) == pytest.approx(math.pi)
    assert wrap(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
