"""Tracking: correspondences, residual blocks, bounded Levenberg-Marquardt, the frame-to-frame tracker."""
