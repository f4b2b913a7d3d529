"""One small perception scene, as plain numbers, with the tool answers worked out by hand.

The interop tests of tool_server (test_tool_server_*.py) publish this scene from an
independent peer (rclpy or Python cyclonedds) as Autoware DetectedObjects / PredictedObjects,
an OccupancyForecast, a BevMap and Odometry, through our four adapter nodes into
tool_server, then compare CallTool's answers with the texts below. Nothing here imports
our code; each expected text follows from the geometry in the comments.

Frames: the ego stands at map (100, 50) facing map +y (yaw 90 deg). Detections are sent in
`map`, so with that pose a map offset (a, b) from the ego is base_link (b, -a) and, in the
paper's text frame (x right, y forward), exactly (a, b). Predictions, occupancy and map are
sent in `base_link` (REP 103: x forward, y left); text (tx, ty) = base_link (ty, -tx).
"""

import math

import numpy

EGO_MAP = (100.0, 50.0)
EGO_YAW = math.pi / 2

# Two stamps: only car A differs (8 m ahead at S1, 12 m at S2, out of the 10 m window).
S1 = (1_700_000_100, 250_000_000)
S2 = (1_700_000_100, 750_000_000)
# Published only after a call for it is already waiting (the bounded wait).
S_LATE = (1_700_000_101, 0)
# Never published.
S_NEVER = (1_700_000_200, 0)

# Autoware ObjectClassification labels
CAR, TRUCK, PEDESTRIAN = 1, 2, 7

# Objects in send order, which is also the id order the adapters assign (0, 1, 2, 3).
# text: text-frame position of the box centre; dims: length, width, height; yaw in map.
OBJECTS = [
    {"name": "A", "label": CAR, "text": (0.5, 8.0), "dims": (4.5, 1.9, 1.5), "map_yaw": math.pi / 2},
    {"name": "B", "label": TRUCK, "text": (-4.0, 15.0), "dims": (8.0, 2.5, 3.2), "map_yaw": math.pi / 2},
    {"name": "C", "label": PEDESTRIAN, "text": (6.0, -4.0), "dims": (0.6, 0.6, 1.7), "map_yaw": 0.0,
     "cylinder": True},
    {"name": "D", "label": CAR, "text": (30.0, 40.0), "dims": (4.5, 1.9, 1.5), "map_yaw": math.pi / 2},
]
A_TEXT_AT = {S1: (0.5, 8.0), S2: (0.5, 12.0), S_LATE: (0.5, 8.0)}


def text_to_base(t):
    """Text frame (x right, y forward) -> base_link (x forward, y left)."""
    return (t[1], -t[0])


def object_map_position(obj, stamp):
    tx, ty = A_TEXT_AT[stamp] if obj["name"] == "A" else obj["text"]
    return (EGO_MAP[0] + tx, EGO_MAP[1] + ty)


def predicted_paths(obj, stamp):
    """Autoware paths (base_link points, time_step s, confidence); pose 0 is now.

    A: two modes sent least likely first (the adapter sorts them): 0.7 straight ahead at
    2 m/s, 0.3 to the left. B: one mode at 1 s steps, 1 m/s forward (the adapter
    resamples it to 0.5 s). C: standing. D: standing.
    """
    x0, y0 = text_to_base(A_TEXT_AT[stamp] if obj["name"] == "A" else obj["text"])
    if obj["name"] == "A":
        straight = [(x0 + 1.0 * k, y0) for k in range(7)]
        left = [(x0 + 0.8 * k, y0 + 0.5 * k) for k in range(7)]
        return [(left, 0.5, 0.3), (straight, 0.5, 0.7)]
    if obj["name"] == "B":
        return [([(x0 + k, y0) for k in range(4)], 1.0, 0.9)]
    return [([(x0, y0), (x0, y0)], 0.5, 1.0)]


# ---------------------------------------------------------------- grids (base_link, 0.5 m)

GRID_W = GRID_H = 200
RES = 0.5
ORIGIN = (-50.0, -50.0)
FORECAST_TIMES = [0.0, 0.5, 1.0, 1.5, 2.0]
# The unknown (-1) cell of forecast frame 0, and the text location that falls in it.
UNKNOWN_CELL = (79, 120)           # col, row: base_link (-10.1, 10.1) -> floor(79.8), floor(120.4)
UNKNOWN_TEXT = (-10.1, -10.1)


def _centres(n, origin):
    return origin + RES * (numpy.arange(n) + 0.5)


def occupancy_frames():
    """Frame k (at 0.5 k s): 100 % in the cells whose centre lies inside car A's box as
    its most likely mode has it at that time (centre x = 8 + k, y = -0.5, 4.5 x 1.9)."""
    xs = _centres(GRID_W, ORIGIN[0])
    ys = _centres(GRID_H, ORIGIN[1])
    frames = []
    for k in range(len(FORECAST_TIMES)):
        cx = 8.0 + k
        inside_x = numpy.abs(xs - cx) < 2.25
        inside_y = numpy.abs(ys + 0.5) < 0.95
        g = numpy.zeros((GRID_H, GRID_W), dtype=numpy.int8)   # rows = y, cols = x
        g[numpy.ix_(inside_y, inside_x)] = 100
        if k == 0:
            g[UNKNOWN_CELL[1], UNKNOWN_CELL[0]] = -1
        frames.append(g.reshape(-1))
    return frames


def map_layers():
    """drivable: 100 % where the cell centre has |y| < 5 (a 10 m road along base_link x),
    0 elsewhere; the other three layers empty."""
    ys = _centres(GRID_H, ORIGIN[1])
    drivable = numpy.zeros((GRID_H, GRID_W), dtype=numpy.int8)
    drivable[numpy.abs(ys) < 5.0, :] = 100
    empty = numpy.zeros(GRID_W * GRID_H, dtype=numpy.int8)
    return [("drivable", drivable.reshape(-1)), ("lane_divider", empty), ("ped_crossing", empty),
            ("boundary", empty)]


# ---------------------------------------------------------------- calls and expected answers

LEADING_S1 = "Leading object detections:\n- car (id 0): position (0.50, 8.00), size (1.90, 4.50)"
LEADING_S2 = ("None: no object ahead in the ego lane (within 3.00 m laterally, 0 to 10.00 m ahead).")
FRONT_S1 = ("Front object detections:\n- car (id 0): position (0.50, 8.00), size (1.90, 4.50)\n"
            "- truck (id 1): position (-4.00, 15.00), size (2.50, 8.00)")

# Ids 0 and 1 at timestep 2 (1.0 s): A 8 + 2 = 10 m ahead; B 15 + 1 = 16 m; 7 does not exist.
WAYPOINTS_ARGS = {"object_ids": [0, 1, 7], "timestep": 2}
WAYPOINTS_S1 = ("Future waypoints of specific objects at 1.00 s:\n- car (id 0): (0.50, 10.00)\n"
                "- truck (id 1): (-4.00, 16.00)\n- id 7: no such object")

OCC_LOCATIONS = [[0.5, 8.0], [0.0, 13.0], [60.0, 0.0], list(UNKNOWN_TEXT)]
OCC_T0 = ("Occupancy at 0.00 s (timestep 0):\nLocation (0.50, 8.00) is occupied\n"
          "Location (0.00, 13.00) is not occupied\nLocation (60.00, 0.00) is outside the occupancy grid\n"
          "Location (-10.10, -10.10) has unknown occupancy")
# at 2.0 s A's box is centred 12 m ahead: (0, 13) is inside it, (0.5, 8) no longer
OCC_T4 = ("Occupancy at 2.00 s (timestep 4):\nLocation (0.50, 8.00) is not occupied\n"
          "Location (0.00, 13.00) is occupied\nLocation (60.00, 0.00) is outside the occupancy grid\n"
          "Location (-10.10, -10.10) is not occupied")
OCC_T0_JSON = [
    {"location": [0.5, 8.0], "occupied": True, "probability": 1.0},
    {"location": [0.0, 13.0], "occupied": False, "probability": 0.0},
    {"location": [60.0, 0.0], "occupied": None, "probability": None},
    {"location": [-10.1, -10.1], "occupied": None, "probability": None},
]

DRIVABLE_LOCATIONS = [[0.0, 10.0], [8.0, 10.0], [0.0, 80.0]]
DRIVABLE_TEXT = ("Drivable information:\nLocation (0.00, 10.00) is drivable\n"
                 "Location (8.00, 10.00) is not drivable\nLocation (0.00, 80.00) is outside the map")

# Straight ahead at 4 m/s (waypoint i at 0.5 i s, 2 i m) into car A, which goes 2 m/s.
# Ego box 4.084 x 1.85 grown by the 1.0 m margin: half length 3.042.
#   1.0 s: ego 4 m, A 10 m: gap 10 - 2.25 - 4 - 2.042 = 1.708 > 1        -> clear
#   1.5 s: ego 6 m, A 11 m: gap 0.708 < 1 -> car; A's cells (centres 9.25 ..) beyond 9.042
#   2.0 s: ego 8 m, A 12 m: overlap -> car, and cells 10.25, 10.75 are under the grown box
#   2.5 s, 3.0 s: beyond the forecast, the last frame (2.0 s) is held -> both
COLLIDE_TRAJ = [[0.0, 2.0 * i] for i in range(1, 7)]
COLLIDE_TEXT = ("Waypoint 3 (0.00, 6.00) at 1.50 s collides with car (id 0)\n"
                "Waypoint 4 (0.00, 8.00) at 2.00 s collides with occupied space, car (id 0)\n"
                "Waypoint 5 (0.00, 10.00) at 2.50 s collides with occupied space, car (id 0)\n"
                "Waypoint 6 (0.00, 12.00) at 3.00 s collides with occupied space, car (id 0)")
COLLIDE_FLAGS = [False, False, True, True, True, True]
# Creeping 0.1 m per step: A's nearest point (5.75 m) stays far beyond the margin.
CLEAR_TRAJ = [[0.0, 0.1 * i] for i in range(1, 7)]
CLEAR_TEXT = "No collision: the planned trajectory keeps the 1.00 m safety margin."

MODULES = ["detection", "prediction", "occupancy", "map"]
TOOLS_BY_MODULE = {
    "detection": ["get_leading_object_detection", "get_surrounding_object_detections",
                  "get_front_object_detections", "get_object_detections_in_range",
                  "get_all_object_detections"],
    "prediction": ["get_leading_object_future_trajectory", "get_future_trajectories_for_specific_objects",
                   "get_future_trajectories_in_range", "get_future_waypoint_of_specific_objects_at_timestep",
                   "get_all_future_trajectories"],
    "occupancy": ["get_occupancy_at_locations_for_timestep", "check_collision_for_planned_trajectory"],
    "map": ["get_drivable_at_locations", "check_drivable_of_planned_trajectory",
            "get_lane_category_at_locations", "get_distance_to_shoulder_at_locations",
            "get_current_shoulder", "get_distance_to_lane_divider_at_locations",
            "get_current_lane_divider", "get_nearest_pedestrian_crossing"],
}
