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
        cells: number of random lattice cells across the tile (frequency); lowered to the nearest
            divisor of `size`.
        rng: random generator.

    Returns:
        (S, S) float32, zero mean, unit standard deviation, periodic in both directions.
    """
    # An integer number of texels per cell keeps the tile exactly periodic.
    cells = max(c for c in range(1, min(cells, size) + 1) if size % c == 0)
    grid = rng.standard_normal((cells, cells)).astype(np.float32)
    # Wrap-pad by 2 cells (the cubic kernel's reach), enlarge, crop the central tile: periodic result.
    pad = 2
    tiled = np.pad(grid, pad, mode="wrap")
    scale = size // cells
    full = (cells + 2 * pad) * scale
    big = cv2.resize(tiled, (full, full), interpolation=cv2.INTER_CUBIC)
    start = pad * scale
    out = big[start : start + size, start : start + size]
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
