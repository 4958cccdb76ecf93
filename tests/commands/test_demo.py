"""`skintrack demo` runs on a fresh machine (no shared data) and reports what it measured."""

import json

from skintrack.cli import main
from skintrack.track.run import SHAPE_CHECK_BAND_PX, SHAPE_CHECK_PDE


def test_demo_runs_end_to_end(tmp_path, capsys):
    code = main(["demo", "-o", str(tmp_path / "demo"), "--seconds", "0.5", "--image-scale", "0.25",
                 "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0
    assert "MPJPE" in out and "PDE" in out and "frames/s" in out
    for rel in ("take/init.json", "take/gt.npz", "track/motion.npz", "track/motion.bvh", "track/report.html",
                "track/metrics.json"):
        assert (tmp_path / "demo" / rel).is_file(), rel
    # At a quarter of the image size the subject's own model disagrees with the first frame by more than
    # the check's PDE (the outline is a large share of a small silhouette), but by less than a pixel along
    # it: nothing is fitted.
    shape = json.loads((tmp_path / "demo" / "track" / "shape.json").read_text())
    assert not shape["fitted"] and shape["band_px"] <= SHAPE_CHECK_BAND_PX
    assert sum(shape["pde_before"]) / len(shape["pde_before"]) > SHAPE_CHECK_PDE


def test_demo_rejects_bad_options(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path), "--seconds", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("skintrack: error:") and "\n" not in err
