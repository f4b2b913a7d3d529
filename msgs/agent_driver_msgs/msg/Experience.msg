# One past driving scenario in the experience memory.
uint64 id
string description
string driving_plan
# the 6 waypoints that were driven, base_link
geometry_msgs/Point[] trajectory
float64 score
string source_bag
builtin_interfaces/Time source_stamp
