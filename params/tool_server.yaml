# tool_server parameters: every one, at its default (nodes/tool_server/src/params.rs and
# agent_driver_tools::ToolParams are their one source; docs/tools.md has the table, and
# `agent_driver params-doc --check` fails when this file and the schema differ).
# See docs/tools.md for how the defaults differ from the reference code.
tool_server:
  ros__parameters:
    ring_size: 20                # stamps held (oldest evicted first)
    ring_max_mb: 100             # bound on the held frames' data, MiB
    frame_wait_ms: 200           # a call waits this long for its frame's parts
    text_frame: paper            # paper (x right, y forward) | rep103 (x forward, y left)
    leading_half_width: 3.0
    leading_length: 10.0
    front_half_width: 5.0
    front_length: 20.0
    surrounding_half_size: 10.0  # paper "20m*20m"; reference code 20.0
    range_filter: any_waypoint   # any_waypoint (paper) | current_position (reference code)
    prediction_steps: 6
    prediction_dt: 0.5
    grid_offset_cells: 0.0       # 0.5 reproduces the reference code's one-cell offset
    drivable_threshold: 0.5
    lane_threshold: 0.5
    lane_window_back: 2.5
    lane_window_front: 2.0
    lane_search_max: 50.0
    coordinate_limit: 100.0
    max_locations: 50
    max_object_ids: 50
    occupancy_max_timestep: 4
    collision:
      ego_length: 4.084
      ego_width: 1.85
      safety_margin: 1.0
      ego_centre_forward_offset: 0.0
      box_follows_heading: true
      require_both: false
      hold_last_occupancy: true
      occupied_threshold: 0.1
      waypoint_dt: 0.5
