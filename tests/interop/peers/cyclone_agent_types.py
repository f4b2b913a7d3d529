"""More hand-typed ROS 2 types for the Python `cyclonedds` peer (see cyclone_types.py for the
conventions): the perception inputs of the adapters (Autoware DetectedObjects and
PredictedObjects, nav_msgs/OccupancyGrid, agent_driver_msgs OccupancyForecast and BevMap),
and the CallTool / ListTools / QueryMemory / AddExperience services with the rmw_cyclonedds
request header. Written from the .msg/.srv files, not from our codegen.
"""

from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t

from cyclone_types import Duration, Header, Point, Pose, PoseWithCovariance, Time, TwistWithCovariance, Vector3


def _zeros(n):
    return field(default_factory=lambda: [0.0] * n)


def _empty():
    return field(default_factory=list)


# ---------------------------------------------------------------- geometry_msgs / nav_msgs


@dataclass
class Point32(IdlStruct, typename="geometry_msgs::msg::dds_::Point32_"):
    x: t.float32 = 0.0
    y: t.float32 = 0.0
    z: t.float32 = 0.0


@dataclass
class Polygon(IdlStruct, typename="geometry_msgs::msg::dds_::Polygon_"):
    points: t.sequence[Point32] = _empty()


@dataclass
class Accel(IdlStruct, typename="geometry_msgs::msg::dds_::Accel_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class AccelWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::AccelWithCovariance_"):
    accel: Accel = field(default_factory=Accel)
    covariance: t.array[t.float64, 36] = _zeros(36)


@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs::msg::dds_::MapMetaData_"):
    map_load_time: Time = field(default_factory=Time)
    resolution: t.float32 = 0.0
    width: t.uint32 = 0
    height: t.uint32 = 0
    origin: Pose = field(default_factory=Pose)


@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs::msg::dds_::OccupancyGrid_"):
    header: Header = field(default_factory=Header)
    info: MapMetaData = field(default_factory=MapMetaData)
    data: t.sequence[t.int8] = _empty()


# ---------------------------------------------------------------- autoware_perception_msgs


@dataclass
class UUID(IdlStruct, typename="unique_identifier_msgs::msg::dds_::UUID_"):
    uuid: t.array[t.uint8, 16] = field(default_factory=lambda: [0] * 16)


@dataclass
class ObjectClassification(IdlStruct, typename="autoware_perception_msgs::msg::dds_::ObjectClassification_"):
    label: t.uint8 = 0
    probability: t.float32 = 0.0


@dataclass
class Shape(IdlStruct, typename="autoware_perception_msgs::msg::dds_::Shape_"):
    type: t.uint8 = 0
    footprint: Polygon = field(default_factory=Polygon)
    dimensions: Vector3 = field(default_factory=Vector3)


@dataclass
class DetectedObjectKinematics(IdlStruct, typename="autoware_perception_msgs::msg::dds_::DetectedObjectKinematics_"):
    pose_with_covariance: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    has_position_covariance: bool = False
    orientation_availability: t.uint8 = 0
    twist_with_covariance: TwistWithCovariance = field(default_factory=TwistWithCovariance)
    has_twist: bool = False
    has_twist_covariance: bool = False


@dataclass
class DetectedObject(IdlStruct, typename="autoware_perception_msgs::msg::dds_::DetectedObject_"):
    existence_probability: t.float32 = 0.0
    classification: t.sequence[ObjectClassification] = _empty()
    kinematics: DetectedObjectKinematics = field(default_factory=DetectedObjectKinematics)
    shape: Shape = field(default_factory=Shape)


@dataclass
class DetectedObjects(IdlStruct, typename="autoware_perception_msgs::msg::dds_::DetectedObjects_"):
    header: Header = field(default_factory=Header)
    objects: t.sequence[DetectedObject] = _empty()


@dataclass
class PredictedPath(IdlStruct, typename="autoware_perception_msgs::msg::dds_::PredictedPath_"):
    path: t.sequence[Pose] = _empty()
    time_step: Duration = field(default_factory=Duration)
    confidence: t.float32 = 0.0


@dataclass
class PredictedObjectKinematics(IdlStruct,
                                typename="autoware_perception_msgs::msg::dds_::PredictedObjectKinematics_"):
    initial_pose_with_covariance: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    initial_twist_with_covariance: TwistWithCovariance = field(default_factory=TwistWithCovariance)
    initial_acceleration_with_covariance: AccelWithCovariance = field(default_factory=AccelWithCovariance)
    predicted_paths: t.sequence[PredictedPath] = _empty()


@dataclass
class PredictedObject(IdlStruct, typename="autoware_perception_msgs::msg::dds_::PredictedObject_"):
    object_id: UUID = field(default_factory=UUID)
    existence_probability: t.float32 = 0.0
    classification: t.sequence[ObjectClassification] = _empty()
    kinematics: PredictedObjectKinematics = field(default_factory=PredictedObjectKinematics)
    shape: Shape = field(default_factory=Shape)


@dataclass
class PredictedObjects(IdlStruct, typename="autoware_perception_msgs::msg::dds_::PredictedObjects_"):
    header: Header = field(default_factory=Header)
    objects: t.sequence[PredictedObject] = _empty()


# ---------------------------------------------------------------- agent_driver_msgs


@dataclass
class OccupancyForecast(IdlStruct, typename="agent_driver_msgs::msg::dds_::OccupancyForecast_"):
    header: Header = field(default_factory=Header)
    frame_times: t.sequence[t.float32] = _empty()
    frames: t.sequence[OccupancyGrid] = _empty()


@dataclass
class MapLayer(IdlStruct, typename="agent_driver_msgs::msg::dds_::MapLayer_"):
    name: str = ""
    grid: OccupancyGrid = field(default_factory=OccupancyGrid)


@dataclass
class BevMap(IdlStruct, typename="agent_driver_msgs::msg::dds_::BevMap_"):
    header: Header = field(default_factory=Header)
    layers: t.sequence[MapLayer] = _empty()


@dataclass
class Experience(IdlStruct, typename="agent_driver_msgs::msg::dds_::Experience_"):
    id: t.uint64 = 0
    description: str = ""
    driving_plan: str = ""
    trajectory: t.sequence[Point] = _empty()
    score: t.float64 = 0.0
    source_bag: str = ""
    source_stamp: Time = field(default_factory=Time)


# ---------------------------------------------------------------- services (with the Cyclone header)


@dataclass
class CallTool_Request(IdlStruct, typename="agent_driver_msgs::srv::dds_::CallTool_Request_"):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    frame_stamp: Time = field(default_factory=Time)
    function_name: str = ""
    arguments_json: str = ""


@dataclass
class CallTool_Response(IdlStruct, typename="agent_driver_msgs::srv::dds_::CallTool_Response_"):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    ok: bool = False
    text: str = ""
    result_json: str = ""
    error: str = ""


@dataclass
class ListTools_Request(IdlStruct, typename="agent_driver_msgs::srv::dds_::ListTools_Request_"):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    module: str = ""


@dataclass
class ListTools_Response(IdlStruct, typename="agent_driver_msgs::srv::dds_::ListTools_Response_"):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    modules: t.sequence[str] = _empty()
    tools_json: str = ""


@dataclass
class QueryMemory_Request(IdlStruct, typename="agent_driver_msgs::srv::dds_::QueryMemory_Request_"):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    stamp: Time = field(default_factory=Time)
    context: str = ""
    ego_state: t.sequence[t.float64] = _empty()
    mission_goal: t.sequence[t.float64] = _empty()
    history: t.sequence[t.float64] = _empty()
    top_k: t.uint32 = 0
    rerank: bool = False
    commonsense_sets: t.sequence[str] = _empty()


@dataclass
class QueryMemory_Response(IdlStruct, typename="agent_driver_msgs::srv::dds_::QueryMemory_Response_"):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    ok: bool = False
    error: str = ""
    commonsense: str = ""
    has_experience: bool = False
    chosen: Experience = field(default_factory=Experience)
    candidates: t.sequence[Experience] = _empty()
    path: str = ""


@dataclass
class AddExperience_Request(IdlStruct, typename="agent_driver_msgs::srv::dds_::AddExperience_Request_"):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    ego_state: t.sequence[t.float64] = _empty()
    mission_goal: t.sequence[t.float64] = _empty()
    history: t.sequence[t.float64] = _empty()
    description: str = ""
    driving_plan: str = ""
    trajectory: t.sequence[Point] = _empty()
    source_bag: str = ""
    source_stamp: Time = field(default_factory=Time)
    request_token: str = ""


@dataclass
class AddExperience_Response(IdlStruct, typename="agent_driver_msgs::srv::dds_::AddExperience_Response_"):
    guid: t.uint64 = 0
    seq: t.int64 = 0
    ok: bool = False
    error: str = ""
    id: t.uint64 = 0
