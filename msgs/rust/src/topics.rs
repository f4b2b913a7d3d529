//! The graph's topic and service names, one constant each, so that the nodes, the bag
//! tools, the replay and the scenario generator agree without DDS.
//!
//! They are the absolute names of `docs/` (the README's diagram, `docs/architecture.md`),
//! so a node started by a bare `ros2 run` connects to the others; a node's `--ros-args -r`
//! remaps and its `*_topic` parameters still override them.

/// Ego odometry (`nav_msgs/Odometry`), the keyframe clock of the planner.
pub const ODOMETRY: &str = "/localization/kinematic_state";
/// Ego acceleration (`geometry_msgs/AccelWithCovarianceStamped`).
pub const ACCELERATION: &str = "/localization/acceleration";
/// The route command (`agent_driver_msgs/MissionGoal`).
pub const MISSION_GOAL: &str = "/planning/mission_goal";

/// Perception: detected objects (`autoware_perception_msgs/DetectedObjects`).
pub const DETECTIONS: &str = "/perception/object_recognition/detection/objects";
/// Perception: predicted objects (`autoware_perception_msgs/PredictedObjects`).
pub const PREDICTIONS: &str = "/perception/object_recognition/objects";
/// Perception: the occupancy forecast (`agent_driver_msgs/OccupancyForecast`).
pub const OCCUPANCY: &str = "/perception/occupancy/forecast";
/// Perception: the bird's-eye-view map (`agent_driver_msgs/BevMap`).
pub const BEV_MAP: &str = "/perception/map/bev";

/// The adapters' normalised detections (`agent_driver_msgs/WorldDetections`).
pub const WORLD_DETECTIONS: &str = "/agent_driver/world/detections";
/// The adapters' normalised predictions (`agent_driver_msgs/WorldPredictions`).
pub const WORLD_PREDICTIONS: &str = "/agent_driver/world/predictions";
/// The adapters' normalised occupancy (`agent_driver_msgs/WorldOccupancy`).
pub const WORLD_OCCUPANCY: &str = "/agent_driver/world/occupancy";
/// The adapters' normalised map (`agent_driver_msgs/WorldMap`).
pub const WORLD_MAP: &str = "/agent_driver/world/map";

/// The scene token of each keyframe (`agent_driver_msgs/SceneFrame`).
pub const SCENE: &str = "/agent_driver/scene";

/// The planner's trajectory (`autoware_planning_msgs/Trajectory`).
pub const TRAJECTORY: &str = "/planning/trajectory";
/// The planner's path (`nav_msgs/Path`).
pub const PATH: &str = "/planning/path";
/// The planner's plan per keyframe (`agent_driver_msgs/PlanResult`).
pub const PLAN: &str = "/agent_driver/plan";
/// The planner's reasoning trace per keyframe (`agent_driver_msgs/ReasoningTrace`).
pub const TRACE: &str = "/agent_driver/trace";

/// The tool server's `CallTool` service.
pub const CALL_TOOL: &str = "/agent_driver/call_tool";
/// The tool server's `ListTools` service.
pub const LIST_TOOLS: &str = "/agent_driver/list_tools";
/// The memory service's `QueryMemory` service.
pub const MEMORY_QUERY: &str = "/agent_driver/memory/query";
/// The memory service's `AddExperience` service.
pub const MEMORY_ADD_EXPERIENCE: &str = "/agent_driver/memory/add_experience";

/// Ground truth in scenario bags: the ego's recorded future (`nav_msgs/Path`).
pub const GT_EGO_FUTURE: &str = "/ground_truth/ego_future";
/// Ground truth in scenario bags: vehicle occupancy (`agent_driver_msgs/OccupancyForecast`).
pub const GT_VEHICLES: &str = "/ground_truth/occupancy/vehicles";
/// Ground truth in scenario bags: pedestrian occupancy (`agent_driver_msgs/OccupancyForecast`).
pub const GT_PEDESTRIANS: &str = "/ground_truth/occupancy/pedestrians";

/// Simulated time (`rosgraph_msgs/Clock`).
pub const CLOCK: &str = "/clock";
/// Diagnostics (`diagnostic_msgs/DiagnosticArray`).
pub const DIAGNOSTICS: &str = "/diagnostics";
/// The ROS log topic (`rcl_interfaces/Log`).
pub const ROSOUT: &str = "/rosout";
/// Parameter changes (`rcl_interfaces/ParameterEvent`).
pub const PARAMETER_EVENTS: &str = "/parameter_events";
/// rmw's participant-to-node mapping (`rmw_dds_common/ParticipantEntitiesInfo`).
pub const ROS_DISCOVERY_INFO: &str = "/ros_discovery_info";

/// The graph's inputs: the perception and ego topics of a scenario bag that a replay or
/// demo plays into the graph.
pub const SCENARIO_INPUTS: [&str; 7] = [
    DETECTIONS,
    PREDICTIONS,
    OCCUPANCY,
    BEV_MAP,
    ODOMETRY,
    ACCELERATION,
    MISSION_GOAL,
];
