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
