# Occupancy now and in the future, as an occupancy-prediction network outputs it.
# frames[i] is the forecast for header.stamp + frame_times[i] seconds; values are
# probabilities in percent (0..100).
std_msgs/Header header
float32[] frame_times
nav_msgs/OccupancyGrid[] frames
