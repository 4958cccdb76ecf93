"""`skintrack demo` runs on a fresh machine (no shared data) and reports what it measured."""

from skintrack.cli import main


def test_demo_runs_end_to_end(tmp_path, capsys):
    code = main(["demo", "-o", str(tmp_path / "demo"), "--seconds", "0.5", "--image-scale", "0.25",
                 "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0
    assert "MPJPE" in out and "PDE" in out and "frames/s" in out
    for rel in ("take/init.json", "take/gt.npz", "track/motion.npz", "track/motion.bvh", "track/report.html",
                "track/metrics.json"):
        assert (tmp_path / "demo" / rel).is_file(), rel


def test_demo_rejects_bad_options(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path), "--seconds", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("skintrack: error:") and "\n" not in err
