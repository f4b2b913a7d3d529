detection_adapter:
  ros__parameters:
    input_topic: /perception/object_recognition/detection/objects
    odometry_topic: /localization/kinematic_state
    output_topic: /agent_driver/world/detections
    max_dimension: 30.0
    max_range: 200.0
    # seconds a world-frame detection waits for the odometry of its stamp (tf2-filter style)
    odometry_wait: 0.5
