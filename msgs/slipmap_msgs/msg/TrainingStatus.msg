# Counters and state of the slipmap online learner.
std_msgs/Header header

# True while a training run is in progress; true when training is paused (~/pause_training).
bool training_active
bool paused

# Version of the model currently used for prediction (0 = none yet).
uint32 model_version

# Training samples created, cells in the map, stereo frames processed.
uint64 n_samples
uint64 n_cells
uint64 n_frames

# Dropped inputs by reason (same length arrays, sorted by reason).
string[] drop_reasons
uint64[] drop_counts

# Number of training runs, duration of the last one [s], EM iterations and log-likelihood of it.
uint32 n_trainings
float64 last_training_s
uint32 last_iterations
float64 last_log_likelihood
# Stamp of the end of the last training run.
builtin_interfaces/Time last_training_stamp

# Appearance features in use: ground, ground_colour, rg or texton ("auto" until the first image decides).
string feature_kind

# Slip-interval calibration: traversals that tested the prediction made for their cell when
# base_link entered it; the share of them whose measured slip the calibrated interval
# (interval_coverage) then held [%] (NaN before the first); its mean width [% points].
uint64 interval_pairs
float64 interval_coverage_pct
float64 interval_width_pct
