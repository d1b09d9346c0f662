"""Orientation fusion: the seed's 7-state Kalman filter of the articulation (IMU + visual, yaw bias)."""
