# One detected object, normalised by detection_adapter, in base_link (REP 103).
uint32 id
string category
float32 existence_probability
geometry_msgs/Point position
float64 yaw
# length (x), width (y), height (z) in metres
geometry_msgs/Vector3 dimensions
geometry_msgs/Vector3 velocity
