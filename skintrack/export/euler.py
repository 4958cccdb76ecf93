"""Euler angles in the BVH sense, for the six Tait-Bryan orders, on scipy's `Rotation`.

An order such as "ZXY" lists the rotation channels as a BVH file does; the rotation they stand for
is R = R_Z(a) @ R_X(b) @ R_Y(c) (intrinsic rotations about the moving axes, first channel outermost),
angles in radians here (BVH files store degrees). That is scipy's uppercase (intrinsic) sequence:
``Rotation.from_euler(order, angles)`` / ``as_euler(order)``, which do the conversions here.

Hand-written parts, each kept because a measurement says scipy alone does worse:

* Near gimbal lock scipy snaps: when the middle angle is within 1e-7 rad of +-pi/2 it sets the third
  angle to zero, and the angles then reproduce R only to about 2e-7 (measured, scipy 1.11.1 and 1.17.1).
  `euler_from_matrix` recomputes the first and third angle of those frames (`_unsnap`), so that
  ``matrix_from_euler(euler_from_matrix(R))`` equals R to 1e-15 there too.
* `continuous_euler` (choosing frame by frame the solution nearest the previous frame) has no scipy
  counterpart.

Measured on 2000 frames x 104 bones, order ZYX, median of 5 timeit runs on 2 cores under a load of about 3
(benchmarks/bench_euler.py, 2026-12): `euler_from_matrix` on all 208,000 rotations takes 0.025-0.04 s with
the former hand-written formulas and 0.16 s with scipy 1.17.1 (0.04 s with 1.11.1; newer scipy orthonormalises
every matrix in `from_matrix`), and `continuous_euler` bone by bone, as the BVH export calls it, 5.7-6.1 s with
the former frame-by-frame loop and 0.21 s vectorised (0.08 s with scipy 1.11.1), so that a BVH export of
2000 frames of the 22-bone skeleton went from 1.5-1.8 s to 0.4 s, writing the same values to the printed
digits (but for the sign of some that print as zero).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS = {"X": 0, "Y": 1, "Z": 2}
#: Below this cos(middle angle) scipy may have snapped the third angle to zero (its own threshold is 1e-7
#: on the angle); `_unsnap` recomputes those frames.
_NEAR_LOCK = 1e-6
#: Below this cos(middle angle) the rotation counts as locked: only a combination of the first and third
#: angles is defined, and scipy's answer (third angle 0) reproduces R to 2 * _LOCKED.
_LOCKED = 1e-13


def _check(order: str) -> None:
    if order not in ORDERS:
        raise ValueError(f"Euler order must be one of {ORDERS}, got {order!r}")


def matrix_from_euler(angles: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) angles (radians, in channel order) -> (..., 3, 3) float64 R = R_a0 @ R_a1 @ R_a2."""
    _check(order)
    a = np.asarray(angles, dtype=np.float64)
    if a.shape[-1:] != (3,):
        raise ValueError(f"angles must be (..., 3), got {a.shape}")
    flat = a.reshape(-1, 3)
    if flat.shape[0] == 0:
        return np.zeros(a.shape[:-1] + (3, 3))
    return Rotation.from_euler(order, flat).as_matrix().reshape(a.shape[:-1] + (3, 3))


def euler_from_matrix(R: np.ndarray, order: str) -> np.ndarray:
    """Angles (..., 3), radians, with matrix_from_euler(angles, order) == R.

    The first and third angles are in [-pi, pi], the middle one in [-pi/2, pi/2]. At gimbal lock (middle
    angle +-pi/2, where only the sum or the difference of the other two is defined) the third angle is 0
    and the first carries the whole turn about the locked axis, as scipy's `as_euler` returns it (its
    "Gimbal lock detected" warning is silenced here); the angles still reproduce R.

    Args:
        R: (..., 3, 3) float64 rotation matrices.
    """
    _check(order)
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotations must be (..., 3, 3), got {R.shape}")
    flat = R.reshape(-1, 3, 3)
    if flat.shape[0] == 0:
        return np.zeros(R.shape[:-2] + (3,))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Gimbal lock detected", category=UserWarning)
        angles = Rotation.from_matrix(flat).as_euler(order)
    cos_middle = np.cos(angles[:, 1])
    near = (cos_middle < _NEAR_LOCK) & (cos_middle >= _LOCKED)
    if np.any(near):
        angles[near] = _unsnap(flat[near], angles[near, 1], order)
    return angles.reshape(R.shape[:-2] + (3,))


def _unsnap(R: np.ndarray, middle: np.ndarray, order: str) -> np.ndarray:
    """Angles (N, 3) for rotations R (N, 3, 3) whose middle angle `middle` (N,) is near, not at, +-pi/2.

    The first angle a comes from R's third column, R[:, k] = cos b (cos a e_k - s sin a e_j) + s sin b e_i
    (s = +1 for a cyclic order): its entries are small there, so a is only good to eps / cos b, but the
    third angle is then fitted to the remainder (R_i(a) R_j(b))^T R, a turn about axis k, which takes up
    that error along the locked direction: the product reproduces R to rounding.
    """
    i, j, k = (_AXIS[c] for c in order)
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    a = np.arctan2(-s * R[:, j, k], R[:, k, k])
    first_two = matrix_from_euler(np.stack([a, middle, np.zeros_like(a)], axis=-1), order)
    rest = np.swapaxes(first_two, -1, -2) @ R
    k1, k2 = (k + 1) % 3, (k + 2) % 3
    c = np.arctan2(rest[:, k2, k1], rest[:, k1, k1])
    return np.stack([a, middle, c], axis=-1)


def continuous_euler(R: np.ndarray, order: str) -> np.ndarray:
    """Euler angles (F, ..., 3), radians, for rotations (F, ..., 3, 3) over F frames, continuous in time.

    Of the two Tait-Bryan solutions of each frame (a, b, c) and (a + pi, pi - b, c + pi), each
    shifted by multiples of 2 pi, it takes the one nearest (sum of squared differences) the previous
    frame's angles, so that animation curves have no 360-degree jumps; frame 0 (and a frame equally
    near both) takes the solution of `euler_from_matrix`. scipy has no counterpart: this is built on
    `euler_from_matrix` (scipy) and vectorised over frames. The map between the two solutions keeps
    these distances (modulo 2 pi), so each frame either keeps or swaps the previous frame's choice,
    and a running count of swaps gives every frame's choice without a loop.
    """
    base = euler_from_matrix(R, order)
    if base.ndim < 2 or base.shape[0] == 0:
        raise ValueError(f"rotations must be (F, ..., 3, 3) with F >= 1, got {np.shape(R)}")
    two_pi = 2.0 * np.pi
    other = np.stack([base[..., 0] + np.pi, np.pi - base[..., 1], base[..., 2] + np.pi], axis=-1)

    def distance(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        d = x - y
        return np.sum((d - two_pi * np.round(d / two_pi)) ** 2, axis=-1)

    same = distance(base[1:], base[:-1])  # (F - 1, ...): frame f's first solution to frame f - 1's
    swapped = distance(other[1:], base[:-1])
    first = np.zeros((1,) + same.shape[1:], dtype=bool)  # not same[:1]: empty for a single frame
    swap = np.concatenate([first, swapped < same])  # (F, ...)
    reset = np.concatenate([~first, swapped == same])
    frames = np.arange(base.shape[0]).reshape((-1,) + (1,) * (base.ndim - 2))
    last_reset = np.maximum.accumulate(np.where(reset, frames, 0), axis=0)
    count = np.cumsum(swap, axis=0)
    choice = (count - np.take_along_axis(count, last_reset, axis=0)) % 2
    chosen = np.where(choice[..., None] == 1, other, base)
    # Shift each frame by the multiple of 2 pi that brings it nearest the previous (shifted) frame.
    turns = np.cumsum(np.round(np.diff(chosen, axis=0) / two_pi), axis=0)
    return chosen - two_pi * np.concatenate([np.zeros_like(chosen[:1]), turns])
