# The predicted futures of one object; modes are sorted by confidence, most likely first.
uint32 object_id
string category
geometry_msgs/Point position
PredictedMode[] modes
