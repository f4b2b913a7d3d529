# One predicted future of an object: waypoints at time_step, 2*time_step, ... (base_link).
float32 confidence
float32 time_step
geometry_msgs/Point[] waypoints
