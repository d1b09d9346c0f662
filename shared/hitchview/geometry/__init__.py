"""Geometry: rotations, rigid transforms and camera models, with frame-carrying names."""
