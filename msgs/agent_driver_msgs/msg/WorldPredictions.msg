# Predictions of one perception frame, normalised by prediction_adapter.
std_msgs/Header header
WorldPrediction[] objects
uint32 dropped
