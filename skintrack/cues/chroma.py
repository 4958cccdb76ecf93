"""HLS chroma keying (Ballan & Cortelazzo 2008): a pixel is background when its hue is close to the key
colour's and its saturation and lightness lie in the key's range.

Hue, lightness and saturation are skintrack's exact 8-bit HLS (`skintrack.cues.hls`, the same on every
machine and OpenCV build): hue on OpenCV's full-range scale, [0, 256) for the whole circle, lightness and
saturation in [0, 255]; configuration and results state hue in degrees. A key is applied through its
table of all 2**24 colours (`ChromaKey.table`), and the hue test there is exact, in degrees.

The key (`ChromaKey`) is either given or estimated from sample images of one camera
(`estimate_chroma_key`): the dominant hue of well-saturated pixels in a band along the image border,
then robust percentiles of the saturation and lightness of the border pixels of that hue.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import numpy as np

from skintrack.cues.hls import KeyTable, check_bgr8, to_hls
from skintrack.errors import InputError

#: Hue units per degree on OpenCV's full-range 8-bit HLS scale.
_HUE_PER_DEG = 256.0 / 360.0

@dataclass(frozen=True)
class ChromaConfig:
    """Chroma keying thresholds. `None` for hue, saturation or lightness bounds means: estimate it.

    Attributes:
        key_hue_deg: hue of the key colour in degrees [0, 360) (blue ~ 230-240), or None to estimate.
        hue_tolerance_deg: largest circular hue distance of a background pixel from the key hue.
        saturation_min: smallest saturation (0-255) of a background pixel, or None to estimate.
        lightness_min: smallest lightness (0-255) of a background pixel, or None to estimate.
        lightness_max: largest lightness (0-255) of a background pixel, or None to estimate.
        border_fraction: width of the band along the image border sampled for estimation, as a
            fraction of the smaller image side.
        vote_saturation_min: pixels less saturated than this do not vote for the key hue.
        estimate_percentile: lower/upper percentile of the key pixels' saturation and lightness
            taken as their range (robust to the few subject pixels in the band).
        saturation_margin: subtracted from the estimated saturation lower bound.
        lightness_margin: widens the estimated lightness range on both sides (uneven lighting).
        outlier_sigmas: border pixels of the key hue farther than this many robust standard deviations
            (1.4826 MAD) from the median saturation or lightness are ignored by the estimation.
    """

    key_hue_deg: float | None = None
    hue_tolerance_deg: float = 40.0
    saturation_min: float | None = None
    lightness_min: float | None = None
    lightness_max: float | None = None
    border_fraction: float = 0.05
    vote_saturation_min: float = 60.0
    estimate_percentile: float = 1.0
    saturation_margin: float = 35.0
    lightness_margin: float = 35.0
    outlier_sigmas: float = 4.0

    def __post_init__(self) -> None:
        if self.key_hue_deg is not None and not np.isfinite(self.key_hue_deg):
            raise InputError(f"chroma key hue must be finite, got {self.key_hue_deg}")
        if not 0.0 < self.hue_tolerance_deg < 180.0:
            raise InputError(f"chroma hue tolerance must be in (0, 180) degrees, got {self.hue_tolerance_deg}")
        for name in ("saturation_min", "lightness_min", "lightness_max"):
            value = getattr(self, name)
            if value is not None and not 0.0 <= value <= 255.0:
                raise InputError(f"chroma {name} must be in [0, 255], got {value}")
        if not 0.0 < self.border_fraction <= 0.5:
            raise InputError(f"chroma border_fraction must be in (0, 0.5], got {self.border_fraction}")
        if not 0.0 <= self.estimate_percentile < 50.0:
            raise InputError(f"chroma estimate_percentile must be in [0, 50), got {self.estimate_percentile}")


@dataclass(frozen=True)
class ChromaKey:
    """A resolved chroma key: background iff hue within tolerance and S, L inside their ranges.

    Attributes:
        hue_deg: key hue, degrees [0, 360).
        hue_tolerance_deg: circular hue tolerance, degrees.
        saturation_min: background saturation lower bound (0-255).
        lightness_min, lightness_max: background lightness range (0-255).
    """

    hue_deg: float
    hue_tolerance_deg: float
    saturation_min: float
    lightness_min: float
    lightness_max: float

    @cached_property
    def table(self) -> KeyTable:
        """The colours this key takes for background (`KeyTable`; built at the first use, about 30 ms):
        exact hue within the tolerance, 8-bit saturation >= ceil(saturation_min), 8-bit lightness in
        [ceil(lightness_min), floor(lightness_max)]."""
        return KeyTable.of(self.hue_deg, self.hue_tolerance_deg, int(np.ceil(self.saturation_min)),
                           int(np.ceil(self.lightness_min)), int(np.floor(self.lightness_max)))


def _border_band(image: np.ndarray, fraction: float) -> np.ndarray:
    """(N, C) pixels of the band of width fraction * min(H, W) along all four image sides."""
    h, w = image.shape[:2]
    b = max(1, int(round(fraction * min(h, w))))
    parts = [image[:b].reshape(-1, image.shape[2]), image[h - b :].reshape(-1, image.shape[2])]
    if h > 2 * b:
        parts += [image[b : h - b, :b].reshape(-1, image.shape[2]), image[b : h - b, w - b :].reshape(-1, image.shape[2])]
    return np.concatenate(parts, axis=0)


def estimate_chroma_key(images_bgr: Sequence[np.ndarray], config: ChromaConfig = ChromaConfig()) -> ChromaKey:
    """Estimate one camera's chroma key from sample images of it.

    The key hue (unless given) is the peak of a circularly smoothed hue histogram of the saturated
    pixels in the image-border band, refined by the circular mean of the votes within the tolerance.
    Unset saturation and lightness bounds come from percentiles of the band pixels of that hue.

    Args:
        images_bgr: one or more (H, W, 3) uint8 BGR images of the same camera.
        config: thresholds; given values are kept as they are.

    Raises:
        InputError: no images, or the border shows no saturated colour to key on.
    """
    if len(images_bgr) == 0:
        raise InputError("chroma key estimation needs at least one image")
    band = _border_hls(images_bgr, config.border_fraction)
    # The channels are uint8: every statistic below is taken exactly on 256-bin histograms and
    # per-value lookup tables (the band holds millions of pixels).
    hue, light, sat = band[:, 0], band[:, 1], band[:, 2]
    levels = np.arange(256.0)
    voters = (sat >= config.vote_saturation_min) & (light > 10) & (light < 245)
    tol = config.hue_tolerance_deg * _HUE_PER_DEG
    if config.key_hue_deg is not None:
        centre = (config.key_hue_deg % 360.0) * _HUE_PER_DEG
    else:
        centre = _voted_hue(hue[voters], band.shape[0], tol)
    keyed = voters & (_circular_distance(levels, centre) <= tol)[hue]
    if np.count_nonzero(keyed) < 100 and (
        config.saturation_min is None or config.lightness_min is None or config.lightness_max is None
    ):
        raise InputError("cannot estimate the chroma key range: too few border pixels have the key hue")
    keyed = _without_outliers(keyed, (sat, light), config.outlier_sigmas)
    s_min, l_min, l_max = _key_ranges(sat[keyed], light[keyed], config)
    if l_max < l_min:
        raise InputError(f"chroma lightness range is empty: [{l_min}, {l_max}]")
    return ChromaKey(
        hue_deg=centre / _HUE_PER_DEG,
        hue_tolerance_deg=config.hue_tolerance_deg,
        saturation_min=s_min,
        lightness_min=l_min,
        lightness_max=l_max,
    )


def _border_hls(images_bgr: Sequence[np.ndarray], border_fraction: float) -> np.ndarray:
    """(N, 3) uint8 HLS_FULL pixels of the border bands (`_border_band`) of all images, each checked to
    be an (H, W, 3) uint8 BGR image."""
    bands = []
    for image in images_bgr:
        check_bgr8(image)
        # Only the border band votes: convert just its pixels (HLS is per pixel), not the whole frame.
        bands.append(to_hls(_border_band(image, border_fraction)[:, None, :])[:, 0, :])
    return np.concatenate(bands, axis=0)


def _voted_hue(voter_hues: np.ndarray, n_band: int, tol: float) -> float:
    """The key hue in 8-bit hue units [0, 256): the peak of the circularly smoothed histogram of
    `voter_hues` ((N,) uint8, the saturated band pixels' hues), refined by the circular mean of the
    votes within `tol` (hue units) of it.

    Raises:
        InputError: fewer than 5 % of the `n_band` band pixels vote.
    """
    levels = np.arange(256.0)
    if voter_hues.size < 0.05 * n_band:
        raise InputError(
            "cannot estimate the chroma key: the image border shows no saturated colour; "
            "give the key hue or use background subtraction"
        )
    hist = np.bincount(voter_hues, minlength=256).astype(np.float64)
    kernel_half = 4
    padded = np.concatenate([hist[-kernel_half:], hist, hist[:kernel_half]])
    smooth = np.convolve(padded, np.ones(2 * kernel_half + 1), mode="valid")
    peak = float(np.argmax(smooth))
    near_hues = _circular_distance(levels, peak) <= tol
    votes = np.where(near_hues, hist, 0.0)
    angles = levels * (2.0 * np.pi / 256.0)
    return float(np.arctan2(votes @ np.sin(angles), votes @ np.cos(angles)) * 256.0 / (2.0 * np.pi)) % 256.0


def _without_outliers(keyed: np.ndarray, channels: tuple[np.ndarray, ...], outlier_sigmas: float) -> np.ndarray:
    """`keyed` ((N,) bool) without the pixels farther than `outlier_sigmas` robust standard deviations
    (1.4826 MAD) from the keyed pixels' median in each of `channels` ((N,) uint8 each, in turn).

    Subject pixels of a similar hue (dark denim against a blue room) are outliers of the key's
    saturation/lightness distribution.
    """
    levels = np.arange(256.0)
    keyed = keyed.copy()
    for channel in channels:
        counts = np.bincount(channel[keyed], minlength=256)
        med = _percentile_of_counts(levels, counts, 50.0)
        sigma = max(1.4826 * _percentile_of_counts(np.abs(levels - med), counts, 50.0), 1.0)
        keyed &= (np.abs(levels - med) <= outlier_sigmas * sigma)[channel]
    return keyed


def _key_ranges(sat: np.ndarray, light: np.ndarray, config: ChromaConfig) -> tuple[float, float, float]:
    """(saturation_min, lightness_min, lightness_max) of the key: the given ones of `config`, the others
    from percentiles of the key pixels' saturations `sat` and lightnesses `light` ((N,) uint8), widened
    by the margins."""
    levels = np.arange(256.0)
    q = config.estimate_percentile
    sat_counts = np.bincount(sat, minlength=256)
    light_counts = np.bincount(light, minlength=256)
    if config.saturation_min is not None:
        s_min = float(config.saturation_min)
    else:
        s_min = float(np.clip(_percentile_of_counts(levels, sat_counts, q) - config.saturation_margin, 1.0, 255.0))
    if config.lightness_min is not None:
        l_min = float(config.lightness_min)
    else:
        l_min = float(np.clip(_percentile_of_counts(levels, light_counts, q) - config.lightness_margin, 1.0, 255.0))
    if config.lightness_max is not None:
        l_max = float(config.lightness_max)
    else:
        l_max = float(np.clip(_percentile_of_counts(levels, light_counts, 100.0 - q) + config.lightness_margin,
                              0.0, 254.0))
    return s_min, l_min, l_max


def _percentile_of_counts(values: np.ndarray, counts: np.ndarray, q: float) -> float:
    """`np.percentile(x, q)` (linear interpolation) of the data holding counts[k] copies of values[k].

    values: (K,) float64 (any order); counts: (K,) int, summing to at least 1.
    """
    order = np.argsort(values, kind="stable")
    v, c = values[order], np.cumsum(counts[order])
    n = int(c[-1])
    if n == 0:
        return float("nan")
    pos = (n - 1) * q / 100.0
    lo = int(np.floor(pos))
    hi = min(lo + 1, n - 1)
    v_lo = v[np.searchsorted(c, lo, side="right")]
    v_hi = v[np.searchsorted(c, hi, side="right")]
    return float(v_lo + (v_hi - v_lo) * (pos - lo))


def _circular_distance(hue: np.ndarray, centre: float) -> np.ndarray:
    """Circular distance on the 256-unit hue circle."""
    d = np.abs(hue - centre) % 256.0
    return np.minimum(d, 256.0 - d)


def keyed_border_fraction(image_bgr: np.ndarray, key: ChromaKey, border_fraction: float = 0.05) -> float:
    """Share of the image-border band (`border_fraction` of the smaller side wide) that `key` calls
    background: about 1 in a chroma room, whose walls frame every view; 0.2-0.35 in an ordinary room
    with some blue in it (the shared real take's gym mats)."""
    check_bgr8(image_bgr)
    band = _border_band(image_bgr, border_fraction)[:, None, :]
    return float(np.count_nonzero(chroma_foreground(band, key) == 0)) / band.shape[0]


def chroma_foreground(image_bgr: np.ndarray, key: ChromaKey) -> np.ndarray:
    """Raw (uncleaned) foreground of one image: (H, W) uint8 {0, 255}, 255 where the pixel is not key
    (`ChromaKey.table`: the hue test exact in degrees, saturation and lightness on the exact 8-bit values).

    Args:
        image_bgr: (H, W, 3) uint8 BGR.
        key: the camera's chroma key.
    """
    return key.table.foreground(image_bgr)
