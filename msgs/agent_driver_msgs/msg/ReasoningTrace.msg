# Every step the planner took for one frame, in order, so `ros2 topic echo` shows why.
std_msgs/Header header
string reasoner
ReasoningStep[] steps
