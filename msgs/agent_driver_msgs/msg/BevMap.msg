# A bird's-eye-view map from an online mapping network, one grid per semantic layer.
std_msgs/Header header
MapLayer[] layers
