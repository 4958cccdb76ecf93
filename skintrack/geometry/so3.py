"""SO(3): hat, exponential and logarithm maps, and their Jacobians, vectorised over leading axes.

Convention: omega (..., 3) is an axis-angle vector, R = exp(hat(omega)), angle = |omega|.
The right Jacobian J_r(omega) satisfies exp(omega + d) = exp(omega) exp(J_r(omega) d) + O(|d|^2),
and the left Jacobian J_l(omega) = J_r(-omega) satisfies exp(omega + d) = exp(J_l(omega) d) exp(omega).

Near angle 0 the closed forms divide by small powers of the angle and lose precision, so below
`SMALL_ANGLE` they switch to their Taylor series (truncated where the next term is below 1e-16).
"""

from __future__ import annotations

import numpy as np

#: Below this angle (radians) the Taylor series replace the closed forms.
SMALL_ANGLE = 1e-4


def hat(omega: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix: (..., 3) -> (..., 3, 3) with hat(a) @ b = cross(a, b)."""
    omega = np.asarray(omega, dtype=np.float64)
    out = np.zeros(omega.shape[:-1] + (3, 3))
    x, y, z = omega[..., 0], omega[..., 1], omega[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def _coefficients(theta2: np.ndarray):
    """a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3, with series for small t."""
    theta = np.sqrt(theta2)
    small = theta < SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    safe2 = safe * safe
    a = np.where(small, 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0, (1.0 - np.cos(safe)) / safe2)
    c = np.where(small, 1.0 / 6.0 - theta2 / 120.0 + theta2 * theta2 / 5040.0, (safe - np.sin(safe)) / (safe2 * safe))
    return a, b, c


def exp(omega: np.ndarray) -> np.ndarray:
    """Rotation matrices from axis-angle vectors: (..., 3) -> (..., 3, 3) (Rodrigues' formula)."""
    omega = np.asarray(omega, dtype=np.float64)
    theta2 = np.sum(omega * omega, axis=-1)
    a, b, _ = _coefficients(theta2)
    K = hat(omega)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def right_jacobian(omega: np.ndarray) -> np.ndarray:
    """J_r(omega) = I - b K + c K^2, (..., 3) -> (..., 3, 3)."""
    omega = np.asarray(omega, dtype=np.float64)
    theta2 = np.sum(omega * omega, axis=-1)
    _, b, c = _coefficients(theta2)
    K = hat(omega)
    return np.eye(3) - b[..., None, None] * K + c[..., None, None] * (K @ K)


def left_jacobian(omega: np.ndarray) -> np.ndarray:
    """J_l(omega) = J_r(-omega) = I + b K + c K^2, (..., 3) -> (..., 3, 3)."""
    return right_jacobian(-np.asarray(omega, dtype=np.float64))


def log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vectors from rotation matrices: (..., 3, 3) -> (..., 3), angle in [0, pi].

    Uses the antisymmetric part away from 0 and pi; near pi (where it vanishes) the axis comes from
    the symmetric part R + R^T = 2 cos t I + 2 (1 - cos t) n n^T, with its sign fixed by the
    antisymmetric part.
    """
    R = np.asarray(R, dtype=np.float64)
    cos_t = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos_t)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    sin_t = np.sin(theta)
    small = theta < SMALL_ANGLE
    near_pi = theta > np.pi - 1e-3
    # Generic and small-angle case: omega = theta / (2 sin theta) * vee(R - R^T).
    scale = np.where(small, 0.5 + theta * theta / 12.0, theta / (2.0 * np.where(small | near_pi, 1.0, sin_t)))
    out = scale[..., None] * w
    if np.any(near_pi):
        Rp = R[near_pi]
        tp = theta[near_pi]
        S = (Rp + np.swapaxes(Rp, -1, -2)) / 2.0 - np.cos(tp)[:, None, None] * np.eye(3)
        # S = (1 - cos t) n n^T: take the column with the largest diagonal entry.
        k = np.argmax(np.diagonal(S, axis1=-2, axis2=-1), axis=-1)
        n = S[np.arange(len(k)), :, k]
        n = n / np.linalg.norm(n, axis=-1, keepdims=True)
        sign = np.sign(np.sum(n * w[near_pi], axis=-1))
        sign = np.where(sign == 0, 1.0, sign)
        out[near_pi] = (sign * tp)[:, None] * n
    return out


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by `angle` radians about `axis` (3,) (normalised here; Rodrigues' formula)."""
    K = hat(np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis))
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking the direction of a (3,) onto that of b (3,); a half turn
    about an axis perpendicular to a where they are opposite."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    c = float(a @ b)
    if c < -1.0 + 1e-12:
        axis = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = hat(np.cross(a, b))
    return np.eye(3) + vx + vx @ vx / (1.0 + c)
