"""tool_server end to end with Python `cyclonedds` as the perception node, rmw_cyclonedds-style.

Our adapters and tool_server run with RMW_IMPLEMENTATION=rmw_cyclonedds_cpp (Cyclone service
mapping). The peer publishes the scene of peers/world_scene.py with hand-typed types
(peers/cyclone_agent_types.py), then calls CallTool and ListTools with the rmw_cyclonedds
request header and compares the answers with the hand-computed texts, as
test_tool_server_rclpy.py does with rclpy.
"""

import json
import math
import os
import time

import pytest
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic

import cyclone_types as ct
from peers import cyclone_agent_types as at
from peers import world_scene as sc
from peers.agent_nodes import describe, start_world_graph
from peers.cyclone_peer import CYCLONE_XML, ROS_QOS, ServiceClient, wait_until

# generous: a loaded 2-core machine with debug builds can take a second per hop
FRAME_WAIT_MS = 4000


@pytest.fixture(scope="module", autouse=True)
def cyclone_loopback_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cyclone") / "cyclonedds.xml"
    path.write_text(CYCLONE_XML)
    old = os.environ.get("CYCLONEDDS_URI")
    os.environ["CYCLONEDDS_URI"] = path.as_uri()
    yield
    if old is None:
        os.environ.pop("CYCLONEDDS_URI", None)
    else:
        os.environ["CYCLONEDDS_URI"] = old


# ---------------------------------------------------------------------------- scene -> cyclone


def stamp(s):
    return ct.Time(sec=s[0], nanosec=s[1])


def yaw_quat(yaw):
    return ct.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def pose(x, y, yaw=0.0, z=0.0):
    return ct.Pose(position=ct.Point(x=x, y=y, z=z), orientation=yaw_quat(yaw))


def shape(obj):
    length, width, height = obj["dims"]
    if obj.get("cylinder"):
        return at.Shape(type=1, dimensions=ct.Vector3(x=length, y=length, z=height))
    return at.Shape(type=0, dimensions=ct.Vector3(x=length, y=width, z=height))


def messages(s):
    header = lambda frame: ct.Header(stamp=stamp(s), frame_id=frame)  # noqa: E731
    odom = ct.Odometry(header=header("map"), child_frame_id="base_link",
                       pose=ct.PoseWithCovariance(pose=pose(*sc.EGO_MAP, sc.EGO_YAW)))
    det = at.DetectedObjects(header=header("map"), objects=[
        at.DetectedObject(
            existence_probability=0.9,
            classification=[at.ObjectClassification(label=o["label"], probability=0.8)],
            kinematics=at.DetectedObjectKinematics(
                pose_with_covariance=ct.PoseWithCovariance(pose=pose(*sc.object_map_position(o, s), o["map_yaw"])),
                orientation_availability=2),
            shape=shape(o),
        ) for o in sc.OBJECTS])
    pred_objects = []
    for o in sc.OBJECTS:
        x0, y0 = sc.text_to_base(sc.A_TEXT_AT[s] if o["name"] == "A" else o["text"])
        paths = [at.PredictedPath(path=[pose(px, py) for px, py in points],
                                  time_step=ct.Duration(sec=int(step), nanosec=int(round((step % 1) * 1e9))),
                                  confidence=conf)
                 for points, step, conf in sc.predicted_paths(o, s)]
        pred_objects.append(at.PredictedObject(
            object_id=at.UUID(uuid=list(range(16))), existence_probability=0.9,
            classification=[at.ObjectClassification(label=o["label"], probability=1.0)],
            kinematics=at.PredictedObjectKinematics(
                initial_pose_with_covariance=ct.PoseWithCovariance(pose=pose(x0, y0)), predicted_paths=paths),
            shape=shape(o)))
    pred = at.PredictedObjects(header=header("base_link"), objects=pred_objects)

    def grid(data):
        info = at.MapMetaData(resolution=sc.RES, width=sc.GRID_W, height=sc.GRID_H,
                              origin=pose(sc.ORIGIN[0], sc.ORIGIN[1]))
        return at.OccupancyGrid(header=header("base_link"), info=info, data=data.tolist())

    occ = at.OccupancyForecast(header=header("base_link"), frame_times=sc.FORECAST_TIMES,
                               frames=[grid(f) for f in sc.occupancy_frames()])
    bev = at.BevMap(header=header("base_link"), layers=[at.MapLayer(name=n, grid=grid(d)) for n, d in sc.map_layers()])
    return {"odom": odom, "det": det, "pred": pred, "occ": occ, "map": bev}


TOPICS = {
    "odom": ("/localization/kinematic_state", ct.Odometry),
    "det": ("/perception/object_recognition/detection/objects", at.DetectedObjects),
    "pred": ("/perception/object_recognition/objects", at.PredictedObjects),
    "occ": ("/perception/occupancy/forecast", at.OccupancyForecast),
    "map": ("/perception/map/bev", at.BevMap),
}


@pytest.fixture
def world(ros_domain_id, spawn):
    procs = start_world_graph(spawn, rmw="rmw_cyclonedds_cpp", frame_wait_ms=FRAME_WAIT_MS)
    dp = DomainParticipant(ros_domain_id)
    writers = {k: DataWriter(dp, Topic(dp, f"rt{name}", ty), qos=ROS_QOS) for k, (name, ty) in TOPICS.items()}
    wait_until(lambda: all(w.get_publication_matched_status().current_count >= 1 for w in writers.values()), 60,
               "the adapters to match", lambda: describe(procs))
    tools = ServiceClient(dp, "/agent_driver/call_tool", at.CallTool_Request, at.CallTool_Response)
    lister = ServiceClient(dp, "/agent_driver/list_tools", at.ListTools_Request, at.ListTools_Response)
    scene = {s: messages(s) for s in (sc.S1, sc.S2, sc.S_LATE)}

    class Peer:
        def publish(self, s, keys=TOPICS):
            for k in keys:
                writers[k].write(scene[s][k])
                if k != "odom":
                    time.sleep(0.02)   # pace the 360 kB frames (RustDDS repair storms on bursts)

        def call(self, s, function, args="{}", timeout=10.0):
            return tools.call(timeout=timeout, diag=lambda: describe(procs), frame_stamp=stamp(s),
                              function_name=function,
                              arguments_json=args if isinstance(args, str) else json.dumps(args))

        def list(self, module):
            return lister.call(diag=lambda: describe(procs), module=module)

    peer = Peer()
    peer.tools = tools
    held = set()
    probes = [("det", "get_all_object_detections", "{}"), ("pred", "get_all_future_trajectories", "{}"),
              ("occ", "get_occupancy_at_locations_for_timestep", {"locations": [[0, 0]], "timestep": 0}),
              ("map", "get_drivable_at_locations", {"locations": [[0, 0]]})]
    deadline = time.monotonic() + 90
    while len(held) < 8:
        assert time.monotonic() < deadline, f"frames never complete: {held}\n{describe(procs)}"
        for s in (sc.S1, sc.S2):
            peer.publish(s)
        time.sleep(0.3)
        for s in (sc.S1, sc.S2):
            for key, function, args in probes:
                if (s, key) not in held:
                    r = peer.call(s, function, args)
                    # a frame counts once its part is in; detections also need their
                    # objects (converted with the odometry of their stamp, not dropped)
                    if r.ok and " available for this frame" not in r.text \
                            and not (key == "det" and r.text.startswith("None:")):
                        held.add((s, key))
    yield peer
    dp.__del__()


def test_tools_over_cyclone(world):
    r = world.call(sc.S1, "get_leading_object_detection")
    assert (r.ok, r.text) == (True, sc.LEADING_S1), r.error
    r = world.call(sc.S2, "get_leading_object_detection")
    assert (r.ok, r.text) == (True, sc.LEADING_S2), r.error
    r = world.call(sc.S1, "get_front_object_detections")
    assert (r.ok, r.text) == (True, sc.FRONT_S1), r.error
    r = world.call(sc.S1, "get_future_waypoint_of_specific_objects_at_timestep", sc.WAYPOINTS_ARGS)
    assert (r.ok, r.text) == (True, sc.WAYPOINTS_S1), r.error
    r = world.call(sc.S1, "get_occupancy_at_locations_for_timestep", {"locations": sc.OCC_LOCATIONS, "timestep": 0})
    assert (r.ok, r.text) == (True, sc.OCC_T0), r.error
    assert json.loads(r.result_json)["locations"] == sc.OCC_T0_JSON
    r = world.call(sc.S2, "get_drivable_at_locations", {"locations": sc.DRIVABLE_LOCATIONS})
    assert (r.ok, r.text) == (True, sc.DRIVABLE_TEXT), r.error
    r = world.call(sc.S1, "check_collision_for_planned_trajectory", {"trajectory": sc.COLLIDE_TRAJ})
    assert (r.ok, r.text) == (True, sc.COLLIDE_TEXT), r.error
    assert [s["collides"] for s in json.loads(r.result_json)["steps"]] == sc.COLLIDE_FLAGS


def test_errors_and_waits_over_cyclone(world):
    r = world.call(sc.S1, "get_leading_vehicle")
    assert r.ok is False and r.error.startswith("unknown function 'get_leading_vehicle'; available functions: ")
    r = world.call(sc.S1, "get_drivable_at_locations", "not json")
    assert r.ok is False and r.error.startswith("arguments of get_drivable_at_locations are not a valid JSON object")
    r = world.call(sc.S_NEVER, "get_current_shoulder")
    assert r.ok is False and r.error.startswith(
        f"no perception frame with stamp {sc.S_NEVER[0]}.{sc.S_NEVER[1]:09d} has arrived (waited {FRAME_WAIT_MS} ms;")
    # a call waiting for its frame is answered when the frame comes within frame_wait_ms
    seq = world.tools.send(frame_stamp=stamp(sc.S_LATE), function_name="get_leading_object_detection",
                           arguments_json="{}")
    time.sleep(0.2)
    world.publish(sc.S_LATE, keys=["odom", "det"])
    r = world.tools.receive(seq, timeout=15.0)
    assert (r.ok, r.text) == (True, sc.LEADING_S1), r.error


def test_list_tools_over_cyclone(world):
    for module in ["", *sc.MODULES]:
        r = world.list(module)
        assert list(r.modules) == sc.MODULES
        names = [t["function"]["name"] for t in json.loads(r.tools_json)]
        want = [n for m in sc.MODULES for n in sc.TOOLS_BY_MODULE[m]] if module == "" else sc.TOOLS_BY_MODULE[module]
        assert names == want
