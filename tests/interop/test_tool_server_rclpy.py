"""tool_server end to end with real ROS 2 Jazzy rclpy (rmw_fastrtps_cpp) as the perception node.

rclpy publishes the scene of peers/world_scene.py (Autoware DetectedObjects in `map` with
Odometry, PredictedObjects, an OccupancyForecast and a BevMap, at two stamps) to our four
adapter nodes, which feed tool_server; then it calls `/agent_driver/call_tool` and
`/agent_driver/list_tools` (Fast DDS / Enhanced service mapping) and compares the text and
JSON with the answers worked out by hand in world_scene.py. Also: the bounded wait for a
frame that arrives late, a stamp never published, unknown function, bad JSON, too many
locations.
"""

import array
import json
import math
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, PoseWithCovariance, Quaternion, Vector3
from nav_msgs.msg import MapMetaData, OccupancyGrid, Odometry
from std_msgs.msg import Header
from agent_driver_msgs.msg import BevMap, MapLayer, OccupancyForecast, WorldDetections
from agent_driver_msgs.srv import CallTool, ListTools
from autoware_perception_msgs.msg import (
    DetectedObject, DetectedObjectKinematics, DetectedObjects, ObjectClassification, PredictedObject,
    PredictedObjectKinematics, PredictedObjects, PredictedPath, Shape,
)

from peers import world_scene as sc
from peers.agent_nodes import describe, start_world_graph

QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                 history=HistoryPolicy.KEEP_LAST, depth=10)
# generous: on a loaded 2-core machine the rclpy -> adapter -> tool_server path of a
# debug build can take more than a second
FRAME_WAIT_MS = 4000


# ---------------------------------------------------------------------------- scene -> rclpy


def stamp(s):
    return Time(sec=s[0], nanosec=s[1])


def yaw_quat(yaw):
    return Quaternion(z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def odometry(s):
    return Odometry(
        header=Header(stamp=stamp(s), frame_id="map"), child_frame_id="base_link",
        pose=PoseWithCovariance(pose=Pose(position=Point(x=sc.EGO_MAP[0], y=sc.EGO_MAP[1]),
                                          orientation=yaw_quat(sc.EGO_YAW))),
    )


def shape(obj):
    length, width, height = obj["dims"]
    if obj.get("cylinder"):
        return Shape(type=Shape.CYLINDER, dimensions=_vec(length, length, height))
    return Shape(type=Shape.BOUNDING_BOX, dimensions=_vec(length, width, height))


def _vec(x, y, z):
    return Vector3(x=float(x), y=float(y), z=float(z))


def detections(s):
    objects = []
    for obj in sc.OBJECTS:
        x, y = sc.object_map_position(obj, s)
        objects.append(DetectedObject(
            existence_probability=0.9,
            classification=[ObjectClassification(label=obj["label"], probability=0.8),
                            ObjectClassification(label=0, probability=0.2)],
            kinematics=DetectedObjectKinematics(
                pose_with_covariance=PoseWithCovariance(
                    pose=Pose(position=Point(x=x, y=y, z=0.5), orientation=yaw_quat(obj["map_yaw"]))),
                orientation_availability=DetectedObjectKinematics.AVAILABLE,
            ),
            shape=shape(obj),
        ))
    return DetectedObjects(header=Header(stamp=stamp(s), frame_id="map"), objects=objects)


def predictions(s):
    objects = []
    for obj in sc.OBJECTS:
        x0, y0 = sc.text_to_base(sc.A_TEXT_AT[s] if obj["name"] == "A" else obj["text"])
        paths = []
        for points, step, confidence in sc.predicted_paths(obj, s):
            paths.append(PredictedPath(
                path=[Pose(position=Point(x=px, y=py), orientation=yaw_quat(0.0)) for px, py in points],
                time_step=Duration(sec=int(step), nanosec=int(round((step % 1) * 1e9))),
                confidence=confidence,
            ))
        objects.append(PredictedObject(
            existence_probability=0.9,
            classification=[ObjectClassification(label=obj["label"], probability=1.0)],
            kinematics=PredictedObjectKinematics(
                initial_pose_with_covariance=PoseWithCovariance(
                    pose=Pose(position=Point(x=x0, y=y0), orientation=yaw_quat(0.0))),
                predicted_paths=paths,
            ),
            shape=shape(obj),
        ))
    return PredictedObjects(header=Header(stamp=stamp(s), frame_id="base_link"), objects=objects)


def grid(data, s):
    info = MapMetaData(resolution=sc.RES, width=sc.GRID_W, height=sc.GRID_H,
                       origin=Pose(position=Point(x=sc.ORIGIN[0], y=sc.ORIGIN[1]), orientation=yaw_quat(0.0)))
    return OccupancyGrid(header=Header(stamp=stamp(s), frame_id="base_link"), info=info,
                         data=array.array("b", data.tobytes()))


def forecast(s):
    return OccupancyForecast(header=Header(stamp=stamp(s), frame_id="base_link"),
                             frame_times=sc.FORECAST_TIMES, frames=[grid(f, s) for f in sc.occupancy_frames()])


def bev_map(s):
    return BevMap(header=Header(stamp=stamp(s), frame_id="base_link"),
                  layers=[MapLayer(name=n, grid=grid(d, s)) for n, d in sc.map_layers()])


# ---------------------------------------------------------------------------- the peer


class Perception:
    """rclpy node publishing the scene and calling tool_server."""

    def __init__(self, context, procs):
        self.procs = procs
        self.node = rclpy.create_node("perception_peer", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        n = self.node
        self.pubs = {
            "odom": n.create_publisher(Odometry, "/localization/kinematic_state", QOS),
            "det": n.create_publisher(DetectedObjects, "/perception/object_recognition/detection/objects", QOS),
            "pred": n.create_publisher(PredictedObjects, "/perception/object_recognition/objects", QOS),
            "occ": n.create_publisher(OccupancyForecast, "/perception/occupancy/forecast", QOS),
            "map": n.create_publisher(BevMap, "/perception/map/bev", QOS),
        }
        self.world = []
        n.create_subscription(WorldDetections, "/agent_driver/world/detections", self.world.append, QOS)
        self.call_tool = n.create_client(CallTool, "/agent_driver/call_tool")
        self.list_tools = n.create_client(ListTools, "/agent_driver/list_tools")
        self.cache = {}

    def messages(self, s):
        if s not in self.cache:
            self.cache[s] = [("odom", odometry(s)), ("det", detections(s)), ("pred", predictions(s)),
                             ("occ", forecast(s)), ("map", bev_map(s))]
        return self.cache[s]

    def publish(self, s):
        for key, msg in self.messages(s):
            self.pubs[key].publish(msg)

    def spin_until(self, cond, timeout, what):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return
            self.executor.spin_once(timeout_sec=0.02)
        if not cond():
            raise AssertionError(f"timed out after {timeout} s waiting for {what}\n{describe(self.procs)}")

    def call_async(self, s, function, args):
        request = CallTool.Request(frame_stamp=stamp(s), function_name=function,
                                   arguments_json=args if isinstance(args, str) else json.dumps(args))
        return self.call_tool.call_async(request)

    def call(self, s, function, args="{}", timeout=15.0):
        assert self.call_tool.wait_for_service(timeout_sec=15.0), describe(self.procs)
        future = self.call_async(s, function, args)
        self.spin_until(future.done, timeout, f"CallTool {function}")
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def world(rclpy_context, spawn, interface_packages):
    procs = start_world_graph(spawn, frame_wait_ms=FRAME_WAIT_MS)
    peer = Perception(rclpy_context, procs)
    # Every adapter subscription matched before the first frame (early samples are lost).
    peer.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in peer.pubs.values()), 60,
                    "the adapters to subscribe")
    probes = [
        ("get_all_object_detections", "{}"),
        ("get_all_future_trajectories", "{}"),
        ("get_occupancy_at_locations_for_timestep", {"locations": [[0, 0]], "timestep": 0}),
        ("get_drivable_at_locations", {"locations": [[0, 0]]}),
    ]
    # Keep sending both stamps until tool_server holds every part of both (the adapter ->
    # tool_server links may match after our first messages). A probe for a missing part
    # waits in tool_server for it, so the sending goes on while each probe is in flight.
    deadline = time.monotonic() + 90
    for s in (sc.S1, sc.S2):
        for function, args in probes:
            while True:
                assert time.monotonic() < deadline, f"{function} never answered for {s}\n{describe(procs)}"
                assert peer.call_tool.wait_for_service(timeout_sec=15.0), describe(procs)
                future = peer.call_async(s, function, args)
                next_pub = 0.0
                while not future.done() and time.monotonic() < deadline:
                    if time.monotonic() >= next_pub:
                        peer.publish(sc.S1)
                        peer.publish(sc.S2)
                        next_pub = time.monotonic() + 0.3
                    peer.executor.spin_once(timeout_sec=0.02)
                r = future.result()
                # detections also need their objects (converted with the odometry of
                # their stamp, not dropped for want of it)
                if r is not None and r.ok and " available for this frame" not in r.text \
                        and not (function == "get_all_object_detections" and r.text.startswith("None:")):
                    break
    yield peer
    peer.close()


# ---------------------------------------------------------------------------- tests


def test_adapter_output_in_base_link(world):
    """detection_adapter turned the map-frame boxes into base_link with the odometry pose."""
    world.spin_until(lambda: any(m.header.stamp == stamp(sc.S1) for m in world.world), 10,
                     "WorldDetections of S1")
    msg = [m for m in world.world if m.header.stamp == stamp(sc.S1)][-1]
    got = [(o.id, o.category, round(o.position.x, 6), round(o.position.y, 6)) for o in msg.objects]
    want = [(i, {1: "car", 2: "truck", 7: "pedestrian"}[o["label"]], *(round(v, 6) for v in sc.text_to_base(
        sc.A_TEXT_AT[sc.S1] if o["name"] == "A" else o["text"]))) for i, o in enumerate(sc.OBJECTS)]
    assert got == want
    assert msg.header.frame_id == "base_link"


def test_detection_tools_per_stamp(world):
    r = world.call(sc.S1, "get_leading_object_detection")
    assert (r.ok, r.error, r.text) == (True, "", sc.LEADING_S1)
    objects = json.loads(r.result_json)["objects"]
    assert [(o["id"], o["category"], o["position"], o["size"]) for o in objects] == [
        (0, "car", [0.5, 8.0], [1.9, 4.5])]
    # the same call on the other stamp sees that stamp's frame: car A is 12 m ahead there
    r = world.call(sc.S2, "get_leading_object_detection")
    assert (r.ok, r.text, json.loads(r.result_json)) == (True, sc.LEADING_S2, {"objects": []})
    r = world.call(sc.S1, "get_front_object_detections")
    assert (r.ok, r.text) == (True, sc.FRONT_S1)
    assert [o["id"] for o in json.loads(r.result_json)["objects"]] == [0, 1]


def test_prediction_waypoints(world):
    r = world.call(sc.S1, "get_future_waypoint_of_specific_objects_at_timestep", sc.WAYPOINTS_ARGS)
    assert (r.ok, r.text) == (True, sc.WAYPOINTS_S1), r.error
    j = json.loads(r.result_json)
    assert j["unknown_ids"] == [7] and j["time"] == 1.0
    assert [o["waypoint"] for o in j["objects"]] == [[0.5, 10.0], [-4.0, 16.0]]


def test_occupancy_at_locations(world):
    r = world.call(sc.S1, "get_occupancy_at_locations_for_timestep", {"locations": sc.OCC_LOCATIONS, "timestep": 0})
    assert (r.ok, r.text) == (True, sc.OCC_T0), r.error
    j = json.loads(r.result_json)
    assert (j["time"], j["timestep"], j["locations"]) == (0.0, 0, sc.OCC_T0_JSON)
    r = world.call(sc.S1, "get_occupancy_at_locations_for_timestep", {"locations": sc.OCC_LOCATIONS, "timestep": 4})
    assert (r.ok, r.text) == (True, sc.OCC_T4), r.error


def test_drivable_at_locations(world):
    r = world.call(sc.S2, "get_drivable_at_locations", {"locations": sc.DRIVABLE_LOCATIONS})
    assert (r.ok, r.text) == (True, sc.DRIVABLE_TEXT), r.error
    assert [x["drivable"] for x in json.loads(r.result_json)["locations"]] == [True, False, None]


def test_collision_check(world):
    r = world.call(sc.S1, "check_collision_for_planned_trajectory", {"trajectory": sc.COLLIDE_TRAJ})
    assert (r.ok, r.text) == (True, sc.COLLIDE_TEXT), r.error
    j = json.loads(r.result_json)
    assert j["collides"] is True and (j["occupancy_checked"], j["objects_checked"]) == (True, True)
    assert [s["collides"] for s in j["steps"]] == sc.COLLIDE_FLAGS
    assert [s["objects"] for s in j["steps"]] == [[], [], [0], [0], [0], [0]]
    assert [s["occupied_cells"] > 0 for s in j["steps"]] == [False, False, False, True, True, True]
    r = world.call(sc.S1, "check_collision_for_planned_trajectory", {"trajectory": sc.CLEAR_TRAJ})
    assert (r.ok, r.text, json.loads(r.result_json)["collides"]) == (True, sc.CLEAR_TEXT, False)


def test_bad_requests_are_ok_false_with_a_reason(world):
    r = world.call(sc.S1, "get_leading_vehicle")
    assert r.ok is False and r.text == "" and r.result_json == ""
    assert r.error.startswith("unknown function 'get_leading_vehicle'; available functions: ")
    assert "get_leading_object_detection" in r.error
    r = world.call(sc.S1, "get_drivable_at_locations", '{"locations": [[0, 1]')
    assert r.ok is False and r.error.startswith("arguments of get_drivable_at_locations are not a valid JSON object")
    r = world.call(sc.S1, "get_drivable_at_locations", {"locations": [[0.0, float(i)] for i in range(51)]})
    assert r.ok is False
    assert r.error == ("argument 'locations' of get_drivable_at_locations has 51 items, at most 50 are allowed; "
                       "split the call")
    r = world.call(sc.S1, "get_occupancy_at_locations_for_timestep", {"locations": [[0, 0]]})
    assert r.ok is False and "needs the argument 'timestep'" in r.error


def test_stamp_never_published_fails_after_the_bounded_wait(world):
    t0 = time.monotonic()
    r = world.call(sc.S_NEVER, "get_leading_object_detection")
    waited = time.monotonic() - t0
    assert r.ok is False and r.text == ""
    assert r.error == (
        f"no perception frame with stamp {sc.S_NEVER[0]}.{sc.S_NEVER[1]:09d} has arrived (waited "
        f"{FRAME_WAIT_MS} ms; the 2 held frames span {sc.S1[0]}.{sc.S1[1]:09d} .. {sc.S2[0]}.{sc.S2[1]:09d}); "
        f"call again with frame_stamp {sc.S2[0]}.{sc.S2[1]:09d}, the newest frame"
    ), r.error
    # (how long it waited is a figure, not a check; printed for the log)
    print(f"never-published stamp answered after {waited:.3f} s (frame_wait_ms {FRAME_WAIT_MS})")


def test_frame_arriving_during_the_wait_is_answered(world):
    assert world.call_tool.wait_for_service(timeout_sec=10)
    future = world.call_async(sc.S_LATE, "get_leading_object_detection", "{}")
    # the call is in flight; the frame comes 0.3 s later, within frame_wait_ms
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        world.executor.spin_once(timeout_sec=0.02)
    assert not future.done(), "answered before its frame was published"
    # sent again every 0.3 s until answered (each copy replaces the same stamp's part)
    deadline = time.monotonic() + 15
    while not future.done() and time.monotonic() < deadline:
        for key, msg in world.messages(sc.S_LATE):
            if key in ("odom", "det"):
                world.pubs[key].publish(msg)
        end = time.monotonic() + 0.3
        while not future.done() and time.monotonic() < end:
            world.executor.spin_once(timeout_sec=0.02)
    assert future.done(), "no answer for the late frame"
    r = future.result()
    assert (r.ok, r.text) == (True, sc.LEADING_S1), r.error


def test_list_tools_grouped_by_module(world):
    assert world.list_tools.wait_for_service(timeout_sec=10)
    for module in ["", *sc.MODULES, "lidar"]:
        future = world.list_tools.call_async(ListTools.Request(module=module))
        world.spin_until(future.done, 10, f"ListTools {module!r}")
        r = future.result()
        assert list(r.modules) == sc.MODULES
        tools = json.loads(r.tools_json)
        names = [t["function"]["name"] for t in tools]
        if module == "":
            assert names == [n for m in sc.MODULES for n in sc.TOOLS_BY_MODULE[m]]
        elif module == "lidar":
            assert names == []
        else:
            assert names == sc.TOOLS_BY_MODULE[module]
        for t in tools:
            assert t["type"] == "function"
            params = t["function"]["parameters"]
            assert params["type"] == "object" and params["additionalProperties"] is False
            assert set(params["required"]) == set(params["properties"])
    future = world.list_tools.call_async(ListTools.Request(module="map"))
    world.spin_until(future.done, 10, "ListTools map")
    drivable = json.loads(future.result().tools_json)[0]["function"]
    assert drivable["name"] == "get_drivable_at_locations"
    locations = drivable["parameters"]["properties"]["locations"]
    assert (locations["type"], locations["maxItems"], locations["items"]["maxItems"]) == ("array", 50, 2)
