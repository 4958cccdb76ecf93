"""Silhouette boundary refinement with the full-resolution luminance (a guided filter).

A colour key decides per pixel from its chroma, and video (H.264 yuv420p, JPEG 4:2:0) stores chroma at half
resolution: a 2x2 block straddling the outline carries the mixture's chroma, so the key puts the outline on
the block grid, up to a pixel off, and blurs the mixed pixels of the antialiased edge. The luminance is
stored at full resolution. The guided filter (He, Sun and Tang 2010) fits, in every (2r+1)^2 window, the
mask as a linear function of the luminance, mask ~ a * Y + b (a ridge regression with penalty `eps` on a),
averages the coefficients of the windows covering a pixel and evaluates them at the pixel's luminance.
Where subject and background differ in luminance this moves the outline to the luminance edge, at
half-way; where they do not, a -> 0 and the result is the local mean of the mask (the keyed outline,
smoothed). Only pixels within `band_px` of the keyed outline may change, so interior decisions stay the
key's. The filter runs on the mask's bounding box only.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from skintrack.cues.cleanup import grown_box, mask_box
from skintrack.errors import InputError


@dataclass(frozen=True)
class RefineConfig:
    """Luminance refinement of a keyed silhouette's outline.

    Attributes:
        enabled: refine at all.
        radius_px: window radius r of the guided filter (window side 2r + 1).
        eps: ridge penalty on the slope, in squared grey levels (0-255 scale): windows whose luminance
            varies less than about sqrt(eps) keep the keyed mask (smoothed).
        threshold: the refined soft mask is cut at this value (half-way: coverage 0.5).
        band_px: only pixels within this distance of the keyed outline may change.
    """

    enabled: bool = True
    radius_px: int = 2
    eps: float = 64.0
    threshold: float = 0.5
    band_px: int = 1

    def __post_init__(self) -> None:
        if self.radius_px < 1 or self.band_px < 1:
            raise InputError(f"refine radius_px and band_px must be >= 1, got {self.radius_px}, {self.band_px}")
        if not self.eps > 0.0:
            raise InputError(f"refine eps must be > 0, got {self.eps}")
        if not 0.0 < self.threshold < 1.0:
            raise InputError(f"refine threshold must be in (0, 1), got {self.threshold}")


def guided_soft_mask(gray: np.ndarray, mask: np.ndarray, radius_px: int, eps: float) -> np.ndarray:
    """Guided filter of a binary mask with a grey guide: (H, W) float32 soft mask, about [0, 1].

    Args:
        gray: (H, W) uint8 or float32 luminance, 0-255.
        mask: (H, W) uint8, nonzero = silhouette.
        radius_px: window radius r.
        eps: ridge penalty on the slope, squared grey levels.
    """
    guide = gray.astype(np.float32)
    p = (mask != 0).astype(np.float32)
    size = (2 * radius_px + 1, 2 * radius_px + 1)

    def box(x: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(x, -1, size, borderType=cv2.BORDER_REFLECT)

    mean_i = box(guide)
    mean_p = box(p)
    cov_ip = box(guide * p) - mean_i * mean_p
    var_i = box(guide * guide) - mean_i * mean_i
    a = cov_ip / (var_i + np.float32(eps))
    b = mean_p - a * mean_i
    return box(a) * guide + box(b)


def refine_outline(image_bgr: np.ndarray, mask: np.ndarray, config: RefineConfig = RefineConfig()) -> np.ndarray:
    """Move a keyed silhouette's outline to the luminance edge: (H, W) uint8 {0, 255}, a new array.

    Args:
        image_bgr: (H, W, 3) uint8 BGR frame the mask was keyed from.
        mask: (H, W) uint8 {0, 255} raw or cleaned foreground of the frame.
        config: refinement parameters.
    """
    if mask.shape != image_bgr.shape[:2]:
        raise InputError(f"mask shape {mask.shape} differs from image {image_bgr.shape[:2]}")
    # Only the mask's box is converted to {0, 255}; the rest of the image stays zeros.
    out = np.zeros(mask.shape, np.uint8)
    x, y, w, h = mask_box(mask)
    if w == 0:
        return out
    out[y : y + h, x : x + w] = np.where(mask[y : y + h, x : x + w] != 0, 255, 0)
    if not config.enabled:
        return out
    x0, y0, x1, y1 = grown_box((x, y, w, h), 2 * config.radius_px + config.band_px + 1, out.shape)
    roi = (slice(y0, y1), slice(x0, x1))
    crop = out[roi]
    gray = cv2.cvtColor(image_bgr[roi], cv2.COLOR_BGR2GRAY)
    soft = guided_soft_mask(gray, crop, config.radius_px, config.eps)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * config.band_px + 1, 2 * config.band_px + 1))
    band = cv2.subtract(cv2.dilate(crop, k), cv2.erode(crop, k, borderType=cv2.BORDER_REPLICATE)) != 0
    refined = np.where(soft >= config.threshold, 255, 0).astype(np.uint8)
    crop[band] = refined[band]
    return out
