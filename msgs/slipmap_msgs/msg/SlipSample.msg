# One training sample of slipmap (Angelova et al., ICRA 2007): a 0.4 m cell the rover
# traversed, with the appearance of the cell seen from 1-2 m ahead, its slope and the slip
# measured while driving over it (automatic mechanical supervision).

# stamp = when the rover left the cell (sample creation); frame_id = the grid frame (odom).
std_msgs/Header header

# Sequence number of the sample since the start of the sample log.
uint64 sample_id

# Cell index: (floor(x / cell_m), floor(y / cell_m)) in the grid frame.
int32 cell_ix
int32 cell_iy

# Cell centre in the grid frame [m] and cell side [m].
float64 cell_x_m
float64 cell_y_m
float64 cell_m

# Appearance features of the cell's image patch (rg: 2 values; texton: the Isomap embedding).
string feature_kind
float64[] features

# Longitudinal slope along the heading of traversal [deg], uphill positive.
float64 slope_deg
# Lateral (cross-track) slope [deg], left side up positive.
float64 lateral_slope_deg

# Measured slip [%] = 100 * (v_cmd - v_act) / v_cmd, averaged inside the cell.
float64 slip_pct
# Standard deviation of the instantaneous slip inside the cell [%].
float64 slip_std_pct
# Number of slip measurements averaged.
uint32 n_slip_measurements

# Stamp of the image the patch was taken from.
builtin_interfaces/Time observed_stamp
# Range from the camera to the cell centre when the patch was taken [m].
float64 patch_range_m

# When base_link entered and left the cell.
builtin_interfaces/Time traverse_start_stamp
builtin_interfaces/Time traverse_end_stamp
