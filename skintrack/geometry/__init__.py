"""Rotation and rigid-transform math (pure numpy functions)."""
