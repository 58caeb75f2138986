# Slip as a function of slope for one terrain (learned class or simulator ground truth).

# Terrain name (e.g. "sand"; learned classes are named "class_<id>" unless labelled).
string terrain
# Class index (learned) or terrain id (ground truth).
uint8 class_id
# Slope samples [deg], increasing, and the slip at each [%].
float64[] slope_deg
float64[] slip_pct
