"""Multi-view consistent silhouettes: drop what of one camera's silhouette no other camera confirms.

A second person's shadow, a badly keyed patch or a reflection appears in one camera's silhouette but
not in the others'. The visual hull of all the silhouettes (voxels whose projection falls inside every
silhouette that sees them) contains the subject but not such a region; projected back into a camera it
gives a footprint, and the camera's consistent silhouette is its observed silhouette inside that
footprint. The hull is carved (`hull.carve`) in a box around the subject, coarse voxels first and then
the occupied ones refined, with a conservative test (a voxel's bounding sphere must reach the
silhouette), so the subject's own outline is kept at full resolution.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from skintrack.cues.hull import DistanceMap, carve, voxel_grid
from skintrack.errors import InputError


@dataclass(frozen=True)
class ConsistencyConfig:
    """Voxel sizes of the carving and the footprint's dilation."""

    #: Coarse and fine voxel edges, metres (a fine voxel is a third of a coarse one on each axis).
    coarse_voxel_m: float = 0.06
    #: Margin around the given box (the tracker's: the last finished pose, up to two frames old), metres.
    margin_m: float = 0.5
    #: Extra footprint dilation beyond a fine voxel's projected radius, pixels.
    footprint_margin_px: float = 3.0
    #: Cameras whose silhouette a hull voxel may miss (with 3 or more cameras). 0 drops what any camera lacks (a
    #: shadow, a part one key loses); higher keeps such parts, removes less. Measurements: docs/history/settings.md.
    max_misses: int = 0

    def __post_init__(self) -> None:
        if not (self.coarse_voxel_m > 0 and self.margin_m >= 0 and self.footprint_margin_px >= 0):
            raise InputError("consistency voxel size must be > 0, margins >= 0")


def consistent_masks(
    cameras: Sequence,
    masks: Sequence[np.ndarray],
    box_world: tuple[np.ndarray, np.ndarray],
    config: ConsistencyConfig = ConsistencyConfig(),
) -> list[np.ndarray]:
    """Each camera's silhouette restricted to the projection of the visual hull of all of them.

    Args:
        cameras: C >= 2 cameras; masks: C (H, W) uint8 or bool silhouettes (nonzero inside), full resolution.
        box_world: (lo (3,), hi (3,)) float64 world box that holds the subject (e.g. its predicted
            pose's vertices), grown by config.margin_m.
    Returns:
        C (H, W) uint8 {0, 255} consistent silhouettes. A camera's silhouette is returned unchanged
        when the hull comes out empty (no common volume: nothing to judge by).
    """
    if len(cameras) != len(masks):
        raise InputError(f"{len(masks)} masks for {len(cameras)} cameras")
    binary = [np.asarray(m) != 0 for m in masks]
    if len(cameras) < 2:
        return [np.where(b, 255, 0).astype(np.uint8) for b in binary]
    lo = np.asarray(box_world[0], dtype=np.float64) - config.margin_m
    hi = np.asarray(box_world[1], dtype=np.float64) + config.margin_m
    # Distance to the silhouette on each mask's bounding box (grown), not the whole image.
    dists = [DistanceMap.of_mask(b, margin_px=64) for b in binary]
    step = config.coarse_voxel_m
    misses = config.max_misses if len(cameras) >= 3 else 0
    coarse, _ = voxel_grid(lo, hi, step)
    coarse = coarse[carve(coarse, cameras, dists, 0.5 * np.sqrt(3.0) * step, 2, misses)]
    if len(coarse) == 0:
        return [np.where(b, 255, 0).astype(np.uint8) for b in binary]
    fine_step = step / 3.0
    offsets = (np.stack(np.meshgrid(*([np.arange(3) - 1.0] * 3), indexing="ij"), axis=-1).reshape(-1, 3)
               * fine_step)
    fine = (coarse[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
    fine = fine[carve(fine, cameras, dists, 0.5 * np.sqrt(3.0) * fine_step, 2, misses)]
    if len(fine) == 0:
        return [np.where(b, 255, 0).astype(np.uint8) for b in binary]
    out = []
    for cam, b in zip(cameras, binary):
        footprint = np.zeros(b.shape, np.uint8)
        z = cam.to_cam(fine)[:, 2]
        front = z > 1e-3
        if np.any(front):
            uv = np.rint(cam.project(fine[front]))
            ok = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (
                uv[:, 1] < cam.height)
            uv = uv[ok].astype(np.intp)
            footprint[uv[:, 1], uv[:, 0]] = 255
            r = int(np.ceil(max(cam.focal) * 0.5 * np.sqrt(3.0) * fine_step / float(np.min(z[front]))
                            + config.footprint_margin_px))
            footprint = cv2.dilate(footprint, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
        out.append(np.where(b & (footprint > 0), 255, 0).astype(np.uint8))
    return out
