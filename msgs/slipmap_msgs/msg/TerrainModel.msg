# The current terrain/slip model of slipmap.
std_msgs/Header header

# Model version, incremented at each (re-)training.
uint32 model_version
# Learning scenario: "automatic", "unsupervised" or "supervised".
string scenario
# Number of terrain classes and of training samples.
uint32 n_classes
uint32 n_samples
# Final log-likelihood of the training data.
float64 log_likelihood

# Per class: name, prior probability and slip curve for display.
string[] class_names
float64[] class_prior
TerrainCurve[] curves

# The full model as the versioned JSON of slipmap-learn (loadable with ~/load_model).
string model_json
