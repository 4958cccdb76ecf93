"""Cues of an opened take (`skintrack.take.take.Take`): sample frames, backgrounds, one frame's cues."""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from skintrack.cues import blazepose
from skintrack.cues.chroma import estimate_chroma_key, keyed_border_fraction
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


#: Median share of a camera's image-border band that its chroma key must call background for the key to
#: fit the take ("auto" silhouettes): 0.99-1.00 in every camera of the rendered chroma rooms (the shared
#: sample takes), 0.18-0.36 in the shared real take's lab.
CHROMA_BORDER_MIN = 0.6
#: Sample frames per camera of a take's backgrounds (`extractor_for_take`).
BACKGROUND_SAMPLES = 12
#: Sample frames per camera the "auto" choice looks at: this many of the background samples, spread
#: over them (the choice decodes the background samples, and the extractor reuses them).
AUTO_SAMPLES = 3
#: Where the first camera's first frame alone gives a border share below this, the key does not fit
#: without sampling the take (the shared real take's cam01: 0.33; keyed renders 0.99-1.00).
CHROMA_QUICK_MAX = 0.45


def chroma_fits(samples_bgr: list[list[np.ndarray]], config: CueConfig,
                minimum: float = CHROMA_BORDER_MIN) -> tuple[bool, str]:
    """Whether a chroma key fits every camera of a take, and why (a short phrase for the log).

    Args:
        samples_bgr: per camera, (H, W, 3) uint8 BGR sample frames.
        minimum: the border share every camera needs (`CHROMA_BORDER_MIN`).
    """
    fractions = []
    for c, samples in enumerate(samples_bgr):
        try:
            key = estimate_chroma_key(samples, config.silhouette.chroma)
        except InputError as e:
            return False, f"camera {c + 1} has no chroma key ({e.problem})"
        fractions.append(float(np.median([keyed_border_fraction(im, key) for im in samples])))
    worst = int(np.argmin(fractions))
    listing = ", ".join(f"{f:.2f}" for f in fractions)
    if fractions[worst] < minimum:
        return False, f"the key colour frames too little of the views (border share {listing}, need {CHROMA_BORDER_MIN})"
    return True, f"the key colour frames every view (border share {listing})"


def _looked_at(samples: list[list[np.ndarray]]) -> list[list[np.ndarray]]:
    """The `AUTO_SAMPLES` of each camera's samples the "auto" choice looks at, spread over them."""
    return [[s[i] for i in np.unique(np.linspace(0, len(s) - 1, min(AUTO_SAMPLES, len(s))).round().astype(int))]
            for s in samples]


def _chroma_fits_take(take: Take, config: CueConfig,
                      camera_indices: list[int] | None) -> tuple[bool, str, list[list[np.ndarray]] | None]:
    """`chroma_fits` on the take's samples, after a look at the first camera's first frame alone: where
    its key clearly does not fit, the answer is no without seeking through the take (in an ordinary
    room, half a second of seeking through long-GOP HD videos). Also returns, where the key fits, the
    background samples decoded on the way (per camera, `BACKGROUND_SAMPLES` each), else None."""
    idx = list(range(len(take.cameras))) if camera_indices is None else list(camera_indices)
    # The first frame of the first camera alone, where it is clearly not keyed (nothing to seek to).
    fits, why = chroma_fits(take.sample_images([0], idx[:1]), config, minimum=CHROMA_QUICK_MAX)
    if not fits:
        return False, why + " at the first camera's first frame", None
    samples = sample_take_images(take, BACKGROUND_SAMPLES, idx)  # every camera at once, in threads
    fits, why = chroma_fits(_looked_at(samples), config)
    return fits, why, samples if fits else None


@dataclass(frozen=True, eq=False)
class ResolvedSilhouettes:
    """`resolve_sampled`'s result.

    Attributes:
        config: the cue configuration with the silhouette method made concrete.
        samples: per camera (those the choice was made for), the background samples (`BACKGROUND_SAMPLES`
            (H, W, 3) uint8 BGR frames, `sample_take_images`) the "auto" choice decoded to choose the
            chroma key, for `extractor_for_take`; None where it decoded none.
    """

    config: CueConfig
    samples: list[list[np.ndarray]] | None = None


def resolve_silhouettes(take: Take, config: CueConfig, camera_indices: list[int] | None = None) -> CueConfig:
    """`config` with an "auto" silhouette method made concrete for `take`, saying why in a log line.

    "auto" is the take's masks when it has them; else the chroma key where it fits every camera
    (`chroma_fits`); else the person segmentation (`person.py`) when its runtime is installed; else
    the chroma key, with a warning naming the extra that would do better.
    """
    return resolve_sampled(take, config, camera_indices).config


def resolve_sampled(take: Take, config: CueConfig, camera_indices: list[int] | None = None) -> ResolvedSilhouettes:
    """`resolve_silhouettes`, with the background samples the choice decoded (a tracker hands them to
    `extractor_for_take` instead of decoding them again: about 0.7 s for 4 cameras of 1034 x 778)."""
    method = config.silhouette.method
    if method != "auto":
        return ResolvedSilhouettes(config)
    samples = None
    if take.has_masks:
        chosen, why = "take", "the take has masks"
    else:
        fits, why, samples = _chroma_fits_take(take, config, camera_indices)
        if fits:
            chosen = "chroma"
        elif blazepose.available():
            chosen = "person"
        else:
            chosen = "chroma"
            log.warning("%s: %s, and the person segmentation is not installed (pip install "
                        "'skintrack[person]'): keying anyway", take.path, why)
    log.info("silhouettes: %s (%s)", chosen, why)
    return ResolvedSilhouettes(dataclasses.replace(config, silhouette=dataclasses.replace(config.silhouette, method=chosen)),
                               samples)


def masks_are_silhouettes(take: Take, config: CueConfig) -> bool:
    """True when the take's masks are the silhouettes (method "take", or "auto" on a take with masks),
    False when the silhouettes are keyed from the images."""
    method = config.silhouette.method
    return method == "take" or (method == "auto" and bool(take.has_masks))


def extractor_for_take(take: Take, config: CueConfig = CueConfig(), n_samples: int = BACKGROUND_SAMPLES,
                       camera_indices: list[int] | None = None,
                       samples: list[list[np.ndarray]] | None = None) -> CueExtractor:
    """A `CueExtractor` for `take` (all its cameras, or those of `camera_indices`, in that order) with
    backgrounds prepared from sample frames (unless masks are used): `samples` (per camera, those
    `resolve_sampled` decoded) or `n_samples` per camera decoded here."""
    n = len(take.cameras) if camera_indices is None else len(camera_indices)
    if config.silhouette.method == "take" and not take.has_masks:
        raise InputError("silhouette method 'take' needs masks, and the take has none", take.path)
    extractor = CueExtractor(config, n)
    if masks_are_silhouettes(take, config) or config.silhouette.method == "person":
        return extractor  # no background to prepare
    try:
        extractor.prepare(samples if samples is not None else sample_take_images(take, n_samples, camera_indices))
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
