"""Background subtraction against a clean plate, for studios without a chroma room.

The plate is a given image of the empty studio or the per-pixel temporal median of sample frames
(`median_plate`), which removes a subject that moves. A pixel is foreground when the sum over the
three channels of its absolute difference from the plate exceeds a threshold.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from skintrack.errors import InputError


@dataclass(frozen=True)
class PlateConfig:
    """Background subtraction parameters.

    Attributes:
        threshold: smallest sum of absolute B, G, R differences of a foreground pixel (the sum
            saturates at 255, so the threshold lies in (0, 255)).
        blur_px: side of the box filter applied to both image and plate first, against sensor noise
            (1: none; odd).
    """

    threshold: float = 45.0
    blur_px: int = 3

    def __post_init__(self) -> None:
        if not 0.0 < self.threshold < 255.0:
            raise InputError(f"plate threshold must be in (0, 255), got {self.threshold}")
        if self.blur_px < 1 or self.blur_px % 2 == 0:
            raise InputError(f"plate blur_px must be a positive odd number, got {self.blur_px}")


def median_plate(images_bgr: Sequence[np.ndarray]) -> np.ndarray:
    """Per-pixel temporal median of sample frames of one camera: a clean plate if the subject moves.

    Args:
        images_bgr: F >= 1 images (H, W, 3) uint8 BGR of the same camera, best spread over the take.

    Returns:
        (H, W, 3) uint8 BGR.
    """
    if len(images_bgr) == 0:
        raise InputError("a median plate needs at least one image")
    shapes = {np.shape(im) for im in images_bgr}
    if len(shapes) != 1:
        raise InputError(f"plate sample images differ in shape: {sorted(shapes)}")
    stack = np.stack(images_bgr, axis=0)
    if stack.dtype != np.uint8 or stack.ndim != 4 or stack.shape[3] != 3:
        raise InputError(f"plate sample images must be (H, W, 3) uint8, got {stack.shape[1:]} {stack.dtype}")
    # Lower median for an even count keeps integer values; np.partition is O(F) per pixel.
    k = (stack.shape[0] - 1) // 2
    return np.partition(stack, k, axis=0)[k]


def plate_foreground(image_bgr: np.ndarray, plate_bgr: np.ndarray, config: PlateConfig = PlateConfig()) -> np.ndarray:
    """Raw (uncleaned) foreground by background subtraction: (H, W) uint8 {0, 255}.

    Args:
        image_bgr: (H, W, 3) uint8 BGR.
        plate_bgr: (H, W, 3) uint8 BGR clean plate of the same camera.
        config: threshold and pre-blur.
    """
    if image_bgr.shape != plate_bgr.shape:
        raise InputError(f"image {image_bgr.shape} and plate {plate_bgr.shape} differ in shape")
    if config.blur_px > 1:
        size = (config.blur_px, config.blur_px)
        image_bgr = cv2.blur(image_bgr, size)
        plate_bgr = cv2.blur(plate_bgr, size)
    diff = cv2.absdiff(image_bgr, plate_bgr)
    total = cv2.transform(diff, np.ones((1, 3), dtype=np.float32))
    _, mask = cv2.threshold(total, config.threshold, 255, cv2.THRESH_BINARY)
    return mask.astype(np.uint8)
