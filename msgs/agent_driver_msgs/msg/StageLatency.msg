# Wall time one planner stage took.
string stage
float64 seconds
