"""Exports of motions posed through the real BodyModel (Anny, shared data), read back independently,
plus `export_all` and the `skintrack export` command."""

from __future__ import annotations

import numpy as np
import pygltflib
import pytest

from skintrack.cli import main
from skintrack.export import FORMATS, export_all
from skintrack.export.axes import yup_from_world
from tests.conftest import shared_path
from tests.export.kinematic_chain import make_motion, smooth_theta, world_from_model_zup
from tests.export.test_bvh import bvh_joint_positions
from tests.export.test_gltf import node_world, read_accessor, trs

#: The brief's read-back tolerance (metres).
JOINT_ATOL = 1e-3


@pytest.fixture(scope="module")
def anny():
    from skintrack.model.load import load_model

    return load_model(shared_path("models", "anny_neutral.glb"))


@pytest.fixture
def anny_out(tmp_path, anny):
    rng = np.random.default_rng(51)
    theta = np.clip(smooth_theta(rng, 24, anny.n_dofs, amplitude=0.8), anny.lower, anny.upper)
    glb = str(shared_path("models", "anny_neutral.glb"))
    motion = make_motion(anny, theta, world_from_model_zup(rng), 21.0, tmp_path / "motion.npz", n_cams=4,
                         model_ref=glb)
    return tmp_path, motion


def test_export_all_writes_bvh_and_csv_that_read_back(anny_out, anny):
    out, motion = anny_out
    written = export_all(out, model=anny)
    assert [p.name for p in written] == ["motion.bvh", "joints.csv"]
    names, pos = bvh_joint_positions((out / "motion.bvh").read_text())
    assert names == list(anny.bone_names)
    world = pos @ yup_from_world("z")[:3, :3]
    assert np.abs(world - motion.bone_heads_world).max() < JOINT_ATOL
    rows = np.loadtxt(out / "joints.csv", delimiter=",", skiprows=1)
    assert rows.shape == (24, 2 + 3 * anny.n_bones)


def test_glb_of_anny_reads_back(anny_out, anny):
    out, motion = anny_out
    assert main(["export", str(out), "--format", "glb"]) == 0
    doc = pygltflib.GLTF2().load(str(out / FORMATS["glb"]))
    blob = doc.binary_blob()
    anim = doc.animations[0]
    keyed = {(ch.target.node, ch.target.path): read_accessor(doc, blob, anim.samplers[ch.sampler].output)
             for ch in anim.channels}
    R = yup_from_world("z")[:3, :3]
    for f in (0, 11, 23):
        locals_ = {i: trs(keyed[(i, "translation")][f], keyed[(i, "rotation")][f]) if (i, "translation") in keyed
                   else trs(n.translation or [0, 0, 0], n.rotation or [0, 0, 0, 1]) for i, n in enumerate(doc.nodes)}
        world = node_world(doc, locals_)
        heads = np.array([world[j][:3, 3] for j in doc.skins[0].joints]) @ R
        assert np.abs(heads - motion.bone_heads_world[f]).max() < JOINT_ATOL


def test_export_cli_formats_and_options(anny_out, anny):
    out, motion = anny_out
    assert main(["export", str(out), "-f", "bvh", "--cm", "--order", "ZXY", "-o", str(out / "cm.bvh")]) == 0
    names, pos = bvh_joint_positions((out / "cm.bvh").read_text(), scale=100.0)
    assert np.abs(pos @ yup_from_world("z")[:3, :3] - motion.bone_heads_world).max() < JOINT_ATOL
    assert "CHANNELS 3 Zrotation Xrotation Yrotation" in (out / "cm.bvh").read_text()
    assert main(["export", str(out), "-f", "trc"]) == 0
    assert (out / "joints.trc").read_text().startswith("PathFileType\t4")


def test_export_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert main(["export", str(tmp_path), "-f", "csv"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("skintrack: error: ") and "motion file does not exist" in err and "\n" not in err
