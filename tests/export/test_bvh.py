"""BVH export: read back with the independent `bvh` parser (PyPI) and forward kinematics written here."""

from __future__ import annotations

import numpy as np
import pytest

bvh = pytest.importorskip("bvh")

from skintrack.errors import InputError  # noqa: E402
from skintrack.export.axes import yup_from_world  # noqa: E402
from skintrack.export.bvh import bvh_motion, bvh_text, write_bvh  # noqa: E402
from skintrack.export.euler import ORDERS  # noqa: E402
from skintrack.export.skeleton import pose_skeleton  # noqa: E402
from tests.export.kinematic_chain import chain_model, make_motion, smooth_theta, world_from_model_zup  # noqa: E402

#: Joint positions from the BVH against motion.npz (metres): the brief's 1 mm.
JOINT_ATOL = 1e-3
#: What the 6-decimal text actually reaches (metres).
JOINT_TIGHT = 2e-5


def _rot(axis: str, deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    R = np.eye(4)
    R[j, j] = R[k, k] = c
    R[j, k], R[k, j] = -s, s
    return R


def bvh_joint_positions(text: str, scale: float = 1.0) -> tuple[list[str], np.ndarray]:
    """Joint positions (F, J, 3) in the file's frame, metres, by FK on values parsed with `bvh`."""
    doc = bvh.Bvh(text)
    names = doc.get_joints_names()
    F = doc.nframes
    out = np.zeros((F, len(names), 3))
    glob = np.zeros((F, len(names), 4, 4))
    for j, name in enumerate(names):
        channels = doc.joint_channels(name)
        values = np.array(doc.frames_joint_channels(name, channels))
        offset = np.array(doc.joint_offset(name))
        pi = doc.joint_parent_index(name)
        for f in range(F):
            local = np.eye(4)
            local[:3, 3] = offset
            pos = [c for c in channels if c.endswith("position")]
            if pos:
                local[:3, 3] = [values[f, channels.index(f"{a}position")] for a in "XYZ"]
            for c in channels:
                if c.endswith("rotation"):
                    local = local @ _rot(c[0], values[f, channels.index(c)])
            glob[f, j] = local if pi < 0 else glob[f, pi] @ local
        out[:, j] = glob[:, j, :3, 3]
    return names, out / scale


def _world(points_out: np.ndarray) -> np.ndarray:
    R = yup_from_world("z")[:3, :3]
    return points_out @ R


@pytest.mark.parametrize("order", ORDERS)
def test_bvh_round_trip_matches_motion(tmp_path, order):
    rng = np.random.default_rng(7)
    model = chain_model(rng)
    theta = smooth_theta(rng, 40, len(model.dof_names), amplitude=2.5)
    motion = make_motion(model, theta, world_from_model_zup(rng), 25.0, tmp_path / "motion.npz")
    path = write_bvh(tmp_path / "m.bvh", model, motion, order=order)
    text = path.read_text()
    names, pos = bvh_joint_positions(text)
    assert names == list(model.bone_names)
    err = np.abs(_world(pos) - motion.bone_heads_world).max()
    assert err < JOINT_TIGHT
    doc = bvh.Bvh(text)
    assert doc.nframes == 40
    assert doc.frame_time == pytest.approx(1 / 25.0, rel=1e-6)
    assert doc.joint_channels("root")[:3] == ["Xposition", "Yposition", "Zposition"]
    assert doc.joint_channels("spine") == [f"{a}rotation" for a in order]
    assert doc.joint_channels("head")[:3] == ["Xposition", "Yposition", "Zposition"]


def test_bvh_centimetres_and_offsets_are_rest_joints(tmp_path):
    rng = np.random.default_rng(8)
    model = chain_model(rng)
    theta = smooth_theta(rng, 10, len(model.dof_names))
    theta[0] = 0.0
    wfm = world_from_model_zup(rng)
    motion = make_motion(model, theta, wfm, 30.0, tmp_path / "motion.npz")
    path = write_bvh(tmp_path / "m.bvh", model, motion, scale=100.0)
    doc = bvh.Bvh(path.read_text())
    rest = model.rig.model_from_bone_rest[:, :3, 3]
    R = (yup_from_world("z") @ wfm)[:3, :3]
    expected = (rest[3] - rest[1]) @ R.T * 100.0
    assert np.allclose(doc.joint_offset("arm_l"), expected, atol=1e-5)
    _, pos = bvh_joint_positions(path.read_text(), scale=100.0)
    assert np.abs(_world(pos) - motion.bone_heads_world).max() < JOINT_ATOL
    # Frame 0 is the rest pose: every rotation channel is zero.
    sk = pose_skeleton(model, motion)
    m = bvh_motion(sk, np.zeros((6, 3)))
    assert np.allclose(m.rotations_deg[0], 0.0, atol=1e-9)


def test_bvh_euler_curves_are_continuous(tmp_path):
    rng = np.random.default_rng(9)
    model = chain_model(rng)
    theta = smooth_theta(rng, 200, len(model.dof_names), amplitude=4.0)
    motion = make_motion(model, theta, world_from_model_zup(rng), 100.0, tmp_path / "motion.npz")
    m = bvh_motion(pose_skeleton(model, motion), np.zeros((6, 3)))
    jumps = np.abs(np.diff(m.rotations_deg, axis=0))
    assert jumps.max() < 90.0


def test_bvh_rejects_bad_arguments(tmp_path):
    rng = np.random.default_rng(10)
    model = chain_model(rng)
    motion = make_motion(model, smooth_theta(rng, 3, len(model.dof_names)), np.eye(4), 30.0, tmp_path / "m.npz")
    sk = pose_skeleton(model, motion)
    with pytest.raises(InputError, match="rotation order"):
        bvh_motion(sk, np.zeros((6, 3)), order="XXY")
    with pytest.raises(InputError, match="scale"):
        bvh_motion(sk, np.zeros((6, 3)), scale=0.0)
    with pytest.raises(InputError, match="up axis"):
        pose_skeleton(model, motion, up="x")


def test_bvh_text_ends_leaves_with_end_sites(tmp_path):
    rng = np.random.default_rng(11)
    model = chain_model(rng)
    motion = make_motion(model, smooth_theta(rng, 2, len(model.dof_names)), np.eye(4), 30.0, tmp_path / "m.npz")
    text = bvh_text(bvh_motion(pose_skeleton(model, motion), np.ones((6, 3))))
    # Leaves: head, forearm_l, arm_r.
    assert text.count("End Site") == 3
    assert text.startswith("HIERARCHY\nROOT root\n")
