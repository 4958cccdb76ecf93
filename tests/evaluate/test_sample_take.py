"""`skintrack eval` on a shared sample take (independent renderer): the rest-pose frames 0-9 placed by
init.json must agree with the observed silhouettes and the 104-bone ground truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from skintrack.cli import main
from skintrack.io_utils import save_npz_atomic
from tests.conftest import shared_path

#: Rest-pose PDE bound on the sample take (percent): the renderer's own skinning, antialiasing, H.264
#: and the chroma key leave a few percent at the outline (about 5 % measured).
REST_PDE_MAX = 10.0
#: Rest-pose joints against the generator's ground truth (metres).
REST_MPJPE_MAX = 1e-3


@pytest.mark.slow
def test_eval_rest_frames_of_sample_take(tmp_path, capsys):
    from skintrack.model.load import load_model
    from skintrack.take.init import read_init

    take = shared_path("takes", "walk_131_01")
    gt = shared_path("takes", "walk_131_01_gt.npz")
    glb = shared_path("models", "anny_neutral.glb")
    model = load_model(glb)
    wfm = read_init(take / "init.json").world_from_model
    n = 6
    theta = np.zeros((n, model.n_dofs))
    heads = model.bone_transforms(theta)[0][..., :3, 3] @ wfm[:3, :3].T + wfm[:3, 3]
    save_npz_atomic(tmp_path / "motion.npz", bone_names=np.array(model.bone_names), bone_heads_world=heads,
                    theta=theta, dof_names=np.array(model.dof_names), fps=np.float64(21.0),
                    pde=np.full((n, 4), np.nan), world_from_model=wfm, model=np.array(str(glb)),
                    spec=np.array(""), take=np.array(str(take)))
    assert main(["eval", str(tmp_path), "--gt", str(gt), "--stride", "2"]) == 0
    printed = capsys.readouterr().out
    assert "mean %" in printed and "MPJPE" in printed
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    summary = {row["camera"]: row for row in metrics["pde"]["summary"]}
    assert set(summary) == {"01", "02", "03", "04", "all"}
    assert summary["all"]["frames"] == 4  # frames 0, 2, 4 (stride) and 3 (the report's middle frame)
    assert 0.5 < summary["all"]["mean_percent"] < REST_PDE_MAX
    assert metrics["joints"]["mpjpe_mm"] < 1000 * REST_MPJPE_MAX
    assert len(metrics["joints"]["bones"]) == model.n_bones
    assert metrics["joints"]["lost_frames"] == []
    html = (tmp_path / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 8  # frame 3: 4 comparisons + 4 overlays


def test_eval_cli_bad_input(tmp_path, capsys):
    assert main(["eval", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("skintrack: error: ") and "\n" not in err


def test_eval_scores_the_bones_of_a_spec_only(tmp_path, capsys):
    """`eval --bones-of SPEC`: the joints scored against the ground truth are those SPEC tracks (runs of
    different rigs compared over the same bones), and a bad spec or a missing --gt is a one-line error."""
    from skintrack.model.load import load_model

    model = load_model("builtin")
    n = 3
    theta = np.zeros((n, model.n_dofs))
    heads = model.bone_transforms(theta)[0][..., :3, 3]
    save_npz_atomic(tmp_path / "motion.npz", bone_names=np.array(model.bone_names), bone_heads_world=heads,
                    theta=theta, dof_names=np.array(model.dof_names), fps=np.float64(21.0),
                    pde=np.full((n, 4), np.nan), world_from_model=np.eye(4), model=np.array("builtin"),
                    spec=np.array(""), take=np.array(str(tmp_path / "no_take")))
    truth = heads.copy()
    truth[:, model.bone_names.index("head"), 2] += 0.012  # one joint 12 mm off
    gt = tmp_path / "gt.npz"
    save_npz_atomic(gt, bone_names=np.array(model.bone_names), bone_heads_world=truth)
    spec = tmp_path / "three.yaml"
    spec.write_text("format: 1\ntracked:\n  root:\n    - {name: rx, kind: rot, axis: x, limits: [-90, 90]}\n"
                    "  spine05: []\n  head: []\n")
    assert main(["eval", str(tmp_path), "--gt", str(gt), "--no-measure"]) == 0
    every = json.loads((tmp_path / "metrics.json").read_text())["joints"]
    assert len(every["bones"]) == model.n_bones
    assert every["mpjpe_mm"] == pytest.approx(12.0 / model.n_bones, abs=0.01)  # metrics.json keeps 2 decimals
    assert main(["eval", str(tmp_path), "--gt", str(gt), "--no-measure", "--bones-of", str(spec)]) == 0
    three = json.loads((tmp_path / "metrics.json").read_text())["joints"]
    assert sorted(three["bones"]) == ["head", "root", "spine05"] and three["mpjpe_mm"] == pytest.approx(4.0, abs=0.01)
    capsys.readouterr()
    for argv, fragment in ((["--bones-of", str(spec)], "give --gt"),
                           (["--gt", str(gt), "--bones-of", str(tmp_path / "none.yaml")], "none.yaml")):
        assert main(["eval", str(tmp_path), "--no-measure", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("skintrack: error: ") and "\n" not in err and fragment in err
