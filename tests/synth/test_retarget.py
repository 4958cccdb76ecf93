"""Retargeting: name maps for the CMU conventions, errors, IK accuracy on a few frames, helpers."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.model.load import load_model
from skintrack.synth import bvh, retarget
from tests.conftest import shared_path

#: Joint position residual after IK (mm) on a few walking frames: median and maximum.
IK_MEDIAN_MM = 6.0
IK_MAX_MM = 45.0


@pytest.fixture(scope="module")
def builtin():
    return load_model("builtin")


def _clip(name: str, start: float, n: int, fps: float = 21.0):
    motion = bvh.read_bvh(shared_path("motions", name))
    if bvh.first_frame_is_tpose(motion):
        motion = bvh.drop_first_frames(motion, 1)
    pose = bvh.resample_pose(bvh.forward_kinematics(motion), motion.fps, start + np.arange(n) / fps)
    return motion, pose


@pytest.mark.parametrize(
    "name,pairs",
    [
        ("cmu_131_01_walk.bvh", {"LeftShoulder": "upperarm01.L", "LeftHip": "upperleg01.L", "lowerneck": "neck01"}),
        ("cmu_01_01_forward_jumps.bvh", {"LeftArm": "upperarm01.L", "LeftUpLeg": "upperleg01.L", "Neck": "neck01"}),
        ("cmu_85_14_breakdance_flips_neo.bvh", {"Neo_LeftArm": "upperarm01.L", "Neo_RightFoot": "foot.R"}),
    ],
)
def test_name_conventions(builtin, name, pairs):
    motion = bvh.read_bvh(shared_path("motions", name))
    jm = retarget.map_joints(motion, builtin)
    got = dict(jm.names)
    for j, b in pairs.items():
        assert got[j] == b
    assert len(jm.names) >= len(retarget.REQUIRED)


def test_unmappable_bvh_names_bones_and_mapping_option(tmp_path, builtin):
    path = tmp_path / "odd.bvh"
    path.write_text(
        "HIERARCHY\nROOT pelvis\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
        " JOINT leg_l\n {\n  OFFSET 1 -1 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n  End Site\n  {\n   OFFSET 0 -4 0\n  }\n }\n}\n"
        "MOTION\nFrames: 1\nFrame Time: 0.01\n0 0 0 0 0 0 0 0 0\n"
    )
    motion = bvh.read_bvh(path)
    with pytest.raises(InputError) as err:
        retarget.map_joints(motion, builtin)
    msg = str(err.value)
    assert "upperleg01.L" in msg and "wrist.R" in msg and "--map" in msg and "odd.bvh" in msg
    mapping = tmp_path / "map.yaml"
    mapping.write_text("leg_l: upperleg01.L\npelvis: root\n")
    jm = retarget.map_joints(motion, builtin, retarget.read_mapping(mapping), str(mapping))
    assert dict(jm.names) == {"pelvis": "root", "leg_l": "upperleg01.L"}
    mapping.write_text("leg_x: upperleg01.L\n")
    with pytest.raises(InputError, match="leg_x"):
        retarget.map_joints(motion, builtin, retarget.read_mapping(mapping), str(mapping))


@pytest.mark.parametrize("model_name", ["builtin", "anny"])
def test_ik_accuracy_on_walking_frames(builtin, model_name):
    model = builtin if model_name == "builtin" else load_model(shared_path("models", "anny_neutral.glb"))
    motion, pose = _clip("cmu_131_01_walk.bvh", 1.0, 6)
    targets = retarget.joint_targets(motion, pose, retarget.map_joints(motion, model), model)
    ik = retarget.solve_ik(model, targets)
    err_mm = ik.joint_error * 1000.0
    assert np.median(err_mm) < IK_MEDIAN_MM
    assert err_mm.max() < IK_MAX_MM
    assert np.all(ik.theta >= model.lower - 1e-12) and np.all(ik.theta <= model.upper + 1e-12)
    # The scale is the CMU unit (0.056444 m) up to the leg-length ratio of the subjects.
    assert 0.04 < targets.scale < 0.07


def test_heading_and_start_alignment(builtin):
    motion, pose = _clip("cmu_131_01_walk.bvh", 0.5, 3)
    targets = retarget.joint_targets(motion, pose, retarget.map_joints(motion, builtin), builtin)
    rest = builtin.rig.joints_rest()
    names = builtin.bone_names
    hl, hr = names.index("upperleg01.L"), names.index("upperleg01.R")
    i_l, i_r = list(targets.bones).index(hl), list(targets.bones).index(hr)
    centre = 0.5 * (targets.positions[0, i_l] + targets.positions[0, i_r])
    rest_centre = 0.5 * (rest[hl] + rest[hr])
    np.testing.assert_allclose(centre[[0, 2]], rest_centre[[0, 2]], atol=1e-9)
    # Left hip on the model's left (+X) side: the subject faces +Z like the model.
    assert targets.positions[0, i_l, 0] - targets.positions[0, i_r, 0] > 0.1


def test_floor_shift_and_root_translation(builtin):
    theta = np.zeros((2, builtin.n_dofs))
    assert retarget.floor_shift(builtin, theta) == pytest.approx(0.0, abs=1e-12)
    lifted = retarget.translate_root(builtin, theta, builtin.up_axis * 0.1)
    assert retarget.floor_shift(builtin, lifted) == pytest.approx(-0.1, abs=1e-9)


def test_root_wrap_keeps_rotation(builtin):
    (ids,) = builtin.free_rotations  # the root: what the IK keeps at angle <= pi
    theta = np.zeros(builtin.n_dofs)
    theta[ids] = [0.0, 3.3, 0.0]
    wrapped = builtin.canonical(theta)
    assert np.linalg.norm(wrapped[ids]) < np.pi
    np.testing.assert_allclose(builtin.pose(wrapped).joints, builtin.pose(theta).joints, atol=1e-9)
