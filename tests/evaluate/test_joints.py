"""MPJPE, PA-MPJPE, hinge angle errors, lost frames."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from skintrack.errors import InputError
from skintrack.evaluate.joints import hinge_flexion, joint_errors, match_bones, similarity_align
from tests.export.kinematic_chain import chain_model, smooth_theta


def test_match_bones_keeps_first_order():
    ia, ib, names = match_bones(("a", "b", "c"), ("c", "x", "a"))
    assert names == ("a", "c") and ia.tolist() == [0, 2] and ib.tolist() == [2, 0]


def test_similarity_align_recovers_similarity(rng):
    pts = rng.normal(size=(4, 10, 3))
    R = Rotation.random(4, random_state=3).as_matrix()
    target = 1.7 * np.einsum("fij,fnj->fni", R, pts) + rng.normal(size=(4, 1, 3))
    assert np.allclose(similarity_align(pts, target), target, atol=1e-10)
    # A reflection is not a similarity: the result is not exact.
    mirrored = pts * np.array([-1.0, 1.0, 1.0])
    assert np.abs(similarity_align(pts, mirrored) - mirrored).max() > 1e-3


def test_mpjpe_compares_common_bones_by_name(rng):
    pred = rng.normal(size=(5, 4, 3))
    gt_names = ("extra", "b3", "b0", "b1", "b2", "other")
    gt = rng.normal(size=(5, 6, 3))
    gt[:, 2], gt[:, 3], gt[:, 4], gt[:, 1] = pred[:, 0], pred[:, 1], pred[:, 2] + [0.03, 0, 0], pred[:, 3]
    e = joint_errors(("b0", "b1", "b2", "b3"), pred, gt_names, gt)
    assert e.bone_names == ("b0", "b1", "b2", "b3")
    assert np.allclose(e.per_joint, [0, 0, 0.03, 0])
    assert e.mpjpe == pytest.approx(0.0075)
    assert np.allclose(e.per_frame, 0.0075)
    # Procrustes minimises the squared error (not the mean distance) of each frame.
    assert np.all(np.sum(e.pa_per_joint_frame**2, axis=1) <= np.sum(e.per_joint_frame**2, axis=1) + 1e-12)
    assert e.lost_frames.size == 0


def test_pa_mpjpe_ignores_similarity_and_lost_frames_counted(rng):
    gt = rng.normal(size=(3, 8, 3))
    R = Rotation.random(3, random_state=4).as_matrix()
    pred = 0.8 * np.einsum("fij,fnj->fni", R, gt) + 2.0
    names = tuple(f"j{i}" for i in range(8))
    e = joint_errors(names, pred, names, gt)
    assert e.pa_mpjpe < 1e-10
    assert e.mpjpe > 0.1
    assert e.lost_frames.tolist() == [0, 1, 2]


def test_hinge_errors_from_theta_and_from_directions(rng):
    model = chain_model(rng)
    theta = smooth_theta(rng, 6, len(model.dof_names))
    gt_theta = theta.copy()
    flex = model.dof_names.index("forearm_l_flex")
    gt_theta[:, flex] += np.radians(10.0)
    heads = model.pose(theta).model_from_bone[..., :3, 3]
    gt_heads = model.pose(gt_theta).model_from_bone[..., :3, 3]
    # forearm_l is a leaf: its segment has no child, so give the chain a child by hand for the direction case.
    names = model.bone_names
    e = joint_errors(names, heads, names, gt_heads, model.parents, model.dofs, theta, model.dof_names, gt_theta,
                     model.dof_names)
    assert e.hinges == ()  # the only 1-DoF bone, forearm_l, has no child to end its segment
    parents = np.append(model.parents, 4)
    tip_local = np.array([0.2, 0.0, 0.0, 1.0])
    tip = np.einsum("fij,j->fi", model.pose(theta).model_from_bone[:, 4], tip_local)[:, :3]
    tip_gt = np.einsum("fij,j->fi", model.pose(gt_theta).model_from_bone[:, 4], tip_local)[:, :3]
    names7 = names + ("tip",)
    h7, g7 = np.concatenate([heads, tip[:, None]], 1), np.concatenate([gt_heads, tip_gt[:, None]], 1)
    e = joint_errors(names7, h7, names7, g7, parents, model.dofs, theta, model.dof_names, gt_theta, model.dof_names)
    assert [h.bone for h in e.hinges] == ["forearm_l"] and e.hinges[0].method == "theta"
    assert np.allclose(e.hinges[0].per_frame_deg, 10.0)
    e = joint_errors(names7, h7, names7, g7, parents, model.dofs)
    assert e.hinges[0].method == "direction"
    expected = np.degrees(np.abs(hinge_flexion(h7, 4, 3, 6) - hinge_flexion(g7, 4, 3, 6)))
    assert np.allclose(e.hinges[0].per_frame_deg, expected)
    assert e.hinges[0].mean_deg > 0.1


def test_hinge_flexion_right_angle():
    heads = np.array([[[0, 0, 0], [1, 0, 0], [1, 2, 0]]], dtype=float)
    assert hinge_flexion(heads, 1, 0, 2)[0] == pytest.approx(np.pi / 2)


def test_joint_errors_rejects_mismatch(rng):
    with pytest.raises(InputError, match="frames"):
        joint_errors(("a", "b", "c"), np.zeros((2, 3, 3)), ("a", "b", "c"), np.zeros((3, 3, 3)))
    with pytest.raises(InputError, match="named alike"):
        joint_errors(("a", "b", "c"), np.zeros((2, 3, 3)), ("x", "b", "c"), np.zeros((2, 3, 3)))
    with pytest.raises(InputError, match="bone heads"):
        joint_errors(("a", "b"), np.zeros((2, 3, 3)), ("a", "b"), np.zeros((2, 2, 3)))


def test_hinge_segment_follows_the_straightest_child():
    from types import SimpleNamespace

    # spine (1 DoF) with children clavicle (sideways) and neck (straight on): the neck ends the segment.
    names = ("pelvis", "spine", "clavicle", "neck")
    parents = np.array([-1, 0, 1, 1])
    dofs = (SimpleNamespace(name="spine.flex", bone=1, kind="rot"),)
    pred = np.array([[[0, 0, 0], [0, 0, 1], [1, 0, 1.1], [0, 0.3, 2]]], dtype=float)
    gt = np.array([[[0, 0, 0], [0, 0, 1], [1, 0, 1.1], [0, 0, 2]]], dtype=float)
    e = joint_errors(names, pred, names, gt, parents, dofs)
    assert e.hinges[0].method == "direction"
    assert e.hinges[0].per_frame_deg[0] == pytest.approx(np.degrees(np.arctan2(0.3, 1.0)))
