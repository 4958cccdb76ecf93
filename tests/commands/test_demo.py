"""`skintrack demo` runs on a fresh machine (no shared data) and reports what it measured."""

import json
import math
from pathlib import Path

import numpy as np

from skintrack.cli import main
from skintrack.demo import STEADY_FROM, DemoResult, frames_per_second
from skintrack.track.shape_fit import ShapeCheckConfig

CHECK = ShapeCheckConfig()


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
    assert not shape["fitted"] and shape["band_px"] <= CHECK.check_band_px
    assert sum(shape["pde_before"]) / len(shape["pde_before"]) > CHECK.check_pde
    # A rerun tracks again instead of resuming (its figures are its own): new per-frame times.
    first = np.load(tmp_path / "demo" / "track" / "checkpoint.npz")["seconds"]
    assert main(["demo", "-o", str(tmp_path / "demo"), "--seconds", "0.5", "--image-scale", "0.25",
                 "--no-progress"]) == 0
    again = np.load(tmp_path / "demo" / "track" / "checkpoint.npz")["seconds"]
    assert again.shape == first.shape and not np.array_equal(again, first)


def test_demo_rejects_bad_options(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path), "--seconds", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("skintrack: error:") and "\n" not in err


def test_speed_line_names_the_steady_rate_only_after_slow_first_frames():
    seconds = np.array([0.2, 6.0, 0.1] + [0.1] * 20)  # a fresh install: frame 2 compiles the kernels
    assert STEADY_FROM == 3
    assert math.isclose(frames_per_second(seconds), 23 / 8.3)
    assert math.isclose(frames_per_second(seconds, STEADY_FROM), 10.0)
    assert math.isnan(frames_per_second(seconds[:2], STEADY_FROM))
    fresh = DemoResult(Path("d"), 23, 2.0, 1.0, 0, frames_per_second(seconds), 30.0,
                       frames_per_second(seconds, STEADY_FROM))
    assert fresh.speed_line() == ("tracking 2.77 frames/s (10.00 after the first 3 frames, which compiled the "
                                  "numba kernels: once per install)")
    warm = DemoResult(Path("d"), 23, 2.0, 1.0, 0, 9.5, 30.0, 10.0)
    assert warm.speed_line() == "tracking 9.50 frames/s"
    short = DemoResult(Path("d"), 2, 2.0, 1.0, 0, 9.5, 30.0, float("nan"))
    assert short.speed_line() == "tracking 9.50 frames/s"
