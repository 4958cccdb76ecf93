"""Cameras: pinhole projection with OpenCV distortion and analytic Jacobians; calibration file formats."""

from skintrack.camera.camera import Camera

__all__ = ["Camera"]
