# All objects of one perception frame, normalised (ego frame, stable ids).
std_msgs/Header header
WorldObject[] objects
# items of the input frame that failed validation and were left out
uint32 dropped
