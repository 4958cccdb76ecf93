"""TRC marker names: Pose2Sim's joint-centre names (`--markers pose2sim`), checked on the models."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from skintrack.cli import main
from skintrack.errors import InputError
from skintrack.export import export_motion
from skintrack.export.markers import MARKER_SETS, POSE2SIM_MARKERS, marker_names
from skintrack.export.tables import write_trc
from tests.conftest import shared_path
from tests.export.kinematic_chain import make_motion, smooth_theta, world_from_model_zup
from tests.export.test_tables import read_trc

#: Keypoint names of Pose2Sim's skeletons (Pose2Sim/skeletons.py: HALPE_26; BODY_25 and COCO name the
#: same joints alike, BODY_25 calls the hip centre CHip).
HALPE_26_NAMES = {"Hip", "RHip", "RKnee", "RAnkle", "RBigToe", "RSmallToe", "RHeel", "LHip", "LKnee", "LAnkle",
                  "LBigToe", "LSmallToe", "LHeel", "Neck", "Head", "Nose", "RShoulder", "RElbow", "RWrist",
                  "LShoulder", "LElbow", "LWrist"}
DOCS = Path(__file__).resolve().parents[2] / "docs" / "exports.md"


@pytest.fixture(scope="module")
def builtin():
    from skintrack.model.load import load_model

    return load_model("builtin")


def _models(builtin):
    from skintrack.model.load import load_model

    return [builtin, load_model(shared_path("models", "anny_neutral.glb"))]


def _rest_heads(model) -> dict[str, np.ndarray]:
    return dict(zip(model.bone_names, model.rig.model_from_bone_rest[:, :3, 3]))


def test_left_bones_are_on_the_subjects_left(builtin):
    """'.L' is the subject's left: found from the body itself (toes point forward, the head is up)."""
    for model in _models(builtin):
        J = _rest_heads(model)
        forward = (J["toe1-1.L"] + J["toe1-1.R"] - J["foot.L"] - J["foot.R"]) / 2
        up = J["head"] - (J["foot.L"] + J["foot.R"]) / 2
        left = np.cross(up, forward)
        left /= np.linalg.norm(left)
        # The rest pose of skintrack.conventions: +Y up, facing +Z, so the subject's left is +X.
        assert left @ [1.0, 0.0, 0.0] > 0.95
        pairs = [n[:-2] for n in model.bone_names if n.endswith(".L") and n[:-2] + ".R" in J]
        assert len(pairs) >= 8
        for stem in pairs:
            assert (J[stem + ".L"] - J[stem + ".R"]) @ left > 0.01, stem  # metres


def test_root_head_is_not_the_hip_midpoint_so_it_keeps_its_name(builtin):
    """Pose2Sim's Hip is the midpoint of the hip joints; the root's head is 9-30 mm away from it."""
    assert "root" not in POSE2SIM_MARKERS
    for model in _models(builtin):
        J = _rest_heads(model)
        assert np.linalg.norm(J["root"] - (J["upperleg01.L"] + J["upperleg01.R"]) / 2) > 0.005


def test_table_uses_pose2sim_names_on_the_right_side():
    assert set(POSE2SIM_MARKERS.values()) <= HALPE_26_NAMES
    assert len(set(POSE2SIM_MARKERS.values())) == len(POSE2SIM_MARKERS)
    for bone, name in POSE2SIM_MARKERS.items():
        if bone.endswith((".L", ".R")):
            assert name[0] == bone[-1]
    for unmapped in ("root", "spine05", "clavicle.L", "toe1-1.L", "toe1-1.R", "head"):
        assert unmapped not in POSE2SIM_MARKERS


def test_docs_list_the_table():
    text = DOCS.read_text()
    assert "--markers pose2sim" in text
    for bone, name in POSE2SIM_MARKERS.items():
        assert f"| `{bone}` | `{name}` |" in text


def test_pose2sim_trc_renames_only_mapped_bones_and_keeps_coordinates(tmp_path, builtin):
    rng = np.random.default_rng(8)
    theta = np.clip(smooth_theta(rng, 7, builtin.n_dofs, amplitude=0.5), builtin.lower, builtin.upper)
    motion = make_motion(builtin, theta, world_from_model_zup(rng), 25.0, tmp_path / "motion.npz")
    default = read_trc(write_trc(tmp_path / "bones.trc", motion))
    renamed = read_trc(write_trc(tmp_path / "pose2sim.trc", motion, markers="pose2sim"))
    assert default["names"] == list(builtin.bone_names)
    expected = [POSE2SIM_MARKERS.get(n, n) for n in builtin.bone_names]
    assert renamed["names"] == expected
    by_bone = dict(zip(builtin.bone_names, renamed["names"]))
    assert by_bone["upperleg01.L"] == "LHip" and by_bone["lowerleg01.R"] == "RKnee" and by_bone["foot.L"] == "LAnkle"
    assert by_bone["upperarm01.R"] == "RShoulder" and by_bone["wrist.L"] == "LWrist" and by_bone["neck01"] == "Neck"
    for kept in ("root", "spine03", "clavicle.L", "toe1-1.R", "head"):
        assert by_bone[kept] == kept
    assert sum(a != b for a, b in zip(default["names"], renamed["names"])) == 13
    assert renamed["meta"] == default["meta"] and renamed["coords"] == default["coords"]
    assert np.array_equal(renamed["data"], default["data"])
    assert np.array_equal(renamed["times"], default["times"])
    # Marker LHip is the left hip joint of the motion (mm, Y up).
    hip = renamed["data"][:, renamed["names"].index("LHip")]
    world = motion.bone_heads_world[:, builtin.bone_names.index("upperleg01.L")]
    assert np.allclose(hip[:, 1], world[:, 2] * 1000.0, atol=1e-3)


def test_marker_names_errors():
    assert marker_names(("a", "foot.L"), "bones") == ("a", "foot.L")
    assert marker_names(("a", "foot.L"), "pose2sim") == ("a", "LAnkle")
    assert MARKER_SETS == ("bones", "pose2sim")
    with pytest.raises(InputError, match="marker names must be one of"):
        marker_names(("a",), "opensim")
    with pytest.raises(InputError, match="not unique.*LAnkle"):
        marker_names(("LAnkle", "foot.L"), "pose2sim")


def test_export_cli_markers_option(tmp_path, capsys, builtin):
    rng = np.random.default_rng(9)
    theta = np.clip(smooth_theta(rng, 4, builtin.n_dofs, amplitude=0.3), builtin.lower, builtin.upper)
    make_motion(builtin, theta, world_from_model_zup(rng), 30.0, tmp_path / "motion.npz")
    assert main(["export", str(tmp_path), "-f", "trc", "--markers", "pose2sim", "--units", "m"]) == 0
    trc = read_trc(tmp_path / "joints.trc")
    assert "RWrist" in trc["names"] and "wrist.R" not in trc["names"] and trc["meta"]["Units"] == "m"
    assert main(["export", str(tmp_path), "-f", "trc", "-o", str(tmp_path / "b.trc")]) == 0
    assert read_trc(tmp_path / "b.trc")["names"] == list(builtin.bone_names)
    capsys.readouterr()
    assert main(["export", str(tmp_path), "-f", "csv", "--markers", "pose2sim"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("skintrack: error: ") and "trc format only" in err and "\n" not in err
    assert not (tmp_path / "joints.csv").exists()
    with pytest.raises(InputError, match="trc format only"):
        export_motion(tmp_path, "bvh", markers="bones")
