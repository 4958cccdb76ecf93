"""motion.npz reading and validation."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.export.motion import read_motion
from skintrack.io_utils import save_npz_atomic


def _arrays(F=4, B=3, D=5, C=2):
    return dict(
        bone_names=np.array(["a", "b", "c"][:B]),
        bone_heads_world=np.zeros((F, B, 3)),
        theta=np.zeros((F, D)),
        dof_names=np.array([f"d{i}" for i in range(D)]),
        fps=np.float64(30.0),
        pde=np.ones((F, C)),
        world_from_model=np.eye(4),
        model=np.array("builtin"),
        spec=np.array(""),
        take=np.array("/some/take"),
    )


def test_reads_directory_or_file(tmp_path):
    save_npz_atomic(tmp_path / "motion.npz", **_arrays())
    m = read_motion(tmp_path)
    assert m.n_frames == 4 and m.bone_names == ("a", "b", "c") and m.fps == 30.0
    assert m.camera_names == ("cam0", "cam1") and m.take == "/some/take" and m.model == "builtin"
    assert m.vertices is None and m.bone_scales is None
    assert np.allclose(m.times, np.arange(4) / 30.0)
    assert read_motion(tmp_path / "motion.npz").n_frames == 4


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(theta=np.zeros((3, 5))), "theta must be"),
        (dict(bone_heads_world=np.zeros((4, 2, 3))), "bone_heads_world must be"),
        (dict(fps=np.float64(0.0)), "fps must be positive"),
        (dict(world_from_model=2 * np.eye(4)), "rigid"),
        (dict(bone_heads_world=np.full((4, 3, 3), np.nan)), "non-finite"),
        (dict(pde=np.ones((3, 2))), "pde must be"),
        (dict(camera_names=np.array(["x"])), "camera_names"),
        (dict(bone_scales=np.ones((3, 2))), "bone_scales"),
        (dict(bone_scales=np.zeros((3, 3))), "bone_scales"),
    ],
)
def test_rejects_bad_content(tmp_path, change, message):
    arrays = _arrays()
    arrays.update(change)
    save_npz_atomic(tmp_path / "motion.npz", **arrays)
    with pytest.raises(InputError, match=message):
        read_motion(tmp_path)


def test_missing_file_and_array(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_motion(tmp_path)
    arrays = _arrays()
    del arrays["theta"]
    save_npz_atomic(tmp_path / "motion.npz", **arrays)
    with pytest.raises(InputError, match="missing array 'theta'"):
        read_motion(tmp_path)
    (tmp_path / "bad.npz").write_text("not a zip")
    with pytest.raises(InputError, match="not a numpy .npz archive"):
        read_motion(tmp_path / "bad.npz")


def test_reads_bone_scales(tmp_path):
    save_npz_atomic(tmp_path / "motion.npz", **_arrays(), bone_scales=np.full((3, 3), 1.1))
    assert np.array_equal(read_motion(tmp_path).bone_scales, np.full((3, 3), 1.1))
