"""ROS messages of what the bridge publishes and records, built from plain keyframes (the
contracts of docs/bags.md). rclpy's message packages are imported where they are used, so
importing this module needs none of them."""

from __future__ import annotations

import array

def stamp(stamp_ns: int):
    """builtin_interfaces/Time of nanoseconds since the epoch."""
    from builtin_interfaces.msg import Time

    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def header(stamp_ns: int, frame: str):
    """std_msgs/Header."""
    from std_msgs.msg import Header

    return Header(stamp=stamp(stamp_ns), frame_id=frame)


def pose(x: float, y: float, yaw: float, z: float = 0.0):
    """geometry_msgs/Pose at (x, y, z) turned by yaw."""
    from geometry_msgs.msg import Point, Pose, Quaternion

    from .frames import yaw_to_quaternion

    qx, qy, qz, qw = yaw_to_quaternion(yaw)
    return Pose(position=Point(x=float(x), y=float(y), z=float(z)),
                orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def grid_msg(grid, stamp_ns: int, data):
    """nav_msgs/OccupancyGrid of int8 ``data`` (rows along y) on a ``perception.GridSpec``."""
    import numpy as np
    from nav_msgs.msg import MapMetaData, OccupancyGrid

    info = MapMetaData(resolution=float(grid.resolution), width=grid.width, height=grid.height,
                       origin=pose(grid.x_min, grid.y_min, 0.0))
    info.map_load_time = stamp(stamp_ns)
    return OccupancyGrid(header=header(stamp_ns, "base_link"), info=info,
                         data=array.array("b", np.ascontiguousarray(data, dtype=np.int8).tobytes()))


def keyframe_messages(kf, grid) -> list:
    """(topic key, message) pairs of one keyframe (an ``episode.Keyframe``, on a
    ``perception.GridSpec``), in docs/bags.md's order."""
    from .perception import FORECAST_TIMES, PREDICTION_DT
    from agent_driver_msgs.msg import BevMap, MapLayer, MissionGoal, OccupancyForecast, SceneFrame
    from autoware_perception_msgs.msg import (
        DetectedObject, DetectedObjects, ObjectClassification, PredictedObject,
        PredictedObjects, PredictedPath, Shape)
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import AccelWithCovarianceStamped, Vector3
    from nav_msgs.msg import Odometry
    from unique_identifier_msgs.msg import UUID

    s = kf.stamp_ns
    odom = Odometry(header=header(s, "map"), child_frame_id="base_link")
    odom.pose.pose = pose(kf.ego.x, kf.ego.y, kf.ego.yaw)
    odom.twist.twist.linear.x = float(kf.speed)
    odom.twist.twist.angular.z = float(kf.yaw_rate)
    accel = AccelWithCovarianceStamped(header=header(s, "base_link"))
    accel.accel.accel.linear.x = float(kf.acceleration)
    goal = MissionGoal(header=header(s, "base_link"), command=MissionGoal.FORWARD)

    labels = {"car": ObjectClassification.CAR, "truck": ObjectClassification.TRUCK}
    det = DetectedObjects(header=header(s, "base_link"))
    pred = PredictedObjects(header=header(s, "base_link"))
    for f in kf.perception.forecasts:
        b = f.box
        cls = [ObjectClassification(label=labels.get(b.label, ObjectClassification.UNKNOWN),
                                    probability=0.9)]
        shape = Shape(type=Shape.BOUNDING_BOX,
                      dimensions=Vector3(x=float(b.length), y=float(b.width), z=float(b.height)))
        o = DetectedObject(existence_probability=float(b.existence), classification=cls, shape=shape)
        o.kinematics.pose_with_covariance.pose = pose(b.x, b.y, b.yaw, b.height / 2)
        o.kinematics.has_position_covariance = True
        cov = [0.0] * 36
        cov[0] = cov[7] = 0.01
        o.kinematics.pose_with_covariance.covariance = cov
        o.kinematics.orientation_availability = 2  # AVAILABLE
        o.kinematics.twist_with_covariance.twist.linear.x = float(b.speed)
        o.kinematics.has_twist = True
        det.objects.append(o)
        p = PredictedObject(object_id=UUID(uuid=list(int(b.object_id).to_bytes(16, "big"))),
                            existence_probability=float(b.existence), classification=cls, shape=shape)
        p.kinematics.initial_pose_with_covariance.pose = pose(b.x, b.y, b.yaw, b.height / 2)
        p.kinematics.initial_twist_with_covariance.twist.linear.x = float(b.speed)
        sec, ns = divmod(int(round(PREDICTION_DT * 1e9)), 1_000_000_000)
        p.kinematics.predicted_paths.append(PredictedPath(
            path=[pose(x, y, yaw, b.height / 2) for x, y, yaw in f.poses],
            time_step=Duration(sec=sec, nanosec=ns), confidence=float(f.confidence)))
        pred.objects.append(p)
    occ = OccupancyForecast(header=header(s, "base_link"), frame_times=list(FORECAST_TIMES),
                            frames=[grid_msg(grid, s, g) for g in kf.perception.occupancy])
    bev = BevMap(header=header(s, "base_link"),
                 layers=[MapLayer(name=n, grid=grid_msg(grid, s, g))
                         for n, g in kf.perception.layers.items()])
    scene = SceneFrame(header=header(s, "base_link"), scene_token=kf.scene_token,
                       frame_token=kf.frame_token, frame_index=kf.index)
    return [("odom", odom), ("accel", accel), ("goal", goal), ("det", det), ("pred", pred),
            ("occ", occ), ("map", bev), ("scene", scene)]
