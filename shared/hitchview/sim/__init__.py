"""Simulation: synthetic sensors (IMUs) that stand in for the vehicle's hardware."""
