# The route command for the next few seconds, as the paper's mission goal.
# The reference derives it from the ground-truth end point: |x| <= 2 m ahead is FORWARD.
std_msgs/Header header

uint8 FORWARD=0
uint8 LEFT=1
uint8 RIGHT=2
uint8 command
