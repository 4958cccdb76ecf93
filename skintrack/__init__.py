"""skintrack: marker-less motion capture of skinned models from calibrated multi-view video.

Method: Ballan & Cortelazzo (3DPVT 2008), optical flow and silhouette correspondences minimised by
bounded Levenberg-Marquardt over the pose of a linear-blend-skinned model. Conventions: `skintrack.conventions`.
"""

__version__ = "0.1.0"
