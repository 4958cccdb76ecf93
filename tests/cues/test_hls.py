"""The exact 8-bit HLS (`skintrack.cues.hls`) and the chroma key's colour table, on every colour."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from skintrack.cues.chroma import ChromaKey, chroma_foreground
from skintrack.cues.hls import KeyTable, to_hls
from skintrack.errors import InputError
from tests.cues.synthetic import exact_hue_deg, rgb_cube_slab


def _reference(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """float64 exact hue in degrees (NaN for greys) and the H, L, S of the module docstring from it.

    Rounding the float64 quotients with np.rint is exact: a quotient of two integers below 2**20 is
    either a tie (n + 0.5, which float64 holds exactly) or at least 1 / (2 * 3 * 255) from one."""
    hue = exact_hue_deg(pixels)
    channels = pixels.astype(np.float64)
    top, low = channels.max(axis=-1), channels.min(axis=-1)
    total = top + low
    sat = np.where(top > low, 255.0 * (top - low) / np.maximum(np.where(total < 255, total, 510.0 - total), 1.0), 0.0)
    h8 = np.where(np.isnan(hue), 0.0, np.rint(np.nan_to_num(hue) * 256.0 / 360.0) % 256.0)
    return hue, h8, np.rint(total / 2.0), np.rint(sat)


def test_hls_is_the_exact_value_rounded_half_to_even_on_every_colour():
    for start in range(0, 256, 64):
        pixels = rgb_cube_slab(np.arange(start, start + 64))
        got = to_hls(pixels).astype(np.float64)
        _, h8, l8, s8 = _reference(pixels)
        assert np.array_equal(got[..., 0], h8) and np.array_equal(got[..., 1], l8) and np.array_equal(got[..., 2], s8)


def test_hls_is_within_one_unit_of_opencvs():
    """OpenCV's HLS_FULL with the installed build (its rounding differs with version and processor):
    lightness and saturation within 1, hue within 2 units (its 8-bit hue is up to 1.5 units off the
    exact one)."""
    pixels = rgb_cube_slab(np.arange(256))[::7]
    ours = to_hls(pixels).astype(np.int64)
    theirs = cv2.cvtColor(pixels, cv2.COLOR_BGR2HLS_FULL).astype(np.int64)
    hue = (ours[..., 0] - theirs[..., 0] + 128) % 256 - 128
    assert np.abs(hue).max() <= 2, cv2.__version__
    assert np.abs(ours[..., 1:] - theirs[..., 1:]).max() <= 1, cv2.__version__


@pytest.mark.parametrize("key", [(230.0088, 40.0, 140, 30, 129), (5.0, 20.0, 1, 1, 254), (355.0, 20.0, 100, 20, 230),
                                 (90.0, 179.0, 1, 1, 254), (120.0, 35.5, 0, 0, 255), (240.0, 30.0, 256, 0, 255)])
def test_the_key_table_takes_exactly_the_colours_of_the_key(key):
    """Every colour: key iff its exact hue is within the tolerance (degrees, circular; greys never) and
    its 8-bit saturation and lightness in range; the last key's saturation bound keys nothing."""
    hue_deg, tol, s_lo, l_lo, l_hi = key
    table = KeyTable.of(*key)
    for start in range(0, 256, 128):
        pixels = rgb_cube_slab(np.arange(start, start + 128))
        hue, _, l8, s8 = _reference(pixels)
        distance = np.abs((hue - hue_deg + 180.0) % 360.0 - 180.0)
        expected = (distance <= tol) & (s8 >= s_lo) & (l8 >= l_lo) & (l8 <= l_hi)
        got = table.foreground(pixels) == 0
        assert np.array_equal(got, expected), int((got != expected).sum())


def test_chroma_foreground_keeps_the_keys_bounds_rounded_inwards():
    """A ChromaKey's fractional bounds: saturation and lightness minimums rounded up, the maximum down."""
    pixels = rgb_cube_slab(np.arange(128, 160))
    key = ChromaKey(hue_deg=240.0, hue_tolerance_deg=40.0, saturation_min=99.5, lightness_min=20.2, lightness_max=200.8)
    hue, _, l8, s8 = _reference(pixels)
    distance = np.abs((hue - 240.0 + 180.0) % 360.0 - 180.0)
    expected = (distance <= 40.0) & (s8 >= 100) & (l8 >= 21) & (l8 <= 200)
    assert np.array_equal(chroma_foreground(pixels, key) == 0, expected)
    assert expected.sum() > 10000 and (~expected).sum() > 10000


def test_the_key_of_a_non_contiguous_image_and_of_a_view_is_the_same():
    pixels = rgb_cube_slab(np.arange(8))
    table = KeyTable.of(240.0, 40.0, 50, 20, 230)
    full = table.foreground(pixels)
    assert np.array_equal(table.foreground(pixels[:, ::3]), full[:, ::3])
    assert np.array_equal(table.foreground(pixels[::2].copy()), full[::2])


@pytest.mark.parametrize("image", [np.zeros((4, 4, 3), np.uint16), np.zeros((4, 4, 3), np.float32),
                                   np.zeros((4, 4), np.uint8), np.zeros((4, 4, 4), np.uint8), [[0, 0, 0]]])
def test_an_image_that_is_not_8_bit_bgr_is_refused_not_cast(image):
    table = KeyTable.of(240.0, 40.0, 50, 20, 230)
    with pytest.raises(InputError, match="uint8 BGR"):
        table.foreground(image)
    with pytest.raises(InputError, match="uint8 BGR"):
        to_hls(image)
