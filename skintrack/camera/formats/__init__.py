"""Calibration file formats, one module each; `skintrack.camera.calibration` chooses between them."""
