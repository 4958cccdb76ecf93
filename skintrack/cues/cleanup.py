"""Silhouette clean-up: morphological opening and closing, removal of small blobs, filling of small holes."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from skintrack.errors import InputError


def nonzero_pixels(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) int64 of the nonzero pixels of `mask` (H, W) uint8, in row-major order: np.nonzero's
    result, from OpenCV's scan (0.14 against 2.7 ms on a sparse 1034 x 778 mask)."""
    points = cv2.findNonZero(np.ascontiguousarray(mask))
    if points is None:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    points = points.reshape(-1, 2)
    return points[:, 1].astype(np.int64), points[:, 0].astype(np.int64)


@dataclass(frozen=True)
class CleanupConfig:
    """Clean-up of a raw foreground mask.

    Attributes:
        open_radius_px: radius of the elliptical opening that removes speckles (0: none).
        close_radius_px: radius of the elliptical closing that bridges small gaps (0: none).
        min_area_fraction: foreground components smaller than this fraction of the image are dropped.
        min_relative_area: components smaller than this fraction of the largest one are dropped.
        max_components: keep at most this many components, largest first (0: no limit).
        hole_area_fraction: background holes inside the silhouette smaller than this fraction of the
            image are filled (0: none). Holes touching the image border are never filled.
    """

    open_radius_px: int = 0
    close_radius_px: int = 0
    min_area_fraction: float = 2e-4
    min_relative_area: float = 0.02
    max_components: int = 0
    hole_area_fraction: float = 2e-5

    def __post_init__(self) -> None:
        for name in ("open_radius_px", "close_radius_px", "max_components"):
            if int(getattr(self, name)) < 0:
                raise InputError(f"cleanup {name} must be >= 0, got {getattr(self, name)}")
        for name in ("min_area_fraction", "min_relative_area", "hole_area_fraction"):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                raise InputError(f"cleanup {name} must be in [0, 1], got {getattr(self, name)}")


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int]:
    """(x, y, w, h) bounding box of the nonzero pixels of an (H, W) mask (w = h = 0 when there are
    none); bool and uint8 masks are read in place, without a converted copy of the whole image."""
    if mask.dtype == np.bool_:
        mask = mask.view(np.uint8)
    elif mask.dtype != np.uint8:
        mask = (mask != 0).view(np.uint8)
    return cv2.boundingRect(np.ascontiguousarray(mask))


def grown_box(box: tuple[int, int, int, int], pad: int, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1), x1 and y1 exclusive: the (x, y, w, h) `box` grown by `pad` pixels on every side
    and clipped to an image of `shape` (H, W, ...)."""
    x, y, w, h = box
    return max(x - pad, 0), max(y - pad, 0), min(x + w + pad, shape[1]), min(y + h + pad, shape[0])


def _ellipse(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def clean_mask(foreground: np.ndarray, config: CleanupConfig = CleanupConfig()) -> np.ndarray:
    """Clean a raw foreground mask.

    Args:
        foreground: (H, W) uint8, nonzero = foreground.
        config: clean-up parameters.

    Returns:
        (H, W) uint8 {0, 255}.
    """
    if foreground.ndim != 2:
        raise InputError(f"mask must be (H, W), got shape {foreground.shape}")
    mask = foreground if foreground.dtype == np.uint8 else (foreground != 0).astype(np.uint8) * 255
    if config.open_radius_px > 0:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _ellipse(config.open_radius_px))
    if config.close_radius_px > 0:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _ellipse(config.close_radius_px), borderType=cv2.BORDER_REPLICATE)
    # Component analysis runs on the foreground's bounding box only: the subject covers a few per cent
    # of a studio view. Background regions touching the box's edge connect to the outside: not holes.
    x, y, w, h = cv2.boundingRect(mask)
    if w == 0 or h == 0:
        return mask
    out = np.zeros_like(mask)
    roi = (slice(y, y + h), slice(x, x + w))
    kept = keep_components(mask[roi], config, image_area=mask.size)
    if config.hole_area_fraction > 0.0:
        kept = fill_small_holes(kept, int(config.hole_area_fraction * mask.size))
    out[roi] = kept
    return out


def _erase_components(mask: np.ndarray, labels: np.ndarray, stats: np.ndarray, erase: np.ndarray, value: int) -> None:
    """Set the pixels of the components flagged in `erase` (N,) bool to `value`, in place, box by box."""
    for k in np.flatnonzero(erase):
        x, y = stats[k, cv2.CC_STAT_LEFT], stats[k, cv2.CC_STAT_TOP]
        w, h = stats[k, cv2.CC_STAT_WIDTH], stats[k, cv2.CC_STAT_HEIGHT]
        box = (slice(y, y + h), slice(x, x + w))
        mask[box][labels[box] == k] = value


def keep_components(mask: np.ndarray, config: CleanupConfig, image_area: int | None = None) -> np.ndarray:
    """Keep the foreground components that pass the area rules of `config`.

    Args:
        mask: (H, W) uint8, nonzero = foreground.
        config: the area rules.
        image_area: pixels of the whole image when `mask` is a crop of it (default: mask.size).

    Returns:
        (H, W) uint8 {0, 255}, a new array.
    """
    image_area = mask.size if image_area is None else image_area
    out = np.where(mask != 0, 255, 0).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(out, connectivity=8, ltype=cv2.CV_32S)
    if n <= 1:
        return out
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = areas >= max(config.min_area_fraction * image_area, config.min_relative_area * areas.max())
    if config.max_components > 0 and np.count_nonzero(keep) > config.max_components:
        order = np.argsort(-areas, kind="stable")
        keep[:] = False
        keep[order[: config.max_components]] = True
    _erase_components(out, labels, stats, np.concatenate([[False], ~keep]), 0)
    return out


def fill_small_holes(mask: np.ndarray, max_hole_area: int) -> np.ndarray:
    """Fill background components of at most `max_hole_area` pixels that do not touch the image border.

    Args:
        mask: (H, W) uint8 {0, 255}.
        max_hole_area: largest hole filled, pixels.

    Returns:
        (H, W) uint8 {0, 255}, a new array.
    """
    out = mask.copy()
    n, labels, stats, _ = cv2.connectedComponentsWithStats(cv2.bitwise_not(mask), connectivity=4, ltype=cv2.CV_32S)
    if n <= 1:
        return out
    h, w = mask.shape
    x, y = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
    bw, bh = stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]
    inner = (x > 0) & (y > 0) & (x + bw < w) & (y + bh < h)
    fill = inner & (stats[:, cv2.CC_STAT_AREA] <= max_hole_area)
    fill[0] = False
    _erase_components(out, labels, stats, fill, 255)
    return out
