map_adapter:
  ros__parameters:
    input_topic: /perception/map/bev
    output_topic: /agent_driver/world/map
