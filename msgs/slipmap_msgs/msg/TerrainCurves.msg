# A set of slip-vs-slope curves, e.g. the simulator's ground truth per terrain.
std_msgs/Header header
TerrainCurve[] curves
