import numpy as np
import pytest

from skintrack.geometry import so3
from tests.tolerances import FD_STEP, JACOBIAN_RTOL, ROTATION_ATOL, relative_error


def _random_omegas(rng, n=20):
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, n - 6), [0.0, 1e-9, 1e-5, 2e-4, np.pi - 1e-6, np.pi]])
    return axes * angles[:, None]


def test_exp_is_rotation(rng):
    R = so3.exp(_random_omegas(rng))
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=ROTATION_ATOL)
    assert np.allclose(np.linalg.det(R), 1.0, atol=ROTATION_ATOL)


def test_exp_log_round_trip(rng):
    omegas = _random_omegas(rng)
    R = so3.exp(omegas)
    back = so3.exp(so3.log(R))
    assert np.allclose(back, R, atol=1e-9)
    # Away from pi the log returns the same vector.
    ok = np.linalg.norm(omegas, axis=1) < np.pi - 1e-3
    assert np.allclose(so3.log(R)[ok], omegas[ok], atol=1e-9)


def test_hat_is_cross(rng):
    a, b = rng.normal(size=(2, 5, 3))
    assert np.allclose(so3.hat(a) @ b[..., None], np.cross(a, b)[..., None])


@pytest.mark.parametrize("which", ["right", "left"])
def test_jacobians_against_finite_differences(rng, which):
    for omega in _random_omegas(rng):
        J = so3.right_jacobian(omega) if which == "right" else so3.left_jacobian(omega)
        R = so3.exp(omega)
        num = np.zeros((3, 3))
        for k in range(3):
            d = np.zeros(3)
            d[k] = FD_STEP
            dR = (so3.exp(omega + d) - so3.exp(omega - d)) / (2 * FD_STEP)
            # right: R^T dR = hat(J_r e_k); left: dR R^T = hat(J_l e_k)
            W = R.T @ dR if which == "right" else dR @ R.T
            num[:, k] = [W[2, 1], W[0, 2], W[1, 0]]
        assert relative_error(J, num) < JACOBIAN_RTOL, omega


def test_small_angle_branch_is_continuous():
    t = so3.SMALL_ANGLE
    below = np.array([t * (1 - 1e-9), 0, 0])
    above = np.array([t * (1 + 1e-9), 0, 0])
    assert np.allclose(so3.exp(below), so3.exp(above), atol=1e-12)
    assert np.allclose(so3.right_jacobian(below), so3.right_jacobian(above), atol=1e-12)
