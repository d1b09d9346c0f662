"""The visual-estimator: the paired cameras' images in, the visual articulation estimate out."""
