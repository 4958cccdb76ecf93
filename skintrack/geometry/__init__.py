"""Geometry (pure numpy functions): rotations and rigid transforms (`so3`), triangle-mesh topology (`mesh`)."""
