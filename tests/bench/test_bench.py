"""skintrack bench: the motion table, variant selection, table writers on fabricated results, a tiny run."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from skintrack.bench.config import (
    MOTION_TABLE,
    MOTION_TYPES,
    QUICK_VARIANT_SECONDS,
    TAKE_KINDS,
    VARIANTS_BY_NAME,
    BenchConfig,
    BenchMotion,
    select_motions,
    select_variants,
    variant_seconds,
)
from skintrack.bench.host import PROC_STAT
from skintrack.bench.results import BenchResult, Machine, VariantResult
from skintrack.bench.runner import camera_subset_take, prepare_take, synth_config
from skintrack.bench.table import bench_dict, bench_markdown, check_targets, write_outputs
from skintrack.cli import main
from skintrack.errors import InputError
from skintrack.synth import bvh
from skintrack.take.take import open_take
from tests.conftest import shared_path

#: Paper motion types the shared clips must cover (run is an extra).
PAPER_TYPES = ("walk", "pirouette & jump", "somersault / cartwheel", "hand stand", "press-up / ground motion")


def _tiny_bvh(path: Path, n_frames: int = 12, seed: int = 3) -> Path:
    """A small CMU-named (MotionBuilder style) skeleton stepping in place, 30 fps, metres, Y up."""
    joints = [  # name, parent, offset
        ("Hips", None, (0, 0, 0)), ("LeftUpLeg", "Hips", (0.09, -0.05, 0)), ("LeftLeg", "LeftUpLeg", (0, -0.42, 0)),
        ("LeftFoot", "LeftLeg", (0, -0.42, 0)), ("LeftToeBase", "LeftFoot", (0, -0.05, 0.12)),
        ("RightUpLeg", "Hips", (-0.09, -0.05, 0)), ("RightLeg", "RightUpLeg", (0, -0.42, 0)),
        ("RightFoot", "RightLeg", (0, -0.42, 0)), ("RightToeBase", "RightFoot", (0, -0.05, 0.12)),
        ("Spine", "Hips", (0, 0.12, 0)), ("Neck", "Spine", (0, 0.42, 0)), ("Head", "Neck", (0, 0.1, 0)),
        ("LeftArm", "Spine", (0.18, 0.38, 0)), ("LeftForeArm", "LeftArm", (0.27, 0, 0)),
        ("LeftHand", "LeftForeArm", (0.24, 0, 0)),
        ("RightArm", "Spine", (-0.18, 0.38, 0)), ("RightForeArm", "RightArm", (-0.27, 0, 0)),
        ("RightHand", "RightForeArm", (-0.24, 0, 0)),
    ]
    children: dict = {}
    for name, parent, _ in joints:
        children.setdefault(parent, []).append(name)
    offsets = {n: o for n, _, o in joints}
    lines = ["HIERARCHY"]

    def emit(name: str, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {' '.join(f'{v:g}' for v in offsets[name])}")
        chans = "Zrotation Yrotation Xrotation"
        lines.append(f"{pad}  CHANNELS {'6 Xposition Yposition Zposition ' if depth == 0 else '3 '}{chans}")
        for c in children.get(name, []):
            emit(c, depth + 1)
        if name not in children:
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET 0 -0.05 0", pad + "  }"])
        lines.append(pad + "}")

    emit("Hips", 0)
    order = []

    def walk(name: str) -> None:
        order.append(name)
        for c in children.get(name, []):
            walk(c)

    walk("Hips")
    rng = np.random.default_rng(seed)
    lines += ["MOTION", f"Frames: {n_frames}", "Frame Time: 0.0333333"]
    for f in range(n_frames):
        phase = 2 * np.pi * f / n_frames
        row = [0.02 * f, 0.93, 0.0]
        for name in order:
            z = x = 0.0
            if name == "LeftArm":
                z = -70.0
            elif name == "RightArm":
                z = 70.0
            elif name in ("LeftUpLeg", "RightUpLeg"):
                x = (15.0 if name.startswith("Left") else -15.0) * np.sin(phase)
            elif name in ("LeftLeg", "RightLeg"):
                x = 10.0 + 10.0 * np.sin(phase)
            row += [z + rng.normal(0, 0.3), rng.normal(0, 0.3), x + rng.normal(0, 0.3)]
        lines.append(" ".join(f"{v:.4f}" for v in row))
    path.write_text("\n".join(lines) + "\n")
    return path


def _row(motion: str, mtype: str, variant: str, pde: float, mpjpe: float, lost: int = 0, fps: float = 6.0):
    return VariantResult(motion, mtype, variant, 40, 60, pde, 0.5 * pde, mpjpe, 1.5 * mpjpe, 0.8 * mpjpe, lost,
                         100.0, fps, 2 * fps, 7.0, 60 / fps, f"/runs/{motion}/{variant}")


def _fabricated(rows) -> BenchResult:
    machine = Machine(2, "Linux-test", "x86_64", "3.11", "0.0", (1.0, 1.0, 1.0), "2024-01-01T00:00:00")
    variants = {r.variant: VARIANTS_BY_NAME[r.variant].description for r in rows}
    return BenchResult(tuple(rows), machine, {"fps": 21.0, "image_scale": 1.0, "rest_frames": 5, "blend_frames": 15,
                                              "model": "m.glb"}, variants, 600.0)


def test_motion_table_maps_every_shared_clip():
    folder = shared_path("motions")
    files = {p.name for p in folder.glob("*.bvh")}
    table = {e.file: e for e in MOTION_TABLE}
    assert files <= set(table), f"unmapped clips: {sorted(files - set(table))}"
    assert set(PAPER_TYPES) <= {table[f].motion_type for f in files}
    selected = select_motions(BenchConfig(motions=folder, model="builtin", out=Path("unused")))
    assert {m.path.name for m in selected} == files
    assert all(m.motion_type != "other" for m in selected)
    # Types come in the paper's order; the start time lies inside each clip.
    idx = [MOTION_TYPES.index(m.motion_type) for m in selected]
    assert idx == sorted(idx)
    for m in selected:
        clip = bvh.read_bvh(m.path)
        duration = (clip.n_frames - 2) * clip.frame_time
        assert 0 <= m.start < duration
        assert m.seconds is None or m.start + m.seconds <= duration + 0.05


def test_unknown_clip_is_other_and_only_filters(tmp_path):
    _tiny_bvh(tmp_path / "cmu_131_01_walk.bvh")
    _tiny_bvh(tmp_path / "my_dance.bvh")
    cfg = BenchConfig(motions=tmp_path, model="builtin", out=tmp_path / "o")
    sel = select_motions(cfg)
    assert [(m.name, m.motion_type) for m in sel] == [("cmu_131_01_walk", "walk"), ("my_dance", "other")]
    only = select_motions(BenchConfig(motions=tmp_path, model="builtin", out=tmp_path, only=("other",)))
    assert [m.name for m in only] == ["my_dance"]
    quick = BenchConfig(motions=tmp_path, model="builtin", out=tmp_path, quick=True, ablations=True)
    # --quick keeps the quick clips that are present (here only the walk), 2 s each.
    assert [(m.name, m.seconds) for m in select_motions(quick)] == [("cmu_131_01_walk", 2.0)]
    names = [v.name for v in select_variants(quick)]
    assert names == ["default", "silhouettes_only", "flow_only", "cameras_3", "cameras_2"]  # no mismatched model
    walk = select_motions(quick)[0]
    assert variant_seconds(quick, walk, VARIANTS_BY_NAME["cameras_2"]) == QUICK_VARIANT_SECONDS
    assert variant_seconds(quick, walk, VARIANTS_BY_NAME["default"]) == 2.0
    full = BenchConfig(motions=tmp_path, model="builtin", out=tmp_path, ablations=True, robustness=True,
                       mismatched_model="other.glb")
    assert len(select_variants(full)) == 9
    assert VARIANTS_BY_NAME["mismatched_fit"].track_config(full.track).fit_shape == "auto" == full.track.fit_shape
    assert VARIANTS_BY_NAME["mismatched"].track_config(full.track).fit_shape == "off"
    beyond = dataclasses.replace(full, beyond=True)
    assert [v.name for v in select_variants(beyond)][-2:] == ["previous_pose", "no_recovery"]
    paper_start = VARIANTS_BY_NAME["previous_pose"].track_config(full.track)
    assert paper_start.prediction == "previous" and paper_start.recovery
    assert not VARIANTS_BY_NAME["no_recovery"].track_config(full.track).recovery
    picked = dataclasses.replace(full, variants=("mismatched_fit", "default"))
    assert [v.name for v in select_variants(picked)] == ["default", "mismatched_fit"]
    with pytest.raises(InputError, match="no variant nope"):
        select_variants(dataclasses.replace(full, variants=("nope",)))
    with pytest.raises(InputError, match="need --mismatched-model"):
        select_variants(dataclasses.replace(full, variants=("mismatched",), mismatched_model=None))
    cfg2 = VARIANTS_BY_NAME["flow_only"].track_config(full.track)
    assert cfg2.use_flow and not cfg2.use_silhouettes


def test_targets_and_writers_on_fabricated_results(tmp_path):
    rows = [
        _row("cmu_131_01_walk", "walk", "default", 2.0, 15.0),
        _row("cmu_49_08_cartwheels", "somersault / cartwheel", "default", 2.9, 19.0, fps=4.0),
        _row("cmu_131_01_walk", "walk", "cameras_2", 3.0, 38.0),
        _row("cmu_131_01_walk", "walk", "mismatched", 9.0, 30.0),
        _row("cmu_49_08_cartwheels", "somersault / cartwheel", "mismatched", float("nan"), 30.0),
        _row("cmu_131_01_walk", "walk", "mismatched_fit", 5.0, 12.0),
    ]
    checks = {t.target.split(":")[0]: t for t in check_targets(_fabricated(rows))}
    assert checks["exact model, 4 cameras"].status == "met"
    assert "worst PDE 2.90% (cmu_49_08_cartwheels)" in checks["exact model, 4 cameras"].figure
    assert checks["mismatched model, shape not fitted"].status == "not met"  # 9% > 8%, a NaN PDE is never met
    assert checks["mismatched model, shape check and fit (the default)"].status == "met"
    assert checks["two cameras"].status == "met" and "38.0 mm" in checks["two cameras"].figure
    assert checks["speed"].status == "not met" and "slowest 4.00" in checks["speed"].figure

    lost = _fabricated([_row("cmu_131_01_walk", "walk", "default", 2.0, 15.0, lost=1)])
    assert check_targets(lost)[0].status == "not met"
    assert [t.status for t in check_targets(lost)[1:3]] == ["not measured", "not measured"]

    json_path, md_path = write_outputs(_fabricated(rows), tmp_path)
    data = json.loads(json_path.read_text())  # strict JSON: NaN written as null
    assert data["machine"]["cpu_count"] == 2 and len(data["results"]) == 6
    assert data["results"][4]["pde_mean"] is None
    md = md_path.read_text()
    assert md == bench_markdown(_fabricated(rows))
    table1 = md.split("## Table 1")[1].split("##")[0]
    assert "| walk | cmu_131_01_walk | 40 | 2.00 | 1.00 | 15.0 | 22.5 |" in table1
    assert "cameras_2" not in table1
    variants = md.split("## Variants")[1].split("##")[0]
    assert "| mismatched: " in variants and "9.00 / 30.0" in variants and "– / 30.0" in variants
    assert md.count("**met**") == 3 and md.count("**not met**") == 2
    assert bench_dict(_fabricated(rows))["targets"][0]["status"] == "met"


def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    cases = (
        (["--motions", str(tmp_path / "none")], "does not exist"),
        (["--motions", str(tmp_path)], "no .bvh files"),
        (["--motions", str(tmp_path), "--seconds", "-1"], "--seconds must be > 0"),
    )
    for extra, what in cases:
        code = main(["bench", "--model", "builtin", "-o", str(tmp_path / "o"), *extra])
        err = capsys.readouterr().err.strip()
        assert code == 2 and what in err and "\n" not in err, err
    _tiny_bvh(tmp_path / "a.bvh")
    code = main(["bench", "--model", "builtin", "-o", str(tmp_path / "o"), "--motions", str(tmp_path),
                 "--only", "nosuch"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "no motion or motion type nosuch" in err and "\n" not in err


@pytest.mark.slow
def test_tiny_end_to_end_bench(tmp_path, capsys):
    motions = tmp_path / "motions"
    motions.mkdir()
    _tiny_bvh(motions / "tiny_steps.bvh")  # not in the motion table: "other", from 0 s
    out = tmp_path / "out"
    argv = ["-q", "bench", "--motions", str(motions), "--model", "builtin", "-o", str(out), "--image-scale", "0.25",
            "--seconds", "0.15", "--rest-frames", "2", "--blend-frames", "2", "--no-progress", "--rounds", "2",
            "--iterations", "3"]
    assert main(argv) == 0
    data = json.loads((out / "bench.json").read_text())
    (row,) = data["results"]
    assert row["motion"] == "tiny_steps" and row["variant"] == "default" and row["motion_type"] == "other"
    assert row["frames"] == 4 and row["tracked_frames"] == 8  # 0.15 s at 21 fps: 4 clip frames after 2 + 2
    for key in ("pde_mean", "pde_std", "mpjpe_mean_mm", "mpjpe_p95_mm", "fps_end_to_end", "fps_tracker",
                "iterations_per_frame", "cpu_seconds_per_frame"):
        assert row[key] is not None and math.isfinite(row[key]), key
    # The track step's CPU time: at least the tracker's own frame time's share, at most 64 cores' worth.
    assert 0.0 < row["cpu_seconds_per_frame"] < 64.0 / row["fps_end_to_end"]
    if PROC_STAT.exists():
        assert 0.0 <= row["host_steal_percent"] <= 100.0
    assert 0 <= row["pde_mean"] < 100 and 0 <= row["mpjpe_mean_mm"] < 500
    assert (out / "bench.md").read_text().count("| other | tiny_steps |") == 1
    # Where the time went, per stage, in the run's diagnostics and in bench.md.
    from skintrack.track.checkpoint import STAGES

    assert list(row["stage_ms"]) == list(STAGES) and row["stage_ms"]["solve"] > 0.0
    assert all(v is not None and v >= 0.0 for v in row["stage_ms"].values())
    per_frame = json.loads((out / "runs" / "tiny_steps" / "default" / "diagnostics.json").read_text())["per_frame"]
    assert all(set(f["stages"]) == set(STAGES) for f in per_frame)
    assert "## Where a frame's time goes" in (out / "bench.md").read_text()
    assert (out / "takes" / "tiny_steps" / "exact" / "gt.npz").exists()
    assert (out / "runs" / "tiny_steps" / "default" / "metrics.json").exists()
    assert data["machine"]["cpu_count"] >= 1
    # The untimed warm-up ran before the timed run, and its scratch folder is gone.
    assert data["warmup_seconds"] is not None and data["warmup_seconds"] > 0.0
    assert not (out / "warmup").exists()
    assert "frames were tracked untimed" in (out / "bench.md").read_text()
    # A second run reuses the take and the finished run (no rendering, no tracking), same figures.
    take_mtime = (out / "takes" / "tiny_steps" / "exact" / "gt.npz").stat().st_mtime_ns
    assert main(argv) == 0
    again = json.loads((out / "bench.json").read_text())["results"][0]
    assert (out / "takes" / "tiny_steps" / "exact" / "gt.npz").stat().st_mtime_ns == take_mtime
    assert again["mpjpe_mean_mm"] == row["mpjpe_mean_mm"] and again["fps_end_to_end"] == row["fps_end_to_end"]
    assert again["cpu_seconds_per_frame"] == row["cpu_seconds_per_frame"]
    assert again["host_steal_percent"] == row["host_steal_percent"]
    # Nothing was tracked, so nothing was warmed up.
    assert json.loads((out / "bench.json").read_text())["warmup_seconds"] is None
    assert "there was no warm-up" in (out / "bench.md").read_text()
    # A run recorded before the CPU time was measured keeps its frames/s and shows no CPU figures.
    record_path = out / "runs" / "tiny_steps" / "default" / "bench_run.json"
    record = json.loads(record_path.read_text())
    for key in ("cpu_seconds", "steal_ticks", "total_ticks"):
        del record[key]
    record_path.write_text(json.dumps(record))
    assert main(argv) == 0
    old = json.loads((out / "bench.json").read_text())["results"][0]
    assert old["fps_end_to_end"] == row["fps_end_to_end"]
    assert old["cpu_seconds_per_frame"] is None and old["host_steal_percent"] is None
    # The camera variants track a take of only their cameras, with the same frames.

    cfg = BenchConfig(motions=motions, model="builtin", out=out, seconds=0.15, image_scale=0.25, rest_frames=2,
                      blend_frames=2, progress=False)
    (motion,) = select_motions(cfg)
    take = prepare_take(synth_config(cfg, motion, TAKE_KINDS["exact"], 0.15), progress=False)
    assert (out / "takes" / "tiny_steps" / "exact" / "gt.npz").stat().st_mtime_ns == take_mtime
    sub = camera_subset_take(take, ("01", "03"))
    opened = open_take(sub.path)
    assert opened.camera_names == ("01", "03") and opened.n_frames == take.n_frames == 8
    assert sub.first_scored == 4 and sub.gt == take.gt
    with pytest.raises(InputError, match="no camera named 09"):
        camera_subset_take(take, ("01", "09"))
    with pytest.raises(InputError, match="needs --mismatched-model"):
        synth_config(cfg, motion, TAKE_KINDS["mismatched"], 0.15)
    capsys.readouterr()


def test_the_rig_spec_is_part_of_the_take_fingerprint(tmp_path, monkeypatch):
    """A take rendered with other DoF limits (the packaged spec edited) is not reused."""
    import skintrack.model.load as load
    from skintrack.bench.runner import rig_digest, take_fingerprint
    from skintrack.synth.take_writer import SynthConfig

    spec = tmp_path / "builtin_46dof.yaml"
    spec.write_text(load.builtin_spec_path().read_text())
    monkeypatch.setattr(load, "builtin_spec_path", lambda: spec)
    synth = SynthConfig(model="builtin", motion=str(_tiny_bvh(tmp_path / "m.bvh")), output=str(tmp_path / "t"))
    before, digest = take_fingerprint(synth), rig_digest("builtin")
    spec.write_text("# a comment\n" + spec.read_text() + "\n# another\n")
    assert rig_digest("builtin") == digest and take_fingerprint(synth) == before  # comments do not count
    text = spec.read_text()
    edited = re.sub(r"limits: \[(-?[0-9.]+),", lambda m: f"limits: [{float(m.group(1)) - 5.0:g},", text, count=1)
    assert edited != text
    spec.write_text(edited)  # one lower limit 5 degrees wider
    assert rig_digest("builtin") != digest
    assert take_fingerprint(synth) != before
    assert rig_digest("builtin") != rig_digest(str(tmp_path / "any.glb"))  # a file: the Anny spec


def test_the_benchmark_renders_the_papers_rig_whatever_the_tracking_default(tmp_path):
    """The takes' motion is retargeted onto the paper's 46-DoF reduction (anny_46dof for a glTF file, not
    the tracking default anny_59dof), and the spec enters a take's fingerprint by its content, not its path."""
    from dataclasses import replace

    from skintrack.bench.runner import rig_digest, take_fingerprint
    from skintrack.model.load import papers_spec_path, resolve_spec_path

    cfg = BenchConfig(motions=tmp_path, model=str(tmp_path / "subject.glb"), out=tmp_path / "out")
    motion = BenchMotion(name="m", path=tmp_path / "m.bvh", motion_type="walk", start=0.0, seconds=1.0)
    synth = synth_config(cfg, motion, TAKE_KINDS["exact"], 1.0)
    assert Path(synth.spec) == resolve_spec_path("anny_46dof") == papers_spec_path(cfg.model)
    assert Path(synth_config(replace(cfg, model="builtin"), motion, TAKE_KINDS["exact"], 1.0).spec).name == \
        "builtin_46dof.yaml"
    assert rig_digest(cfg.model, synth.spec) != rig_digest(cfg.model)  # the tracking default is another spec
    moved = tmp_path / "copy_of_the_spec.yaml"
    moved.write_text(Path(synth.spec).read_text())
    assert rig_digest(cfg.model, str(moved)) == rig_digest(cfg.model, synth.spec)
    motion_file = _tiny_bvh(tmp_path / "m.bvh")
    synth = replace(synth, motion=str(motion_file))
    (tmp_path / "subject.glb").write_bytes(b"x")
    assert take_fingerprint(replace(synth, spec=str(moved))) == take_fingerprint(synth)


def test_independent_takes_get_a_section_of_their_own(tmp_path, capsys):
    """A manifest's takes are tracked with the default settings and scored on every frame against their
    own ground truth: the row equals `skintrack eval` of the same run; bad manifests are one-line errors."""
    from skintrack.bench.independent import read_independent

    motions = tmp_path / "motions"
    motions.mkdir()
    _tiny_bvh(motions / "tiny_steps.bvh")
    out = tmp_path / "out"
    argv = ["-q", "bench", "--motions", str(motions), "--model", "builtin", "-o", str(out), "--image-scale", "0.25",
            "--seconds", "0.15", "--rest-frames", "2", "--blend-frames", "2", "--no-progress", "--rounds", "2",
            "--iterations", "3"]
    assert main(argv) == 0
    manifest = tmp_path / "independent.csv"
    manifest.write_text("take,model,gt,name\nout/takes/tiny_steps/exact,builtin,out/takes/tiny_steps/exact/gt.npz,"
                        "other_steps\n")
    assert main(argv + ["--independent", str(manifest)]) == 0
    data = json.loads((out / "bench.json").read_text())
    rows = [r for r in data["results"] if r["variant"] == "independent"]
    assert len(rows) == 1 and rows[0]["motion"] == "other_steps" and rows[0]["frames"] == 8  # every frame
    assert data["settings"]["independent"] == str(manifest)
    md = (out / "bench.md").read_text()
    assert "## Takes skintrack did not make" in md and "| other_steps |" in md
    assert "other_steps: PDE" in capsys.readouterr().out
    assert main(["-q", "eval", str(out / "independent" / "other_steps"), "--gt",
                 str(out / "takes" / "tiny_steps" / "exact" / "gt.npz"), "--no-measure"]) == 0
    metrics = json.loads((out / "independent" / "other_steps" / "metrics.json").read_text())
    assert abs(metrics["joints"]["mpjpe_mm"] - rows[0]["mpjpe_mean_mm"]) < 0.006  # metrics.json: 2 decimals
    manifest.write_text("take\nout/takes/tiny_steps/exact\n")
    with pytest.raises(InputError, match="take,model"):
        read_independent(manifest)
    manifest.write_text("take,model\nout/takes/nothing,builtin\n")
    with pytest.raises(InputError, match="take of line 2"):
        read_independent(manifest)
