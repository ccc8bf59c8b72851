"""The closed double-deck estimator engine and its in-motion alignment."""
