"""Euler angles (BVH channel orders) against scipy's intrinsic rotations; gimbal lock; continuity."""

from __future__ import annotations

import warnings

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


@pytest.mark.parametrize("shape", [(1,), (1, 4), (2, 3)])
def test_continuous_euler_of_one_or_two_frames(shape, rng):
    """A one-frame motion (track --stop 1) has nothing to be continuous with: its angles are the frame's."""
    R = Rotation.random(int(np.prod(shape)), random_state=1).as_matrix().reshape(shape + (3, 3))
    e = continuous_euler(R, "ZXY")
    assert e.shape == shape + (3,)
    assert np.allclose(matrix_from_euler(e, "ZXY"), R, atol=1e-9)


def test_bad_order_and_up_axis():
    with pytest.raises(ValueError):
        matrix_from_euler(np.zeros(3), "XYX")
    R = yup_from_world("z")[:3, :3]
    assert np.allclose(R @ [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]) and np.isclose(np.linalg.det(R), 1.0)
    assert np.isclose(np.linalg.det(yup_from_world("-y")[:3, :3]), 1.0)


def _scipy_matrices(angles, order):
    return Rotation.from_euler(order, angles).as_matrix()


@pytest.mark.parametrize("order", ORDERS)
def test_gimbal_lock_every_order_from_scipy_matrices_without_warning(order, rng):
    # Matrices built by scipy, not by matrix_from_euler: R[i, k] is +-1 only to rounding there.
    angles = rng.uniform(-np.pi, np.pi, (40, 3))
    angles[:, 1] = np.repeat([np.pi / 2, -np.pi / 2], 20)
    R = _scipy_matrices(angles, order)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        back = euler_from_matrix(R, order)
    assert np.array_equal(back[:, 2], np.zeros(40))
    assert np.allclose(back[:, 1], angles[:, 1], atol=1e-12)
    assert np.all(np.abs(back[:, 0]) <= np.pi)
    assert np.allclose(matrix_from_euler(back, order), R, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("gap", [1e-12, 1e-10, 1e-8, 5e-8, 1e-7, 3e-7])
def test_near_gimbal_lock_still_reproduces_rotation(order, gap, rng):
    # Within 1e-7 of +-pi/2 scipy's as_euler sets the third angle to 0, off by up to 2e-7: undone here.
    angles = rng.uniform(-np.pi, np.pi, (40, 3))
    angles[:, 1] = np.repeat([np.pi / 2 - gap, -np.pi / 2 + gap], 20)
    R = _scipy_matrices(angles, order)
    back = euler_from_matrix(R, order)
    assert np.all(np.abs(back[:, 1]) <= np.pi / 2)
    assert np.allclose(matrix_from_euler(back, order), R, atol=1e-12)


def test_shapes_single_batched_and_empty(rng):
    angles = rng.uniform(-1.0, 1.0, (4, 5, 3))
    R = matrix_from_euler(angles, "ZXY")
    assert R.shape == (4, 5, 3, 3)
    assert matrix_from_euler(angles[0, 0], "ZXY").shape == (3, 3)
    assert np.allclose(euler_from_matrix(R, "ZXY"), angles, atol=1e-12)
    assert euler_from_matrix(R[0, 0], "ZXY").shape == (3,)
    assert euler_from_matrix(np.zeros((0, 3, 3)), "ZXY").shape == (0, 3)
    assert matrix_from_euler(np.zeros((2, 0, 3)), "ZXY").shape == (2, 0, 3, 3)
    with pytest.raises(ValueError):
        euler_from_matrix(np.eye(4), "ZXY")
    with pytest.raises(ValueError):
        continuous_euler(np.zeros((0, 3, 3)), "ZXY")


def _continuous_reference(R, order):
    """The rule of continuous_euler written as the obvious frame-by-frame loop."""
    base = euler_from_matrix(R, order)
    out, prev = [], None
    for a, b, c in base:
        candidates = np.array([[a, b, c], [a + np.pi, np.pi - b, c + np.pi]])
        if prev is None:
            chosen = candidates[0]
        else:
            shifted = candidates - 2 * np.pi * np.round((candidates - prev) / (2 * np.pi))
            chosen = shifted[np.argmin(np.sum((shifted - prev) ** 2, axis=1))]
        out.append(chosen)
        prev = chosen
    return np.array(out)


@pytest.mark.parametrize("order", ORDERS)
def test_continuous_euler_equals_the_frame_by_frame_rule(order, rng):
    # Large random steps, so that frames keep, swap and reset the previous frame's choice of solution.
    steps = rng.normal(scale=0.9, size=(300, 3, 3))
    rotvec = np.cumsum(steps, axis=0)
    R = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(300, 3, 3, 3)
    batched = continuous_euler(R, order)
    assert batched.shape == (300, 3, 3)
    for b in range(3):
        reference = _continuous_reference(R[:, b], order)
        assert np.allclose(continuous_euler(R[:, b], order), reference, atol=1e-9)
        assert np.allclose(batched[:, b], reference, atol=1e-9)
    assert np.allclose(matrix_from_euler(batched, order), R, atol=1e-9)
