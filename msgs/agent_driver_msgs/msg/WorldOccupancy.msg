# Occupancy forecast of one frame, normalised by occupancy_adapter.
std_msgs/Header header
float32[] frame_times
nav_msgs/OccupancyGrid[] frames
