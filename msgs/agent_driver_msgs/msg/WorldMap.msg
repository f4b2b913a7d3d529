# BEV map layers of one frame, normalised by map_adapter.
std_msgs/Header header
MapLayer[] layers
# expected layers that the input lacked (reported, never invented)
string[] missing_layers
