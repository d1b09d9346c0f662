"""The visual articulation estimator (seed 3.4.2): side cameras of the two bodies seeing the same ground."""
