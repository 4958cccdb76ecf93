"""`run_bench`: synthesise the takes, track each variant, score against ground truth, write the tables.

Layout of OUT:
    takes/<motion>/<kind>/     synthetic take + gt.npz + bench_take.json (fingerprint of its settings;
                               a take whose fingerprint matches is reused, otherwise rendered again)
    runs/<motion>/<variant>/   tracker output (resumable), metrics.json, report.html, bench_run.json
    warmup/                    scratch of the untimed warm-up (`WarmUp`), removed once it is done
    bench.json, bench.md

Scoring: only the clip frames count (the rest and blend frames at the start of every synthetic take
are tracked but not scored). PDE is the tracker's own per-frame figure (motion.npz) against the
observed (chroma-keyed) silhouettes, as the paper measures it; joint errors are against gt.npz.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from skintrack import __version__
from skintrack.bench.config import (
    TAKE_KINDS,
    WARMUP_FRAMES,
    BenchConfig,
    BenchMotion,
    TakeKind,
    Variant,
    select_motions,
    select_variants,
    variant_seconds,
)
from skintrack.bench.host import HostUsage, host_times, usage_between
from skintrack.bench.results import BenchResult, Machine, RunFailure, VariantResult, percentile
from skintrack.bench.table import write_outputs
from skintrack.errors import InputError
from skintrack.evaluate.report import Evaluation, run_eval
from skintrack.evaluate.silhouette import summarize_pde
from skintrack.io_utils import save_npz_atomic, write_json_atomic
from skintrack.model.load import papers_spec_path
from skintrack.synth.take_writer import SynthConfig, synthesize
from skintrack.track.checkpoint import finished_frames
from skintrack.track.tracker import TrackConfig, config_dict

log = logging.getLogger(__name__)

TAKE_RECORD = "bench_take.json"
RUN_RECORD = "bench_run.json"
#: Ground truth cut to the tracked frames, when a variant tracks a prefix of its take.
GT_PREFIX = "gt_tracked.npz"


@dataclass(frozen=True)
class PreparedTake:
    """A synthetic take ready to track: folder, ground truth, frames, fingerprint, first scored frame."""

    path: Path
    gt: Path
    n_frames: int
    fingerprint: str
    first_scored: int


def _digest(path: str) -> str:
    """sha256 of a file ("builtin" for the built-in subject)."""
    if path == "builtin":
        return "builtin"
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def synth_config(config: BenchConfig, motion: BenchMotion, kind: TakeKind, seconds: float | None) -> SynthConfig:
    """The SynthConfig of one take of `motion` (paper rig, h264, chroma room)."""
    model = config.mismatched_model if kind.mismatched else config.model
    if model is None:
        raise InputError("the mismatched take needs --mismatched-model")
    out = config.out / "takes" / motion.name / kind.name
    # The takes' motion is retargeted onto the paper's 46-DoF reduction, whatever the tracker's default rig:
    # the benchmark's motions stay the same when the tracking rig changes (docs/benchmark.md).
    return SynthConfig(model=str(model), motion=str(motion.path), output=str(out), rig="paper",
                       spec=str(papers_spec_path(model)), seconds=seconds,
                       start=motion.start, fps=config.fps, noise=kind.noise, blur=kind.blur, seed=config.seed,
                       rest_frames=config.rest_frames, blend_frames=config.blend_frames,
                       image_scale=config.image_scale)


def rig_digest(model: str, spec: str | None = None) -> str:
    """sha256 of the content of the DoF spec a model is loaded with (`spec`, else the packaged default for
    a file or the built-in subject): a change of its limits or axes changes the retargeted motion or the
    tracking. Its comments are not part of it."""
    import yaml

    from skintrack.model.load import packaged_spec_path, resolve_spec_path

    path = resolve_spec_path(spec) if spec is not None else packaged_spec_path(model)
    return _hash(yaml.safe_load(path.read_text(encoding="utf-8")))


def take_fingerprint(synth: SynthConfig) -> str:
    """Fingerprint of everything that decides a take's content (not where it is written)."""
    # The spec is there by its content (`rig_digest`), not its path.
    settings = {k: v for k, v in asdict(synth).items() if k not in ("output", "gt", "model", "motion", "spec")}
    return _hash({"settings": settings, "model": _digest(synth.model), "rig": rig_digest(synth.model, synth.spec),
                  "motion": _digest(synth.motion), "skintrack_version": __version__})


def prepare_take(synth: SynthConfig, progress: bool = True) -> PreparedTake:
    """Render the take of `synth` unless its folder already holds one with the same fingerprint."""
    out = Path(synth.output)
    fp = take_fingerprint(synth)
    record = _read_json(out / TAKE_RECORD)
    gt = out / "gt.npz"
    if record.get("fingerprint") != fp or not gt.exists():
        if out.exists():
            log.info("%s: settings changed or take incomplete; rendering it again", out)
            shutil.rmtree(out)
        t0 = time.perf_counter()
        result = synthesize(synth, progress=progress)
        write_json_atomic(out / TAKE_RECORD, {"fingerprint": fp, "settings": asdict(synth),
                                              "frames": result.n_frames, "seconds": time.perf_counter() - t0,
                                              "ik_joint_error_mm": list(result.ik_joint_error_mm)})
        log.info("rendered %s: %d frames in %.0f s", out, result.n_frames, time.perf_counter() - t0)
    else:
        log.info("reusing %s", out)
    with np.load(gt, allow_pickle=False) as z:
        n = int(z["bone_heads_world"].shape[0])
        first = int(z["rest_frames"]) + int(z["blend_frames"])
    return PreparedTake(out, gt, n, fp, first)


def camera_subset_take(take: PreparedTake, cameras: tuple[str, ...]) -> PreparedTake:
    """A take of only `cameras`: calibration and init.json written beside `take`, videos linked, same GT.

    The tracker's own camera selection (TrackConfig.cameras) fails at the cue extractor, which is built
    for all cameras of the take ("frame 0 has 3 images, expected 4"), so the camera variants track a
    take that holds only their cameras. The result is the same: cues are extracted per camera.
    """
    from skintrack.camera.calibration import write_calibration
    from skintrack.take.take import open_take

    out = take.path.parent / f"{take.path.name}_cameras_{'_'.join(cameras)}"
    fp = _hash({"take": take.fingerprint, "cameras": list(cameras)})
    if _read_json(out / TAKE_RECORD).get("fingerprint") != fp:
        if out.exists():
            shutil.rmtree(out)
        full = open_take(take.path)
        missing = [c for c in cameras if c not in full.camera_names]
        if missing:
            raise InputError(f"no camera named {', '.join(missing)} (the take has {', '.join(full.camera_names)})",
                             take.path)
        (out / "videos").mkdir(parents=True)
        write_calibration(out, [full.cameras[full.camera_names.index(c)] for c in cameras])
        shutil.copyfile(take.path / "init.json", out / "init.json")
        for c in cameras:
            (out / "videos" / f"{c}.mp4").symlink_to((take.path / "videos" / f"{c}.mp4").resolve())
        write_json_atomic(out / TAKE_RECORD, {"fingerprint": fp, "of": str(take.path), "cameras": list(cameras)})
    return dataclasses.replace(take, path=out, fingerprint=fp)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def tracked_stop(take: PreparedTake, fps: float, seconds: float | None) -> int:
    """Frames to track of `take` for a clip duration of `seconds` (None: all)."""
    if seconds is None:
        return take.n_frames
    return min(take.n_frames, take.first_scored + int(np.floor(seconds * fps + 1e-9)) + 1)


def _ground_truth_for(take: PreparedTake, stop: int, run_dir: Path) -> Path:
    """take.gt, or its first `stop` frames written into run_dir when the run tracks a prefix."""
    if stop == take.n_frames:
        return take.gt
    with np.load(take.gt, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for key in ("theta", "bone_heads_world", "ik_joint_error"):
        if key in arrays and arrays[key].ndim and arrays[key].shape[0] == take.n_frames:
            arrays[key] = arrays[key][:stop]
    path = run_dir / GT_PREFIX
    save_npz_atomic(path, **arrays)
    return path


def score(ev: Evaluation, first_scored: int, diagnostics: dict, wall_seconds: float, timed_frames: int,
          motion: str, motion_type: str, variant: str, run_dir: str,
          usage: HostUsage | None = None) -> VariantResult:
    """The row of one run from its evaluation and the tracker's diagnostics.

    Args:
        ev: evaluation of the run against its ground truth (`ev.joints` not None).
        first_scored: first frame scored (frames before it are rest and blend frames).
        diagnostics: the content of the run's diagnostics.json.
        wall_seconds, timed_frames: wall time of the track step(s) and the frames they tracked.
        usage: CPU time and host steal over the same track step(s), or None where not measured.
    """
    if ev.joints is None:
        raise InputError("the run was evaluated without ground truth", run_dir)
    pde_all = summarize_pde(ev.pde[first_scored:], ev.camera_names)[-1]
    j = ev.joints
    per_frame = j.per_frame[first_scored:]
    per_frame_iters = [int(f["iterations"]) for f in diagnostics.get("per_frame", [])]
    return VariantResult(
        motion=motion, motion_type=motion_type, variant=variant,
        frames=int(per_frame.size), tracked_frames=int(ev.motion.n_frames),
        pde_mean=pde_all.mean, pde_std=pde_all.std,
        mpjpe_mean_mm=1000.0 * float(np.mean(per_frame)) if per_frame.size else float("nan"),
        mpjpe_p95_mm=1000.0 * percentile(per_frame, 95.0),
        pa_mpjpe_mm=1000.0 * float(np.mean(j.pa_per_frame[first_scored:])) if per_frame.size else float("nan"),
        lost_frames=int(np.sum(per_frame > j.lost_threshold)), lost_threshold_mm=1000.0 * j.lost_threshold,
        fps_end_to_end=timed_frames / wall_seconds if wall_seconds > 0 and timed_frames else float("nan"),
        fps_tracker=float(diagnostics.get("fps_tracking", float("nan"))),
        iterations_per_frame=float(np.mean(per_frame_iters)) if per_frame_iters else float("nan"),
        track_seconds=float(wall_seconds), run_dir=run_dir,
        cpu_seconds_per_frame=(usage.cpu_seconds / timed_frames if usage is not None and timed_frames
                               else float("nan")),
        host_steal_percent=usage.steal_percent if usage is not None else float("nan"),
        stage_ms=dict(diagnostics.get("stage_ms_mean") or {}),
    )


class WarmUp:
    """Tracks a few frames untimed once per benchmark process, before its first timed run.

    The first run of a fresh install compiles the numba kernels and decimates the model (both then
    cached on disk); timed, that would count against the first clip's frames/s only.
    """

    def __init__(self, out: Path):
        self.scratch = Path(out) / "warmup"
        self.seconds = float("nan")

    def __call__(self, take: PreparedTake, model_path: Path, track_cfg: TrackConfig) -> None:
        self.track(take.path, model_path, track_cfg)

    def track(self, take_path: Path, model_path: Path, track_cfg: TrackConfig) -> None:
        """The warm-up on the take at `take_path` (its first frames), once."""
        from skintrack.track.run import run_track

        if math.isfinite(self.seconds):
            return
        shutil.rmtree(self.scratch, ignore_errors=True)
        t0 = time.perf_counter()
        run_track(take_path, model_path, self.scratch, config=track_cfg, stop=WARMUP_FRAMES, exports=(),
                  progress=False)
        self.seconds = time.perf_counter() - t0
        shutil.rmtree(self.scratch, ignore_errors=True)
        log.info("warm-up: %d frames of %s tracked untimed in %.1f s", WARMUP_FRAMES, take_path, self.seconds)


def track_variant(config: BenchConfig, motion: BenchMotion, variant: Variant, take: PreparedTake,
                  model=None, warm_up=None) -> VariantResult:
    """Track `take` as `variant` says (resuming a run with the same settings), score it, return its row.

    `warm_up` (a `WarmUp`, or None) is called before the run's timer starts when there are frames to track.
    """
    from skintrack.track.run import run_track

    run_dir = config.out / "runs" / motion.name / variant.name
    track_cfg: TrackConfig = variant.track_config(config.track)
    if variant.cameras:
        take = camera_subset_take(take, variant.cameras)
    stop = tracked_stop(take, config.fps, variant_seconds(config, motion, variant))
    fp = _hash({"take": take.fingerprint, "track": config_dict(track_cfg), "model": _digest(config.model),
                "rig": rig_digest(config.model), "stop": stop})
    record = run_record(run_dir, fp)
    wall, timed = float(record.get("wall_seconds", 0.0)), int(record.get("timed_frames", 0))
    # A record written before the CPU time was measured has none: the run's figure is then unknown.
    usage = _usage_of(record) if timed == 0 or "cpu_seconds" in record else None

    def write_record():
        fields = {"fingerprint": fp, "wall_seconds": wall, "timed_frames": timed, "take": str(take.path),
                  "stop": stop}
        if usage is not None:
            fields.update(cpu_seconds=usage.cpu_seconds, steal_ticks=usage.steal_ticks,
                          total_ticks=usage.total_ticks)
        write_json_atomic(run_dir / RUN_RECORD, fields)

    run_dir.mkdir(parents=True, exist_ok=True)
    write_record()
    before = finished_frames(run_dir)
    if warm_up is not None and before < stop:
        warm_up(take, config.model, track_cfg)
    t0, h0 = time.perf_counter(), host_times()
    run_track(take.path, config.model, run_dir, config=track_cfg, stop=stop, exports=(), progress=config.progress)
    seconds, used = time.perf_counter() - t0, usage_between(h0, host_times())
    done = finished_frames(run_dir) - before
    if done > 0:
        wall, timed = wall + seconds, timed + done
        usage = usage + used if usage is not None else None
        write_record()
    ev = run_eval(run_dir, gt=_ground_truth_for(take, stop, run_dir), measure=False, model=model)
    diagnostics = _read_json(run_dir / "diagnostics.json")
    return score(ev, take.first_scored, diagnostics, wall, timed, motion.name, motion.motion_type, variant.name,
                 str(run_dir), usage)


def run_record(run_dir: Path, fp: str) -> dict:
    """The run record (RUN_RECORD) of `run_dir` if it was made with fingerprint `fp`; otherwise the
    folder is removed (its run had other settings or another take) and the record is empty."""
    record = _read_json(run_dir / RUN_RECORD)
    if run_dir.exists() and record.get("fingerprint") != fp:
        log.info("%s: settings or take changed; tracking again", run_dir)
        shutil.rmtree(run_dir)
        record = {}
    return record


def _usage_of(record: dict) -> HostUsage:
    """The CPU time and ticks a run record holds (none yet: zero)."""
    return HostUsage(float(record.get("cpu_seconds", 0.0)), int(record.get("steal_ticks", 0)),
                     int(record.get("total_ticks", 0)))


def _kind_seconds(config: BenchConfig, motion: BenchMotion, variants: tuple[Variant, ...]) -> dict[str, float | None]:
    """Clip duration to render per take kind: the longest any of its variants tracks (None: the whole clip)."""
    out: dict[str, float | None] = {}
    for v in variants:
        s = variant_seconds(config, motion, v)
        if v.take not in out:
            out[v.take] = s
        else:
            prev = out[v.take]
            out[v.take] = None if prev is None or s is None else max(prev, s)
    return out


def run_bench(config: BenchConfig) -> BenchResult:
    """Run the benchmark `config` describes and write OUT/bench.json and OUT/bench.md."""
    from skintrack.model.load import load_model

    t_start = time.perf_counter()
    machine = Machine.current()
    motions = select_motions(config)
    variants = select_variants(config)
    if config.ablations and config.mismatched_model is None:
        log.warning("no --mismatched-model: the mismatched-model variant is left out")
    model = load_model(config.model)
    n_runs = len(motions) * len(variants)
    log.info("bench: %d motions x %d variants on %d CPUs (%s)", len(motions), len(variants), machine.cpu_count,
             machine.platform)
    rows: list[VariantResult] = []
    failures: list[RunFailure] = []
    k = 0
    warm_up = WarmUp(config.out)
    for motion in motions:
        takes: dict[str, PreparedTake] = {}
        for kind, seconds in _kind_seconds(config, motion, variants).items():
            log.info("%s: take '%s' (%s s from %.1f s)", motion.name, kind,
                     "all" if seconds is None else f"{seconds:g}", motion.start)
            takes[kind] = prepare_take(synth_config(config, motion, TAKE_KINDS[kind], seconds), config.progress)
        for variant in variants:
            k += 1
            log.info("[%d/%d] %s (%s) / %s: tracking", k, n_runs, motion.name, motion.motion_type, variant.name)
            try:
                row = track_variant(config, motion, variant, takes[variant.take], model, warm_up)
            except InputError as e:
                log.error("[%d/%d] %s / %s failed: %s", k, n_runs, motion.name, variant.name, e)
                failures.append(RunFailure(motion.name, variant.name, str(e)))
                continue
            log.info("[%d/%d] %s / %s: PDE %.2f%% (sd %.2f), MPJPE %.1f mm (p95 %.1f), lost %d of %d, %.2f fps",
                     k, n_runs, motion.name, variant.name, row.pde_mean, row.pde_std, row.mpjpe_mean_mm,
                     row.mpjpe_p95_mm, row.lost_frames, row.frames, row.fps_end_to_end)
            rows.append(row)
    if config.independent is not None:
        from skintrack.bench.independent import INDEPENDENT, read_independent, track_independent

        for item in read_independent(config.independent):
            log.info("independent take %s (%s, model %s): tracking", item.name, item.take, item.model.name)
            try:
                row = track_independent(item, config.out, config.track, config.progress, warm_up)
            except InputError as e:
                log.error("independent take %s failed: %s", item.name, e)
                failures.append(RunFailure(item.name, INDEPENDENT, str(e)))
                continue
            log.info("independent take %s: PDE %.2f%%, MPJPE %.1f mm, lost %d of %d, %.2f fps", item.name,
                     row.pde_mean, row.mpjpe_mean_mm, row.lost_frames, row.frames, row.fps_end_to_end)
            rows.append(row)
    settings = {
        "motions": str(config.motions), "model": str(config.model),
        "mismatched_model": None if config.mismatched_model is None else str(config.mismatched_model),
        "rig": "paper", "image_scale": config.image_scale, "fps": config.fps, "rest_frames": config.rest_frames,
        "blend_frames": config.blend_frames, "seed": config.seed, "quick": config.quick,
        "seconds": config.seconds, "ablations": config.ablations, "robustness": config.robustness,
        "beyond": config.beyond,
        "independent": None if config.independent is None else str(config.independent),
        "clips": {m.name: {"motion_type": m.motion_type, "start": m.start, "seconds": m.seconds} for m in motions},
        "track": config_dict(config.track),
    }
    result = BenchResult(tuple(rows), machine, settings, {v.name: v.description for v in variants},
                         time.perf_counter() - t_start, tuple(failures), warm_up.seconds)
    write_outputs(result, config.out)
    return result

