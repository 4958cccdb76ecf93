"""`skintrack batch`: manifests checked before anything runs, then takes on a LocalCluster of 2 workers.

The cluster test kills the worker of a take in the middle of it: Dask retries the take, which resumes
from its checkpoint, and every motion equals a single `skintrack track` run's.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from skintrack.batch.manifest import read_jobs, read_manifest
from skintrack.errors import InputError
from skintrack.evaluate.run_frames import read_run_frames
from skintrack.track.checkpoint import finished_frames

pytest.importorskip("distributed", reason="skintrack batch needs dask[distributed] (the test extra has it)")


def _manifest(path: Path, header: str, *rows: str) -> Path:
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def test_a_manifest_row_becomes_track_arguments(tmp_path):
    (tmp_path / "takes" / "walk").mkdir(parents=True)
    (tmp_path / "gt.npz").write_bytes(b"")
    m = _manifest(tmp_path / "m.csv", "take,model,name,gt,cameras,fit_shape,no-flow,start,init",
                  'takes/walk,builtin,first,gt.npz,"01,02",off,yes,3,auto',
                  "takes/walk,builtin,second,,,,no,,")
    first, second = read_manifest(m)
    take = str((tmp_path / "takes" / "walk").resolve())
    assert first.name == "first" and first.take == take and first.gt == str((tmp_path / "gt.npz").resolve())
    assert first.argv == (take, "--model", "builtin", "--cameras", "01,02", "--fit-shape", "off", "--no-flow",
                          "--start", "3", "--init", "auto")
    assert second.argv == (take, "--model", "builtin") and second.gt is None
    assert first.track_argv("/o")[-3:] == ["-o", "/o", "--no-progress"]


@pytest.mark.parametrize("header,row,problem", [
    ("take,model,wat", "t,builtin,1", "column 'wat' is not an option of skintrack track"),
    ("take,model,wat", "t,builtin,", "column 'wat' is not an option"),
    ("take,model,out", "t,builtin,x", "column 'out' is set by skintrack batch itself"),
    ("take,model,robust", "t,builtin,bad", "argument --robust: invalid choice: 'bad'"),
    ("take,model,start", "t,builtin,x", "argument --start: invalid int value"),
    ("take,model,no_flow", "t,builtin,maybe", "is a flag: true/yes/1 or false/no/0"),
    ("take,model", "t", "no model"),
    ("take,model,name", "t,builtin,../up", "is not a folder name"),
    ("model", "builtin", "no 'take' column"),
])
def test_a_bad_manifest_row_is_refused_naming_it(tmp_path, header, row, problem):
    m = _manifest(tmp_path / "m.csv", header, row)
    with pytest.raises(InputError, match=problem) as e:
        read_manifest(m)
    assert "m.csv" in str(e.value)


def test_a_file_that_is_not_csv_and_paths_no_file_system_takes_are_refused_in_one_line(tmp_path):
    m = _manifest(tmp_path / "m.csv", "take,model", "t," + "x" * 200_000)
    with pytest.raises(InputError, match="not a CSV file"):
        read_manifest(m)
    long_name = _manifest(tmp_path / "n.csv", "take,model,name", "t," + "y" * 5000 + ",a")  # too long a path
    assert read_manifest(long_name)[0].argv[2] == "y" * 5000


def test_two_takes_writing_one_folder_are_refused(tmp_path):
    m = _manifest(tmp_path / "m.csv", "take,model", "a/walk,builtin", "b/walk,builtin")
    with pytest.raises(InputError, match="same output folder 'walk'"):
        read_manifest(m)


def test_a_folder_of_takes_lists_its_take_folders(tmp_path, batch_takes):
    folder = batch_takes[0].parent
    jobs = read_jobs(folder, "builtin")
    assert [j.name for j in jobs] == [p.name for p in batch_takes]
    with pytest.raises(InputError, match="needs --model"):
        read_jobs(folder, None)
    with pytest.raises(InputError, match="no take folder"):
        read_jobs(tmp_path, "builtin")


@pytest.fixture(scope="module")
def batch_takes(tmp_path_factory):
    """Three short takes of the built-in subject (half-size images), different lengths and textures."""
    from skintrack.model.load import load_model
    from skintrack.synth.procedural import stepping_motion
    from skintrack.synth.take_writer import SynthConfig, render_take

    model = load_model("builtin")
    root = tmp_path_factory.mktemp("batch_takes")
    takes = []
    for k, seconds in enumerate((0.5, 0.4, 0.45)):
        out = root / f"take{k}"
        theta = stepping_motion(model, seconds=seconds, fps=21.0, rest_frames=3, blend_frames=4)
        cfg = SynthConfig(model="builtin", motion="procedural", output=str(out), image_scale=0.5, codec="png",
                          rest_frames=3, blend_frames=4, texture_size=512, seed=k)
        render_take(model, theta, cfg, progress=False)
        takes.append(out)
    return takes


def _kill_a_worker_mid_take(out: Path, names: list[str], proc, timeout: float = 240.0) -> str:
    """SIGKILL the worker process of the first take seen with 2 finished frames; returns its name."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and proc.poll() is None:
        for name in names:
            try:
                record = json.loads((out / name / "batch.json").read_text())
            except (OSError, ValueError):
                continue
            if record.get("status") == "running" and finished_frames(out / name) >= 2:
                os.kill(int(record["pid"]), signal.SIGKILL)
                return name
        time.sleep(0.01)
    raise AssertionError("no take was seen running")


def test_a_batch_on_two_workers_equals_single_runs_and_survives_a_killed_worker(tmp_path, batch_takes):
    from skintrack.track.run import run_track

    singles, single_flags = {}, {}
    for take in batch_takes:
        run_track(take, "builtin", tmp_path / "single" / take.name, progress=False, exports=())
        singles[take.name] = np.load(tmp_path / "single" / take.name / "motion.npz")["theta"]
        single_flags[take.name] = read_run_frames(tmp_path / "single" / take.name)
    (tmp_path / "empty").mkdir()
    rows = [f"{t},builtin" for t in batch_takes] + [f"{tmp_path / 'empty'},builtin"]
    manifest = _manifest(tmp_path / "batch.csv", "take,model", *rows)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "skintrack.cli", "batch", str(manifest), "-o", str(out), "--workers", "2",
               "--eval-stride", "4", "--no-progress"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = _kill_a_worker_mid_take(out, [t.name for t in batch_takes], proc)
    _, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 1, stderr  # the empty folder failed; the others did not stop
    with open(out / "catalogue.csv") as f:
        rows = {r["name"]: r for r in csv.DictReader(f)}
    assert rows["empty"]["status"] == "failed" and "empty" in rows["empty"]["error"]
    for take in batch_takes:
        row = rows[take.name]
        assert row["status"] == "done", row
        assert int(row["frames"]) == len(singles[take.name]) and float(row["iou_mean"]) > 0.8, row
        # No frame lost; the recovered ones are the single run's. Whether a frame of these short, fast
        # takes needs a recovery at all turns on a few mask pixels: OpenCV 5.1.0.95's HLS conversion
        # (on an AMD EPYC, 2026-12-25) rounds the lightness of a quarter of all colours half up where
        # 4.14 rounds half to even, 2-7 silhouette pixels a view change, and frame 5 of one take looked
        # lost (recovered, the second pass mended 5-6; no frame lost with either version).
        assert int(row["lost_frames"]) == 0 == single_flags[take.name].n_lost, row
        assert int(row["recovered_frames"]) == single_flags[take.name].n_recovered, row
        theta = np.load(out / take.name / "motion.npz")["theta"]
        assert np.max(np.abs(theta - singles[take.name])) <= 1e-9, take.name
        assert (out / take.name / "report.html").is_file()
    starts = (out / killed / "batch.log").read_text().count(f"take {killed} on ")
    assert starts == 2, f"the killed take {killed} started {starts} times"
    index = (out / "index.html").read_text()
    assert all(f'href="{t.name}/report.html"' in index for t in batch_takes)
    assert "1 failed" in index and f"{len(batch_takes)} done" in index

    # Again: the finished takes are skipped, the failed one is tried again (and fails again).
    again = subprocess.run(command, check=False, capture_output=True, text=True, timeout=600)
    assert again.returncode == 1 and f"0 done, {len(batch_takes)} skipped, 1 failed" in again.stdout, again.stdout
