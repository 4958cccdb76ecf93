"""Cues of an opened take (`skintrack.take.take.Take`): sample frames, backgrounds, one frame's cues."""

from __future__ import annotations

import logging

import numpy as np

from skintrack.cues.extract import CueConfig, CueExtractor, FrameCues
from skintrack.errors import InputError
from skintrack.take.take import Take, TakeFrame

log = logging.getLogger(__name__)


def sample_take_images(take: Take, n_samples: int = 12,
                       camera_indices: list[int] | None = None) -> list[list[np.ndarray]]:
    """Per camera (all, or those of `camera_indices`), up to `n_samples` (H, W, 3) uint8 BGR frames
    spread evenly over the take.

    A sample of a video is a frame near its target that is cheap to decode: a key frame, or the frame
    nearest to it among those decoded without the non-reference frames (`Take.sample_images`).
    """
    if n_samples < 1:
        raise InputError(f"n_samples must be >= 1, got {n_samples}")
    if take.n_frames == 0:
        raise InputError("the take has no frames", take.path)
    wanted = set(np.unique(np.linspace(0, take.n_frames - 1, min(n_samples, take.n_frames)).round().astype(int)).tolist())
    return take.sample_images(sorted(wanted), camera_indices)


def masks_are_silhouettes(take: Take, config: CueConfig) -> bool:
    """True when the take's masks are the silhouettes (method "take", or "auto" on a take with masks),
    False when the silhouettes are keyed from the images."""
    method = config.silhouette.method
    return method == "take" or (method == "auto" and bool(take.has_masks))


def extractor_for_take(take: Take, config: CueConfig = CueConfig(), n_samples: int = 12,
                       camera_indices: list[int] | None = None) -> CueExtractor:
    """A `CueExtractor` for `take` (all its cameras, or those of `camera_indices`, in that order) with
    backgrounds prepared from sample frames (unless masks are used)."""
    n = len(take.cameras) if camera_indices is None else len(camera_indices)
    if config.silhouette.method == "take" and not take.has_masks:
        raise InputError("silhouette method 'take' needs masks, and the take has none", take.path)
    extractor = CueExtractor(config, n)
    if masks_are_silhouettes(take, config):
        return extractor
    try:
        extractor.prepare(sample_take_images(take, n_samples, camera_indices))
    except BaseException:
        extractor.close()  # its worker threads
        raise
    return extractor


def cues_at_frame(
    take: Take, frame: int, config: CueConfig = CueConfig(), n_samples: int = 12,
    camera_indices: list[int] | None = None,
) -> tuple[TakeFrame, FrameCues]:
    """The take frame `frame` and its cues, flow from frame - 1 (no flow at frame 0).

    Args:
        take: an opened take.
        frame: take frame index, 0 <= frame < take.n_frames.
        camera_indices: the cameras the cues are for, in that order (default all); the TakeFrame
            keeps every camera.
    """
    if not 0 <= frame < take.n_frames:
        raise InputError(f"frame {frame} is outside 0-{take.n_frames - 1}", take.path)
    idx = list(range(len(take.cameras))) if camera_indices is None else list(camera_indices)
    use_masks = masks_are_silhouettes(take, config)
    with extractor_for_take(take, config, n_samples, camera_indices=camera_indices) as extractor:
        result = None
        for tf in take.frames(max(frame - 1, 0), frame + 1, masks=use_masks):
            masks = None if tf.masks is None else [tf.masks[i] for i in idx]
            result = (tf, extractor.process(tf.index, [tf.images[i] for i in idx], masks))
    if result is None:
        raise InputError(f"frame {frame} could not be read", take.path)
    return result
