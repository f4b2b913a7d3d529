# One named BEV layer (drivable, lane_divider, ped_crossing, boundary).
# Cell values are probabilities in percent (0..100), -1 for unknown.
string name
nav_msgs/OccupancyGrid grid
