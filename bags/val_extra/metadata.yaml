rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 221000000000
  files:
  - duration:
      nanoseconds: 221000000000
    message_count: 2156
    path: val_extra_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1600000000000000000
  message_count: 2156
  relative_file_paths:
  - val_extra_0.mcap
  ros_distro: agent_driver
  starting_time:
    nanoseconds_since_epoch: 1600000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 196
    topic_metadata:
      name: /localization/kinematic_state
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: ''
  - message_count: 196
    topic_metadata:
      name: /localization/acceleration
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: geometry_msgs/msg/AccelWithCovarianceStamped
      type_description_hash: ''
  - message_count: 196
    topic_metadata:
      name: /planning/mission_goal
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: agent_driver_msgs/msg/MissionGoal
      type_description_hash: ''
  - message_count: 196
    topic_metadata:
      name: /perception/object_recognition/detection/objects
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: autoware_perception_msgs/msg/DetectedObjects
      type_description_hash: ''
  - message_count: 196
    topic_metadata:
      name: /perception/object_recognition/objects
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: autoware_perception_msgs/msg/PredictedObjects
      type_description_hash: ''
  - message_count: 196
    topic_metadata:
      name: /perception/occupancy/forecast
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: agent_driver_msgs/msg/OccupancyForecast
      type_description_hash: ''
  - message_count: 196
    topic_metadata:
      name: /perception/map/bev
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: agent_driver_msgs/msg/BevMap
      type_description_hash: ''
  - message_count: 196
    topic_metadata:
      name: /ground_truth/ego_future
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: nav_msgs/msg/Path
      type_description_hash: ''
  - message_count: 196
    topic_metadata:
      name: /ground_truth/occupancy/vehicles
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: agent_driver_msgs/msg/OccupancyForecast
      type_description_hash: ''
  - message_count: 196
    topic_metadata:
      name: /ground_truth/occupancy/pedestrians
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: agent_driver_msgs/msg/OccupancyForecast
      type_description_hash: ''
  - message_count: 196
    topic_metadata:
      name: /agent_driver/scene
      offered_qos_profiles: |-
        - history: 1
          depth: 10
          reliability: 1
          durability: 2
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: 1
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false
      serialization_format: cdr
      type: agent_driver_msgs/msg/SceneFrame
      type_description_hash: ''
  version: 8
