"""Recording an episode as rosbag2 bags (``--record``): a scenario bag in the contract of
docs/bags.md (perception, odometry, the ground truth, the SceneFrame; log time = stamp),
replayable with ``bag_player --lockstep``, and beside it a bag of the planner's answers,
so ``agent_driver eval --scenario .../scenario --plans planner=.../plans`` scores it.

The ground truth comes from what then happened in the simulator: the ego's driven 3 s and
the other vehicles' true boxes at 0.5 ... 3.0 s, in base_link of each keyframe. Keyframes
in the last 3 s of an episode have no complete future and carry no ground truth.
"""

from __future__ import annotations

from pathlib import Path

from .perception import box_corners, rasterise_boxes

GT_STEPS = 6
GT_DT = 0.5
#: (topic, type) of what a scenario bag holds, in the order of docs/bags.md.
SCENARIO_TOPICS = [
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
PLAN_TOPICS = [
    ("/agent_driver/plan", "agent_driver_msgs/msg/PlanResult"),
    ("/planning/trajectory", "autoware_planning_msgs/msg/Trajectory"),
    ("/agent_driver/trace", "agent_driver_msgs/msg/ReasoningTrace"),
]
#: keyframe_messages' keys -> scenario topics
KEY_TOPIC = {"odom": 0, "accel": 1, "goal": 2, "det": 3, "pred": 4, "occ": 5, "map": 6, "scene": 10}


def typestore():
    """rosbags' Jazzy types plus our interface packages' (their .msg files, found through
    the ament index as any ROS 2 tool finds them)."""
    from ament_index_python.packages import get_package_share_directory
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for pkg in ("agent_driver_msgs", "autoware_perception_msgs", "autoware_planning_msgs"):
        for f in sorted((Path(get_package_share_directory(pkg)) / "msg").glob("*.msg")):
            types.update(get_types_from_msg(f.read_text(), f"{pkg}/msg/{f.stem}"))
    store.register(types)
    return store


def ground_truth(kfs: list, k: int, grid):
    """(ego_future Path, vehicles OccupancyForecast, pedestrians OccupancyForecast) of
    keyframe k from what happened next, or None without a complete 3 s future."""
    from agent_driver_msgs.msg import OccupancyForecast
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    from .messages import grid_msg, header, pose

    if k + GT_STEPS >= len(kfs):
        return None
    kf = kfs[k][0]
    origin, s = kf.ego, kf.stamp_ns
    future = PathMsg(header=header(s, "base_link"))
    vehicles, empty = [], []
    for j in range(1, GT_STEPS + 1):
        later = kfs[k + j][0]
        x, y = origin.to_local(later.ego.x, later.ego.y)
        t = s + int(round(j * GT_DT * 1e9))
        future.poses.append(PoseStamped(header=header(t, "base_link"),
                                        pose=pose(x, y, origin.local_yaw(later.ego.yaw))))
        boxes = []
        for vx, vy, vyaw, length, width in later.truth:
            bx, by = origin.to_local(vx, vy)
            boxes.append((box_corners(bx, by, origin.local_yaw(vyaw), length, width), 100))
        vehicles.append(grid_msg(grid, s, rasterise_boxes(grid, boxes)))
        empty.append(grid_msg(grid, s, rasterise_boxes(grid, [])))
    times = [j * GT_DT for j in range(1, GT_STEPS + 1)]
    veh = OccupancyForecast(header=header(s, "base_link"), frame_times=times, frames=vehicles)
    ped = OccupancyForecast(header=header(s, "base_link"), frame_times=times, frames=empty)
    return future, veh, ped


def write_episode_bags(directory: Path, kfs: list, answers: dict, grid) -> None:
    """``directory/scenario`` and (when there are answers) ``directory/plans``: rosbag2
    MCAP bags. ``kfs``: (Keyframe, Reply) pairs in order; ``answers``: stamp ->
    (PlanResult, Trajectory | None, ReasoningTrace | None) as the graph sent them."""
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer

    from .messages import keyframe_messages

    store = typestore()
    directory.mkdir(parents=True, exist_ok=True)
    with Writer(directory / "scenario", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = [w.add_connection(t, ty, typestore=store) for t, ty in SCENARIO_TOPICS]
        for k, (kf, _reply) in enumerate(kfs):
            msgs = dict(keyframe_messages(kf, grid))
            gt = ground_truth(kfs, k, grid)
            out = {KEY_TOPIC[key]: m for key, m in msgs.items()}
            if gt is not None:
                out[7], out[8], out[9] = gt
            for i in sorted(out):
                w.write(conns[i], kf.stamp_ns, serialize_message(out[i]))
    if not answers:
        return
    with Writer(directory / "plans", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = [w.add_connection(t, ty, typestore=store) for t, ty in PLAN_TOPICS]
        for stamp in sorted(answers):
            for conn, msg in zip(conns, answers[stamp]):
                if msg is not None:
                    w.write(conn, stamp, serialize_message(msg))
