"""Estimator engines: level 1 (GV/AV compensation, inertial) and the closed double deck."""
