"""Euler angles (BVH channel orders) against scipy's intrinsic rotations; gimbal lock; continuity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from skintrack.export.axes import yup_from_world
from skintrack.export.euler import ORDERS, continuous_euler, euler_from_matrix, matrix_from_euler

ATOL = 1e-12


@pytest.mark.parametrize("order", ORDERS)
def test_matches_scipy_intrinsic_and_round_trips(order, rng):
    angles = rng.uniform(-np.pi, np.pi, (200, 3))
    angles[:, 1] = rng.uniform(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, 200)
    R = matrix_from_euler(angles, order)
    assert np.allclose(R, Rotation.from_euler(order, angles).as_matrix(), atol=ATOL)
    back = euler_from_matrix(R, order)
    assert np.allclose(back, angles, atol=1e-9)


@pytest.mark.parametrize("order", ORDERS)
def test_gimbal_lock_still_reproduces_rotation(order, rng):
    angles = rng.uniform(-np.pi, np.pi, (50, 3))
    angles[:, 1] = np.where(rng.random(50) < 0.5, np.pi / 2, -np.pi / 2)
    R = matrix_from_euler(angles, order)
    back = euler_from_matrix(R, order)
    assert np.allclose(back[:, 2], 0.0)
    assert np.allclose(matrix_from_euler(back, order), R, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(ORDERS), st.integers(0, 2**31 - 1))
def test_random_rotations_round_trip(order, seed):
    R = Rotation.random(20, random_state=seed).as_matrix()
    assert np.allclose(matrix_from_euler(euler_from_matrix(R, order), order), R, atol=1e-9)


@pytest.mark.parametrize("order", ORDERS)
def test_continuous_euler_has_no_jumps(order):
    # A rotation spinning three full turns about a tilted axis: raw angles wrap, continuous ones do not.
    t = np.linspace(0.0, 6 * np.pi, 600)
    axis = np.array([0.3, 0.9, 0.3]) / np.linalg.norm([0.3, 0.9, 0.3])
    R = Rotation.from_rotvec(t[:, None] * axis).as_matrix()
    e = continuous_euler(R, order)
    assert np.abs(np.diff(e, axis=0)).max() < 0.2
    assert np.allclose(matrix_from_euler(e, order), R, atol=1e-9)
    raw = euler_from_matrix(R, order)
    assert np.abs(np.diff(raw, axis=0)).max() > 1.0


def test_bad_order_and_up_axis():
    with pytest.raises(ValueError):
        matrix_from_euler(np.zeros(3), "XYX")
    R = yup_from_world("z")[:3, :3]
    assert np.allclose(R @ [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]) and np.isclose(np.linalg.det(R), 1.0)
    assert np.isclose(np.linalg.det(yup_from_world("-y")[:3, :3]), 1.0)
