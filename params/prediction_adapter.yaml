prediction_adapter:
  ros__parameters:
    input_topic: /perception/object_recognition/objects
    output_topic: /agent_driver/world/predictions
    resample_dt: 0.5
    max_steps: 12
    max_range: 200.0
