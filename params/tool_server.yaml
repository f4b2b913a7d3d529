# tool_server parameters (the tool library's values; see docs/tools.md for what each means
# and how the defaults differ from the reference code).
tool_server:
  ros__parameters:
    text_frame: paper            # paper (x right, y forward) | rep103 (x forward, y left)
    leading_half_width: 3.0
    leading_length: 10.0
    front_half_width: 5.0
    front_length: 20.0
    surrounding_half_size: 10.0  # paper "20m*20m"; reference code 20.0
    range_filter: any_waypoint   # any_waypoint (paper) | current_position (reference code)
    grid_offset_cells: 0.0       # 0.5 reproduces the reference code's one-cell offset
    max_locations: 50
    collision_safety_margin: 1.0
    collision_require_both: false
