"""Flat outputs: B-spline bases, the flatness maps (17)-(18) and planned trajectories."""
