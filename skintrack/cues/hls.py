"""Exact 8-bit HLS of BGR pixels, and the chroma key's per-pixel test on it: the same on every machine.

OpenCV's `COLOR_BGR2HLS_FULL` rounds differently with its version and the processor's code path: on an
AMD EPYC (2026-12-25), opencv-python-headless 5.1.0.95 gives the lightness of a quarter of all colours
one more than 4.14.0.94 (it rounds x.5 up where 4.14 rounds it to even), the saturation of 2.3 % and the
hue of 1.1 % differ by one, and the 8-bit hue of either is up to 1.5 units off the exact value. The
silhouettes, and so a whole track, then differed between installs. Here every value is the exact one,
rounded half to even, computed in integers:

* lightness L = (max + min) / 2 of the 0-255 channels;
* saturation S = 255 (max - min) / (max + min) where max + min < 255, else 255 (max - min) / (510 - max - min);
  0 for greys (max = min);
* hue H on OpenCV's full-range scale, 256 units for the whole circle (H = hue in degrees x 256 / 360,
  256 wrapping to 0); 0 for greys. The hue in degrees is 60 (g - b) / (max - min) where red is largest,
  120 + 60 (b - r) / (max - min) where green is, else 240 + 60 (r - g) / (max - min).

Lightness equals OpenCV 4.14's on every colour and saturation is within one unit of it; hue within two
(OpenCV's full-range hue is scaled by 255 / 360, and rounded in floating point).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from skintrack.errors import InputError
from skintrack.kernels import readonly


@numba.njit(cache=True, nogil=True)
def _round_half_even(p: int, q: int) -> int:
    """p / q rounded to the nearest integer, ties to even; p >= 0, q > 0."""
    n = p // q
    twice = 2 * (p - n * q)
    if twice > q or (twice == q and n % 2 == 1):
        n += 1
    return n


@numba.njit(cache=True, nogil=True)
def _pixel_hls(b: int, g: int, r: int) -> tuple[int, int, int]:
    """(H, L, S) of one pixel, each 0-255 (module docstring)."""
    top = max(max(r, g), b)
    low = min(min(r, g), b)
    total = top + low
    light = _round_half_even(total, 2)
    d = top - low
    if d == 0:
        return 0, light, 0
    den = total if total < 255 else 510 - total
    sat = _round_half_even(255 * d, den)
    # hue x 256 / 360 = (128 num + 256 k d) / (3 d), sector k = 0 (red largest), 1 (green), 2 (blue)
    if top == r:
        p = 128 * (g - b)
    elif top == g:
        p = 128 * (b - r) + 256 * d
    else:
        p = 128 * (r - g) + 512 * d
    q = 3 * d
    if p < 0:
        p += 256 * q
    return _round_half_even(p, q) % 256, light, sat


@numba.njit(cache=True, nogil=True)
def _hls_kernel(image, out):
    """image (H, W, 3) uint8 BGR -> out (H, W, 3) uint8 H, L, S."""
    for i in range(image.shape[0]):
        for j in range(image.shape[1]):
            h, l, s = _pixel_hls(np.int64(image[i, j, 0]), np.int64(image[i, j, 1]), np.int64(image[i, j, 2]))
            out[i, j, 0] = h
            out[i, j, 1] = l
            out[i, j, 2] = s


@numba.njit(cache=True, nogil=True)
def _hue_table_kernel(hue_deg, hue_tolerance_deg, ok):
    """ok (3, 511, 256) bool: [sector, num + 255, span] whether the hue of a colour whose largest channel
    is red (sector 0), green (1) or blue (2), with max - min = span >= 1 and num = g - b, b - r or r - g,
    is within hue_tolerance_deg of hue_deg (degrees): abs((hue - hue_deg + 180) % 360 - 180) <= tolerance,
    with the modulo by steps of 360 (exact here: Sterbenz)."""
    for sector in range(3):
        for num in range(-255, 256):
            for span in range(1, 256):
                if abs(num) > span:
                    continue
                hue = 120.0 * sector + float(num) / float(span) * 60.0
                if hue < 0.0:
                    hue += 360.0  # (-60, 0): as hue % 360
                m = hue - hue_deg + 180.0
                while m < 0.0:
                    m += 360.0
                while m >= 360.0:
                    m -= 360.0
                ok[sector, num + 255, span] = abs(m - 180.0) <= hue_tolerance_deg


@numba.njit(cache=True, nogil=True)
def _key_table_kernel(light_ok, sat_min_span, hue_ok, bits):
    """bits (2**21,) uint8: bit (b << 16 | g << 8 | r) set where that colour is key: light_ok (511,)
    bool, whether max + min gives a lightness in the key's range; sat_min_span (511,) int64, the smallest
    max - min (>= 1) whose saturation is in it at that max + min (`_range_tables`); hue_ok
    (`_hue_table_kernel`)."""
    for b in range(256):
        for g in range(256):
            for r8 in range(32):
                byte = 0
                for k in range(8):
                    r = 8 * r8 + k
                    # the largest channel, ties to red, then green (the hue formula's order)
                    if r >= g and r >= b:
                        top, low, sector, num = r, min(g, b), 0, g - b
                    elif g >= b:
                        top, low, sector, num = g, min(r, b), 1, b - r
                    else:
                        top, low, sector, num = b, min(r, g), 2, r - g
                    total = top + low
                    if top - low >= sat_min_span[total] and light_ok[total] and hue_ok[sector, num + 255, top - low]:
                        byte |= 1 << k
                bits[(b << 13) | (g << 5) | r8] = byte


@numba.njit(cache=True, nogil=True)
def _key_lookup_kernel(image, bits, out):
    """out (H, W) uint8: 0 where the colour of image (H, W, 3) uint8 BGR is key in `bits`, else 255."""
    for i in range(image.shape[0]):
        for j in range(image.shape[1]):
            c = (np.int64(image[i, j, 0]) << 16) | (np.int64(image[i, j, 1]) << 8) | np.int64(image[i, j, 2])
            out[i, j] = 0 if (bits[c >> 3] >> (c & 7)) & 1 else 255


def check_bgr8(image_bgr: np.ndarray, what: str = "image") -> np.ndarray:
    """image_bgr itself, once it is an (H, W, 3) uint8 array; else an InputError naming `what` (another
    dtype is never cast: 16-bit or float values would wrap)."""
    if not isinstance(image_bgr, np.ndarray) or image_bgr.ndim != 3 or image_bgr.shape[2] != 3 \
            or image_bgr.dtype != np.uint8:
        raise InputError(f"{what} must be an (H, W, 3) uint8 BGR array, got shape "
                         f"{getattr(image_bgr, 'shape', None)} dtype {getattr(image_bgr, 'dtype', None)}")
    return image_bgr


def _round_half_even_np(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """`_round_half_even` on int64 arrays (p >= 0, q > 0)."""
    n = p // q
    twice = 2 * (p - n * q)
    return n + ((twice > q) | ((twice == q) & (n % 2 == 1)))


def _range_tables(saturation_min: int, lightness_min: int, lightness_max: int) -> tuple[np.ndarray, np.ndarray]:
    """`_key_table_kernel`'s tables over max + min = 0..510: (511,) bool, the lightness in [lightness_min,
    lightness_max]; (511,) int64, the smallest max - min >= 1 with a saturation >= saturation_min (1024:
    none; at a fixed max + min the saturation grows with max - min, so every larger one is in too)."""
    total = np.arange(511, dtype=np.int64)
    light = _round_half_even_np(total, np.full_like(total, 2))
    light_ok = (light >= lightness_min) & (light <= lightness_max)
    span = np.arange(1, 256, dtype=np.int64)[None, :]
    den = np.where(total < 255, total, 510 - total)[:, None]
    keyed = (span <= den) & (_round_half_even_np(255 * span, np.maximum(den, 1)) >= saturation_min)
    first = np.where(keyed.any(axis=1), np.argmax(keyed, axis=1) + 1, 1024)
    return light_ok, first.astype(np.int64)


@dataclass(frozen=True, eq=False)
class KeyTable:
    """Which of the 2**24 colours a chroma key takes for background, one bit each (2 MiB), so that an
    image is keyed by one lookup a pixel. Build with `KeyTable.of`.

    Attributes:
        bits: (2**21,) uint8; bit (b << 16 | g << 8 | r) is set where that BGR colour is key.
    """

    bits: np.ndarray

    @classmethod
    def of(cls, hue_deg: float, hue_tolerance_deg: float, saturation_min: int, lightness_min: int,
           lightness_max: int) -> "KeyTable":
        """The colours whose exact hue is within `hue_tolerance_deg` degrees of `hue_deg` (circularly;
        greys have none), whose 8-bit saturation (`to_hls`) is at least `saturation_min` and whose 8-bit
        lightness is in [`lightness_min`, `lightness_max`]. About 30 ms."""
        light_ok, sat_min_span = _range_tables(int(saturation_min), int(lightness_min), int(lightness_max))
        hue_ok = np.zeros((3, 511, 256), dtype=np.bool_)
        _hue_table_kernel(float(hue_deg), float(hue_tolerance_deg), hue_ok)
        bits = np.zeros(1 << 21, dtype=np.uint8)
        _key_table_kernel(light_ok, sat_min_span, hue_ok, bits)
        return cls(bits)

    def foreground(self, image_bgr: np.ndarray) -> np.ndarray:
        """(H, W) uint8 {0, 255}: 255 where the pixel of image_bgr (H, W, 3) uint8 BGR is not key."""
        image = readonly(check_bgr8(image_bgr), np.uint8)
        out = np.empty(image.shape[:2], dtype=np.uint8)
        _key_lookup_kernel(image, self.bits, out)
        return out


def to_hls(image_bgr: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR -> (H, W, 3) uint8 exact H, L, S (module docstring)."""
    image = readonly(check_bgr8(image_bgr), np.uint8)
    out = np.empty(image.shape, dtype=np.uint8)
    _hls_kernel(image, out)
    return out
