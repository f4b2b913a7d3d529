"""highway_env_bridge: drives agent_driver's node graph in closed loop in highway-env.

The bridge owns a highway-env environment and plays the perception stack: on simulated
time it publishes odometry, acceleration, the mission goal, Autoware detections and
predictions, the occupancy forecast, the BEV map and the SceneFrame (the contracts of
docs/bags.md), waits for the planner's answer to each keyframe (lockstep, bounded), and
tracks the planned trajectory with a pure-pursuit + speed controller. It holds no safety
logic: it tracks, it never brakes for obstacles.

Modules: ``frames`` (highway-env <-> REP 103), ``perception`` (what a perception stack
would output, in plain arrays), ``control`` (the tracker), ``episode`` (the loop and its
metrics, DDS-free), ``messages`` (the ROS messages of a keyframe), ``node`` (rclpy:
lockstep, the command line), ``recording``, ``learning``, ``plot``.
"""
