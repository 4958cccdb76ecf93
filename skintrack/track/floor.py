"""The studio floor as an occluder of the model.

Where a take's subject stands partly below the floor plane (a sunk foot, a sole through the floor of
a rendered take), the floor hides those parts from the cameras; the model must be hidden the same way,
or its feet are pulled towards silhouettes that lack them. `FloorOccluder` gives, per camera and
raster scale, the depth (z_cam) at which each pixel's viewing ray meets the floor (+inf where it does
not, ahead of the camera); model pixels and vertices deeper than that are hidden.

The floor is the plane {X : up . X = height} of the world frame, `up` a unit vector (default +Z, the
convention of skintrack's takes and EasyMocap's).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from skintrack.conventions import WORLD_UP
from skintrack.track.views import from_raster_px


class FloorOccluder:
    """Per-camera floor depth maps, computed once per (camera, scale) and cached.

    Args:
        cameras: the cameras of the take; height: floor height along `up`, metres.
        up: (3,) float64 world up direction.
    """

    def __init__(self, cameras: Sequence, height: float, up: Sequence[float] = WORLD_UP):
        self.cameras = tuple(cameras)
        self.height = float(height)
        self.up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
        self._cache: dict[tuple[int, float], np.ndarray] = {}

    def depth(self, camera_index: int, scale: float) -> np.ndarray:
        """(h, w) float32 z_cam of the floor at each pixel of the raster at `scale`, +inf where unseen."""
        key = (camera_index, float(scale))
        if key not in self._cache:
            self._cache[key] = floor_depth(self.cameras[camera_index], self.height, self.up, scale)
        return self._cache[key]


def floor_depth(camera, height: float, up: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """(h, w) float32 depth z_cam where each pixel's ray meets the floor plane (+inf if it does not).

    Pixel centres of the raster at `scale` map to full-resolution pixels by `views.from_raster_px`.
    """
    w = max(1, int(round(camera.width * scale)))
    h = max(1, int(round(camera.height * scale)))
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    uv = from_raster_px(np.column_stack([uu.ravel(), vv.ravel()]), scale)
    rays = camera.rays_world(uv)
    centre = camera.center_world
    denom = rays @ up
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (height - centre @ up) / denom
    hit = np.isfinite(t) & (t > 0)
    points = centre + np.where(hit, t, 0.0)[:, None] * rays
    z = points @ camera.cam_from_world[2, :3] + camera.cam_from_world[2, 3]
    out = np.where(hit & (z > 0), z, np.inf).astype(np.float32)
    return out.reshape(h, w)
