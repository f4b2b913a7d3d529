"""Perception from the simulator: boxes, forecasts, grids and BEV layers, hand-computed."""
import math

import numpy as np
import pytest
from highway_env.road.lane import LineType, StraightLane

from highway_env_bridge.frames import Pose2D
from highway_env_bridge.perception import (GridSpec, NoiseModel, bev_layers, detect, label_of,
                                           occupancy_forecast, predict, rasterise_boxes, box_corners)


class V:
    LENGTH, WIDTH = 5.0, 2.0

    def __init__(self, x, y, heading=0.0, speed=20.0):
        self.position = np.array([x, y])
        self.heading = heading
        self.speed = speed


def cell(grid, x, y):
    """(row, col) of the cell holding base_link (x, y)."""
    return int((y - grid.y_min) // grid.resolution), int((x - grid.x_min) // grid.resolution)


def test_the_grid_is_sized_for_highway_speeds():
    g = GridSpec()
    # a 3 s plan at 30 m/s reaches 90 m: the grid reaches beyond it
    assert g.x_max >= 90.0 + 20.0
    assert (g.width, g.height) == (300, 120)
    xs, ys = g.centres()
    assert xs.shape == (120, 300)
    assert (xs[0, 0], ys[0, 0]) == (-29.75, -29.75)
    assert cell(g, 0.1, 0.1) == (60, 60)


def test_detections_are_boxes_in_base_link_with_the_vehicles_sizes():
    ego = Pose2D.of_vehicle(V(100.0, 8.0))
    ids = {}
    lead, left, far = V(120.0, 8.0, speed=18.0), V(95.0, 4.0, heading=-0.05), V(400.0, 8.0)
    boxes = detect(ego, [lead, left, far], ids, GridSpec(), NoiseModel.none(), np.random.default_rng(0))
    assert len(boxes) == 2  # the one 300 m ahead is off the grid
    b = boxes[0]
    assert (b.x, b.y, b.yaw, b.length, b.width, b.height, b.speed) == (20.0, 0.0, 0.0, 5.0, 2.0, 1.5, 18.0)
    assert b.label == "car"
    # 5 m behind in the lane to the left, heading slightly left (negative highway heading)
    assert (boxes[1].x, boxes[1].y) == pytest.approx((-5.0, 4.0))
    assert boxes[1].yaw == pytest.approx(0.05)
    # ids are stable per vehicle across calls
    again = detect(ego, [far, left, lead], ids, GridSpec(), NoiseModel.none(), np.random.default_rng(0))
    assert sorted(x.object_id for x in again) == sorted(x.object_id for x in boxes)
    truck = V(0, 0)
    truck.LENGTH = 10.0
    assert label_of(truck) == "truck"


def test_misses_and_noise_are_applied():
    ego = Pose2D.of_vehicle(V(0.0, 0.0))
    cars = [V(10.0 + 8 * i, 0.0) for i in range(10)]
    none = detect(ego, cars, {}, GridSpec(), NoiseModel(0.0, 0.0, 0.0, 1.0), np.random.default_rng(1))
    assert none == []
    noisy = detect(ego, cars, {}, GridSpec(), NoiseModel(0.5, 0.0, 0.0, 0.0), np.random.default_rng(1))
    errors = [b.y for b in noisy]
    assert any(abs(e) > 1e-3 for e in errors) and all(abs(e) < 3.0 for e in errors)


def test_the_predictor_is_constant_velocity_over_twelve_half_seconds():
    ego = Pose2D.of_vehicle(V(0.0, 0.0))
    [b] = detect(ego, [V(10.0, 0.0, heading=-math.pi / 2, speed=4.0)], {}, GridSpec(), NoiseModel.none(),
                 np.random.default_rng(0))
    [f] = predict([b])
    assert f.poses.shape == (13, 3)
    # heading -pi/2 in highway-env is towards the left lanes: base_link +y
    assert f.poses[12, :2] == pytest.approx((10.0, 24.0))
    assert f.poses[1, :2] == pytest.approx((10.0, 2.0))


def test_boxes_rasterise_to_the_cells_they_cover():
    g = GridSpec()
    out = rasterise_boxes(g, [(box_corners(10.0, 0.0, 0.0, 5.0, 2.0), 95)])
    # centres 7.75 .. 12.25 along x (10 columns), -0.75 .. 0.75 along y (4 rows)
    assert int((out == 95).sum()) == 40
    assert out[cell(g, 10.0, 0.0)] == 95 and out[cell(g, 13.0, 0.0)] == 0
    turned = rasterise_boxes(g, [(box_corners(0.0, 0.0, math.pi / 2, 5.0, 2.0), 50)])
    assert int((turned == 50).sum()) == 40
    assert turned[cell(g, 0.1, 2.2)] == 50 and turned[cell(g, 1.2, 0.1)] == 0


def test_the_occupancy_forecast_moves_with_the_prediction():
    ego = Pose2D.of_vehicle(V(0.0, 0.0))
    boxes = detect(ego, [V(10.0, 0.0, speed=10.0)], {}, GridSpec(), NoiseModel.none(), np.random.default_rng(0))
    frames = occupancy_forecast(GridSpec(), predict(boxes))
    assert len(frames) == 5
    g = GridSpec()
    assert frames[0][cell(g, 10.0, 0.0)] == 95
    assert frames[4][cell(g, 10.0, 0.0)] == 0 and frames[4][cell(g, 30.0, 0.0)] == 95


def test_bev_layers_from_two_straight_lanes():
    # highway-env's own lanes: lane 0 centred at y = 0, lane 1 at y = 4 (to its right)
    lanes = [StraightLane([0, 0], [1000, 0], line_types=(LineType.CONTINUOUS_LINE, LineType.STRIPED), width=4),
             StraightLane([0, 4], [1000, 4], line_types=(LineType.NONE, LineType.CONTINUOUS_LINE), width=4)]
    g = GridSpec()
    ego = Pose2D.of_vehicle(V(100.0, 0.0))  # in lane 0: the road spans base_link y in [-6, 2]
    layers = bev_layers(g, ego, lanes)
    assert set(layers) == {"drivable", "lane_divider", "ped_crossing", "boundary"}
    d = layers["drivable"]
    assert d[cell(g, 0.2, 1.8)] == 100 and d[cell(g, 0.2, 2.2)] == 0
    assert d[cell(g, 0.2, -5.8)] == 100 and d[cell(g, 0.2, -6.2)] == 0
    # the road is 8 m = 16 rows wide, on every column
    assert (d == 100).sum(axis=0).tolist() == [16] * g.width
    # the striped line between the lanes at y = -2; the road's edges at y = 2 and y = -6
    div, edge = layers["lane_divider"], layers["boundary"]
    assert div[cell(g, 0.2, -2.1)] == 100 and div[cell(g, 0.2, -4.0)] == 0
    assert edge[cell(g, 0.2, 1.9)] == 100 and edge[cell(g, 0.2, -5.9)] == 100
    assert edge[cell(g, 0.2, -2.1)] == 0 and div[cell(g, 0.2, 1.9)] == 0
    assert not layers["ped_crossing"].any()
