"""Euler angles in the BVH sense, for the six Tait-Bryan orders.

An order such as "ZXY" lists the rotation channels as a BVH file does; the rotation they stand for
is R = R_Z(a) @ R_X(b) @ R_Y(c) (intrinsic rotations about the moving axes, first channel outermost),
angles in radians here (BVH files store degrees).
"""

from __future__ import annotations

import numpy as np

ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS = {"X": 0, "Y": 1, "Z": 2}


def _check(order: str) -> tuple[int, int, int]:
    if order not in ORDERS:
        raise ValueError(f"Euler order must be one of {ORDERS}, got {order!r}")
    return _AXIS[order[0]], _AXIS[order[1]], _AXIS[order[2]]


def axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations by `angle` (...,) radians about coordinate axis 0, 1 or 2."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def matrix_from_euler(angles: np.ndarray, order: str) -> np.ndarray:
    """(..., 3) angles (radians, in channel order) -> (..., 3, 3) R = R_a0 @ R_a1 @ R_a2."""
    i, j, k = _check(order)
    a = np.asarray(angles, dtype=np.float64)
    return axis_rotation(i, a[..., 0]) @ axis_rotation(j, a[..., 1]) @ axis_rotation(k, a[..., 2])


def euler_from_matrix(R: np.ndarray, order: str) -> np.ndarray:
    """Angles (..., 3), radians, with matrix_from_euler(angles, order) == R.

    The middle angle is in [-pi/2, pi/2]; at gimbal lock (middle angle +-pi/2) the last angle is 0.

    Args:
        R: (..., 3, 3) float64 rotation matrices.
    """
    i, j, k = _check(order)
    R = np.asarray(R, dtype=np.float64)
    # For a cyclic order (i, j, k) = (0,1,2), (1,2,0), (2,0,1) the sign is +1, else -1.
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    # R = Ri(a) Rj(b) Rk(c): R[i, k] = sign * sin b; R[j, k], R[k, k] give a; R[i, j], R[i, i] give c.
    sb = np.clip(sign * R[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    cb = np.sqrt(np.maximum(0.0, 1.0 - sb * sb))
    locked = cb < 1e-9
    a = np.arctan2(-sign * R[..., j, k], R[..., k, k])
    c = np.arctan2(-sign * R[..., i, j], R[..., i, i])
    # Gimbal lock: only a + sign*sign_b*c is defined; set c = 0 and read a from the j/k block.
    a_locked = np.arctan2(sign * R[..., k, j], R[..., j, j])
    a = np.where(locked, a_locked, a)
    c = np.where(locked, 0.0, c)
    return np.stack([a, b, c], axis=-1)


def continuous_euler(R: np.ndarray, order: str) -> np.ndarray:
    """Euler angles (F, 3), radians, for a sequence of rotations (F, 3, 3), continuous in time.

    Of the two Tait-Bryan solutions of each frame (a, b, c) and (a + pi, pi - b, c + pi), each
    shifted by multiples of 2 pi, it takes the one nearest the previous frame's angles, so that
    animation curves have no 360-degree jumps.
    """
    base = euler_from_matrix(R, order)
    if base.ndim != 2:
        raise ValueError(f"rotations must be (F, 3, 3), got {np.shape(R)}")
    out = np.empty_like(base)
    prev = None
    two_pi = 2.0 * np.pi
    for f in range(base.shape[0]):
        a, b, c = base[f]
        candidates = np.array([[a, b, c], [a + np.pi, np.pi - b, c + np.pi]])
        if prev is None:
            chosen = candidates[0]
        else:
            shifted = candidates - two_pi * np.round((candidates - prev) / two_pi)
            chosen = shifted[np.argmin(np.sum((shifted - prev) ** 2, axis=1))]
        out[f] = chosen
        prev = chosen
    return out
