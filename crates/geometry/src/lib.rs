//! Stereo disparity, reprojection, 0.4 m cell grid, slope, gravity levelling, rover kinematics and slip measurement.
