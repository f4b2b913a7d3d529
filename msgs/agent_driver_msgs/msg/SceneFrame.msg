# Which scene and keyframe a bag stamp belongs to (ground truth and evaluation only).
std_msgs/Header header
string scene_token
string frame_token
uint32 frame_index
