"""OpenCV lens distortion on normalised image coordinates, its Jacobian and its iterative inverse.

Model (OpenCV's `projectPoints`, rational variant): for a normalised point (x, y) = (X / Z, Y / Z) in the
camera frame (see `skintrack.conventions`), with r2 = x^2 + y^2,

    radial = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
    x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
    y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y

Coefficient vectors follow OpenCV's order (k1, k2, p1, p2[, k3[, k4, k5, k6]]): 0, 4, 5 or 8 entries are
accepted; missing trailing coefficients are zero. All functions are vectorised over N points.
"""

from __future__ import annotations

import numpy as np

#: Accepted lengths of a distortion coefficient vector (OpenCV's orders without thin-prism/tilt terms).
ACCEPTED_LENGTHS = (0, 4, 5, 8)


def full_coefficients(dist: np.ndarray) -> np.ndarray:
    """(n,) OpenCV coefficients, n in ACCEPTED_LENGTHS -> (8,) float64 (k1, k2, p1, p2, k3, k4, k5, k6)."""
    dist = np.asarray(dist, dtype=np.float64).reshape(-1)
    if dist.size not in ACCEPTED_LENGTHS:
        raise ValueError(f"distortion must have {ACCEPTED_LENGTHS} coefficients, got {dist.size}")
    out = np.zeros(8)
    out[: dist.size] = dist
    return out


def distort(x: np.ndarray, y: np.ndarray, coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Apply distortion. x, y: (N,) float64 normalised coordinates; coeffs: (8,) from `full_coefficients`.

    Returns (x_d, y_d), each (N,) float64.
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = coeffs
    r2 = x * x + y * y
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    radial = num / den
    xy2 = 2.0 * x * y
    x_d = x * radial + p1 * xy2 + p2 * (r2 + 2.0 * x * x)
    y_d = y * radial + p1 * (r2 + 2.0 * y * y) + p2 * xy2
    return x_d, y_d


def distort_with_jacobian(
    x: np.ndarray, y: np.ndarray, coeffs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Distortion and its Jacobian with respect to the undistorted normalised point.

    Args:
        x, y: (N,) float64 normalised coordinates.
        coeffs: (8,) float64 from `full_coefficients`.

    Returns:
        (x_d, y_d, dxd_dx, dxd_dy, dyd_dx, dyd_dy), each (N,) float64.
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = coeffs
    r2 = x * x + y * y
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
    inv_den = 1.0 / den
    radial = num * inv_den
    # d radial / d r2, times 2 (since d r2 / dx = 2 x).
    g = 2.0 * (dnum - radial * dden) * inv_den
    xy2 = 2.0 * x * y
    x_d = x * radial + p1 * xy2 + p2 * (r2 + 2.0 * x * x)
    y_d = y * radial + p1 * (r2 + 2.0 * y * y) + p2 * xy2
    gxy = g * x * y
    dxd_dx = radial + g * x * x + 2.0 * p1 * y + 6.0 * p2 * x
    dxd_dy = gxy + 2.0 * p1 * x + 2.0 * p2 * y
    dyd_dx = gxy + 2.0 * p1 * x + 2.0 * p2 * y
    dyd_dy = radial + g * y * y + 6.0 * p1 * y + 2.0 * p2 * x
    return x_d, y_d, dxd_dx, dxd_dy, dyd_dx, dyd_dy


def undistort(
    x_d: np.ndarray, y_d: np.ndarray, coeffs: np.ndarray, max_iterations: int = 30, tol: float = 1e-14
) -> tuple[np.ndarray, np.ndarray]:
    """Invert `distort` by Newton's method (2x2 analytic Jacobian per point), vectorised.

    Starts from the distorted point; steps are halved where they would increase the residual, so
    moderate-to-strong distortion converges inside the region where the model is monotonic.

    Args:
        x_d, y_d: (N,) float64 distorted normalised coordinates.
        coeffs: (8,) float64 from `full_coefficients`.
        max_iterations: Newton iterations at most.
        tol: stop when every residual |distort(x) - x_d| is below this (normalised units).

    Returns:
        (x, y), each (N,) float64, with distort(x, y) = (x_d, y_d) to within `tol` where it converged.
    """
    x_d = np.asarray(x_d, dtype=np.float64)
    y_d = np.asarray(y_d, dtype=np.float64)
    if not np.any(coeffs):
        return x_d.copy(), y_d.copy()
    x, y = x_d.copy(), y_d.copy()
    for _ in range(max_iterations):
        fx, fy, a, b, c, d = distort_with_jacobian(x, y, coeffs)
        rx, ry = fx - x_d, fy - y_d
        err = rx * rx + ry * ry
        if not np.any(err > tol * tol):
            break
        det = a * d - b * c
        det = np.where(np.abs(det) < 1e-300, 1e-300, det)
        sx = (d * rx - b * ry) / det
        sy = (a * ry - c * rx) / det
        step = 1.0
        new_x, new_y = x - sx, y - sy
        for _ in range(8):
            nfx, nfy = distort(new_x, new_y, coeffs)
            new_err = (nfx - x_d) ** 2 + (nfy - y_d) ** 2
            worse = ~(new_err <= err)
            if not np.any(worse):
                break
            step *= 0.5
            new_x = np.where(worse, x - step * sx, new_x)
            new_y = np.where(worse, y - step * sy, new_y)
        x, y = new_x, new_y
    return x, y
