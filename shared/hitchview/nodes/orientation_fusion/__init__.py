"""The orientation-fusion: both bodies' IMU orientations and the visual estimate in, the fused
articulation out."""
