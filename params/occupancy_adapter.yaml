occupancy_adapter:
  ros__parameters:
    input_topic: /perception/occupancy/forecast
    output_topic: /agent_driver/world/occupancy
