"""Tileable procedural noise images and periodic texture lookup, shared by the room and the clothing.

All functions are deterministic given their `numpy.random.Generator`.
"""

from __future__ import annotations

import cv2
import numpy as np

_REMAP_WIDTH = 1024


def value_noise(size: int, cells: int, rng: np.random.Generator) -> np.ndarray:
    """Smooth tileable value noise.

    Args:
        size: output side S in texels.
        cells: number of random lattice cells across the tile (frequency), 1 <= cells <= size.
        rng: random generator.

    Returns:
        (S, S) float32, zero mean, unit standard deviation, periodic in both directions.
    """
    grid = rng.standard_normal((cells, cells)).astype(np.float32)
    tiled = np.tile(grid, (3, 3))
    big = cv2.resize(tiled, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
    out = big[size : 2 * size, size : 2 * size]
    out = out - out.mean()
    return (out / max(float(out.std()), 1e-6)).astype(np.float32)


def fractal_noise(size: int, base_cells: int, octaves: int, rng: np.random.Generator, gain: float = 0.55) -> np.ndarray:
    """Multi-scale (fractal) tileable noise: octaves of `value_noise` at doubling frequencies.

    Returns:
        (S, S) float32, zero mean, unit standard deviation.
    """
    out = np.zeros((size, size), np.float32)
    amp = 1.0
    for k in range(octaves):
        cells = min(size, base_cells * 2**k)
        out += amp * value_noise(size, cells, rng)
        amp *= gain
    out -= out.mean()
    return out / max(float(out.std()), 1e-6)


def sample_periodic(texture: np.ndarray, uv_texels: np.ndarray) -> np.ndarray:
    """Bilinear lookup in a periodic texture.

    Args:
        texture: (S, S) or (S, S, C) float32 (or uint8) texture.
        uv_texels: (N, 2) float coordinates (column, row) in texels; wrapped around the tile.

    Returns:
        (N,) or (N, C) array of the texture's dtype.
    """
    n = uv_texels.shape[0]
    rows = max(1, -(-n // _REMAP_WIDTH))
    m = np.zeros((rows * _REMAP_WIDTH, 2), np.float32)
    m[:n] = uv_texels
    # OpenCV maps are limited to 32767 per side: lay the points out as a (rows, 1024) block.
    out = cv2.remap(texture, m.reshape(rows, _REMAP_WIDTH, 2), None, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.reshape((rows * _REMAP_WIDTH,) + texture.shape[2:])[:n]
