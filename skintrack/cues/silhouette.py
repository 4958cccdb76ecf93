"""Observed silhouettes: chroma key, background subtraction, the take's own masks, or a person
segmentation (`person.py`, stateful per camera: run by `CueExtractor`), then clean-up.

Each camera gets a `CameraBackground` once (`prepare_background`, from sample frames of that camera):
its chroma key, its clean plate and, in a chroma room, its static matte: the border-touching regions
that are not key colour in any sample frame (the dark studio beyond the chroma walls, rigging).
Inside the static matte the chroma key says nothing, so there the plate decides.
A computed mask is cleaned, then its outline is refined with the luminance (`skintrack.cues.refine`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Sequence

import cv2
import numpy as np

from skintrack.cues.background import PlateConfig, median_plate, plate_foreground
from skintrack.cues.chroma import ChromaConfig, ChromaKey, chroma_foreground, estimate_chroma_key
from skintrack.cues.cleanup import CleanupConfig, clean_mask
from skintrack.cues.person import PersonConfig
from skintrack.cues.refine import RefineConfig, refine_outline
from skintrack.errors import InputError

Method = Literal["auto", "chroma", "plate", "take", "person"]
METHODS: tuple[str, ...] = ("auto", "chroma", "plate", "take", "person")


@dataclass(frozen=True)
class SilhouetteConfig:
    """How silhouettes are obtained.

    Attributes:
        method: "chroma" (HLS key), "plate" (background subtraction), "take" (the take's masks),
            "person" (a learned person segmentation, `person.py`), or "auto", which
            `from_take.resolve_silhouettes` makes concrete for a take (its masks, else the chroma key
            where it fits, else person); left unresolved, the take's masks or else the chroma key.
        chroma: chroma key thresholds.
        plate: background subtraction thresholds.
        refine: luminance refinement of the keyed outline (chroma is half resolution in video).
        cleanup: morphological clean-up and blob removal of computed masks.
        static_matte: in chroma mode, find the static non-key regions and use the plate there.
        min_matte_samples: fewest sample frames for the static matte (and a median plate).
        person: the person segmentation's thresholds.
    """

    method: Method = "auto"
    chroma: ChromaConfig = field(default_factory=ChromaConfig)
    plate: PlateConfig = field(default_factory=PlateConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    cleanup: CleanupConfig = field(default_factory=CleanupConfig)
    static_matte: bool = True
    min_matte_samples: int = 5
    person: PersonConfig = field(default_factory=PersonConfig)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"silhouette method must be one of {', '.join(METHODS)}, got {self.method!r}")


@dataclass(frozen=True, eq=False)
class CameraBackground:
    """What one camera's silhouettes are computed against.

    Attributes:
        key: the chroma key, or None (plate or take masks).
        plate: (H, W, 3) uint8 BGR clean plate, or None. With a key, only the matte's box is read,
            and a plate estimated from the samples is filled there only (zeros elsewhere).
        matte: (H, W) uint8 {0, 255} static matte (255 where the plate decides), or None.
    """

    key: ChromaKey | None
    plate: np.ndarray | None
    matte: np.ndarray | None


def prepare_background(
    samples_bgr: Sequence[np.ndarray],
    config: SilhouetteConfig = SilhouetteConfig(),
    plate_bgr: np.ndarray | None = None,
    method: Method | None = None,
) -> CameraBackground:
    """Resolve one camera's background model from sample frames of it.

    Args:
        samples_bgr: (H, W, 3) uint8 BGR sample frames of the camera, best spread over the take.
        config: silhouette configuration.
        plate_bgr: (H, W, 3) uint8 BGR image of the empty studio, or None for the temporal median of
            the samples.
        method: overrides config.method ("auto" is resolved by the caller, who knows about masks).
    """
    method = config.method if method is None else method
    if method in ("take", "person"):
        return CameraBackground(key=None, plate=None, matte=None)
    if method == "plate":
        if plate_bgr is None:
            if len(samples_bgr) < config.min_matte_samples:
                raise InputError(
                    f"background subtraction needs a clean plate or at least {config.min_matte_samples} "
                    f"sample frames, got {len(samples_bgr)}"
                )
            plate_bgr = median_plate(samples_bgr)
        return CameraBackground(key=None, plate=plate_bgr, matte=None)
    key = estimate_chroma_key(samples_bgr, config.chroma)
    if not config.static_matte or (plate_bgr is None and len(samples_bgr) < config.min_matte_samples):
        return CameraBackground(key=key, plate=plate_bgr, matte=None)
    if len(samples_bgr) >= config.min_matte_samples:
        always = None
        for image in samples_bgr:
            fg = chroma_foreground(image, key)
            always = fg if always is None else cv2.bitwise_and(always, fg)
    else:
        always = chroma_foreground(plate_bgr, key)
    matte = _border_touching(cv2.morphologyEx(always, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)))
    if not matte.any():
        # The key decides everywhere: a plate would never be read (`raw_foreground`), none is made.
        return CameraBackground(key=key, plate=plate_bgr, matte=None)
    matte = cv2.dilate(matte, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7)))
    if plate_bgr is None:
        # The plate is read inside the matte's box only: the median is taken there (the slow part).
        x, y, w, h = cv2.boundingRect(matte)
        plate_bgr = np.zeros_like(samples_bgr[0])
        plate_bgr[y : y + h, x : x + w] = median_plate([s[y : y + h, x : x + w] for s in samples_bgr])
    return CameraBackground(key=key, plate=plate_bgr, matte=matte)


def _border_touching(mask: np.ndarray) -> np.ndarray:
    """(H, W) uint8 {0, 255}: the components of `mask` that touch the image border."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=cv2.CV_32S)
    h, w = mask.shape
    x, y = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
    touch = (x == 0) | (y == 0) | (x + stats[:, cv2.CC_STAT_WIDTH] == w) | (y + stats[:, cv2.CC_STAT_HEIGHT] == h)
    touch[0] = False
    lut = np.where(touch, 255, 0).astype(np.uint8)
    return lut[labels] if n > 1 else np.zeros_like(mask)


def raw_foreground(image_bgr: np.ndarray, background: CameraBackground, config: SilhouetteConfig) -> np.ndarray:
    """Uncleaned foreground of one image against its camera's background: (H, W) uint8 {0, 255}.

    Args:
        image_bgr: (H, W, 3) uint8 BGR.
    """
    if background.key is not None:
        fg = chroma_foreground(image_bgr, background.key)
        if background.matte is not None and background.plate is not None:
            x0, y0, w, h = cv2.boundingRect(background.matte)
            roi = (slice(y0, y0 + h), slice(x0, x0 + w))
            differs = plate_foreground(image_bgr[roi], background.plate[roi], config.plate)
            keep = cv2.bitwise_or(cv2.bitwise_not(background.matte[roi]), differs)
            fg[roi] = cv2.bitwise_and(fg[roi], keep)
        return fg
    if background.plate is not None:
        return plate_foreground(image_bgr, background.plate, config.plate)
    raise InputError("this camera's silhouettes come from the take's masks, but the frame has none")


def silhouette(
    image_bgr: np.ndarray,
    background: CameraBackground,
    config: SilhouetteConfig = SilhouetteConfig(),
    given_mask: np.ndarray | None = None,
) -> np.ndarray:
    """One camera's observed silhouette: (H, W) uint8 {0, 255}.

    Args:
        image_bgr: (H, W, 3) uint8 BGR frame.
        background: the camera's background model (`prepare_background`).
        config: silhouette configuration.
        given_mask: (H, W) bool or uint8 mask from the take; used as it is (binarised at half range)
            when the method is "take" or "auto".
    """
    if given_mask is not None and config.method in ("take", "auto"):
        if given_mask.shape != image_bgr.shape[:2]:
            raise InputError(f"take mask shape {given_mask.shape} differs from image {image_bgr.shape[:2]}")
        if given_mask.dtype == np.bool_:
            return given_mask.astype(np.uint8) * 255
        return np.where(given_mask > 127, 255, 0).astype(np.uint8)
    if config.method == "take":
        raise InputError("silhouette method 'take' needs masks in the take, and this frame has none")
    # Refined after the clean-up, which leaves the subject's components only: the filter runs on their box.
    cleaned = clean_mask(raw_foreground(image_bgr, background, config), config.cleanup)
    return refine_outline(image_bgr, cleaned, config.refine)
