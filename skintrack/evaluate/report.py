"""`skintrack eval`: metrics of a tracker output, printed as a table, saved as metrics.json and as a
self-contained report.html (matplotlib SVG plots and base64 PNG images inline).

PDE comes from re-measuring the motion against its take (`capture.measure_silhouettes`) when the take
can be opened, else from the tracker's own per-frame figures in motion.npz. Joint errors need ground
truth (`--gt`). The frames the tracker recovered and those it still flags as lost come from the run's
own diagnostics.json (`run_frames.read_run_frames`). The page is the jinja2 template
skintrack/data/report.html.j2 filled with a view model of already formatted text (`report_view`).
"""

from __future__ import annotations

import dataclasses
import datetime
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack import __version__
from skintrack.errors import InputError
from skintrack.evaluate import images as report_images
from skintrack.evaluate.capture import FrameImages, measure_silhouettes
from skintrack.evaluate.ground_truth import read_ground_truth
from skintrack.evaluate.images import fit_width, label, png_data_uri
from skintrack.evaluate.joints import JointErrors, joint_errors
from skintrack.evaluate.keypoints import KeypointCheck
from skintrack.evaluate.run_frames import RunFrames, read_run_frames, run_settings
from skintrack.evaluate.silhouette import PdeSummary, summarize_pde
from skintrack.export.motion import Motion, read_motion
from skintrack.io_utils import write_json_atomic, write_text_atomic

log = logging.getLogger(__name__)

METRICS_FILE = "metrics.json"
REPORT_FILE = "report.html"
#: The report's jinja2 template, in skintrack/data.
TEMPLATE = "report.html.j2"
#: Width (pixels) of the images embedded in the report.
IMAGE_WIDTH = 480
#: How the PDE was obtained, in words.
_SOURCE = {"take": "re-measured on the take", "motion.npz": "as the tracker recorded it in motion.npz"}


@dataclass(frozen=True)
class HeldOutOffset:
    """A held-out camera's principal point refined against the tracked cameras (`refine_held_out`).

    Attributes:
        camera: its name; offset_px: (du, dv) pixels of its images, (0, 0) where not applied;
        median_before_px, median_after_px: its keypoints' median distance from the points triangulated
            from the tracked cameras, as calibrated and with the offset; points: keypoints used;
        applied: whether the score uses it (`RefineConfig.min_gain`, `min_offset_px`).
    """

    camera: str
    offset_px: tuple[float, float]
    median_before_px: float
    median_after_px: float
    points: int
    applied: bool


def _first_frame_pde(model, motion, camera, mask) -> float:
    """PDE (percent) of `model` posed at the motion's first frame in `camera` against `mask` (H, W)."""
    from skintrack.track.scene import Scene
    from skintrack.track.views import views_pde

    scene = Scene.of_cameras(model, [camera], motion.world_from_model)
    return float(views_pde(scene.views(motion.theta[0]), [mask])[0])


def refine_held_out(take, out_dir: Path, person_config=None, motion=None, model=None):
    """(take, offsets): the cameras the run in `out_dir` did not track, each with its principal point moved
    so that its body keypoints meet the points triangulated from the tracked cameras (as the run refined
    them), over the frames the run refined its own from (`skintrack.camera.refine.offset_against`). Only
    where the run looked at its own (OUT/camera_offsets.json): a held-out camera gets the calibration step
    the tracked ones had. The offset proposed by the keypoints (`RefineConfig.min_gain`, `min_offset_px`) is
    kept only where the tracked model at the run's first frame (`motion`, `model`) fits the camera's
    silhouette of that frame better with it (PDE at most `RefineConfig.pde_gain` times): the detector's keypoints
    lean differently in a view the tracked cameras do not share (on a render with an exact calibration a
    held-out camera's asked for 5-6 px, which dropped its IoU from 0.94 to 0.75). Its other frames'
    silhouettes stay unseen. Without `motion` the keypoints alone decide. `take` and () otherwise."""
    from skintrack.camera.refine import OFFSETS_FILE, RefineConfig, offset_against, read_offsets
    from skintrack.cues.person import PersonConfig, detect_keypoints

    tracked = run_tracked_cameras(out_dir)
    path = Path(out_dir) / OFFSETS_FILE
    if not tracked or not path.is_file():
        return take, ()
    held = [c for c in take.camera_names if c not in tracked]
    run_offsets = read_offsets(path)
    frames = run_offsets.frames
    if not held or not frames:
        return take, ()
    names = take.camera_names
    fixed = [names.index(c) for c in tracked if c in names]
    ids = fixed + [names.index(c) for c in held]
    keypoints, visibility, first = detect_keypoints(take, ids, frames[0], frames[-1] + 1,
                                                    person_config if person_config is not None else PersonConfig(),
                                                    step=run_offsets.step, first_views=True)
    if motion is not None and motion.n_frames == 0:
        first = None  # the run's refinement looked at its first frame, the motion's first (config.json start)
    cfg = RefineConfig()
    results, offsets = [], {}
    fixed_cameras = [take.cameras[i] for i in fixed]
    for j, name in enumerate(held):
        col = len(fixed) + j
        cam = take.cameras[names.index(name)]
        offset, before, after, n = offset_against(fixed_cameras, keypoints[:, :len(fixed)], visibility[:, :len(fixed)],
                                                  cam, keypoints[:, col], visibility[:, col], cfg)
        applied = bool(np.isfinite(before) and after <= (1.0 - cfg.min_gain) * before
                       and np.linalg.norm(offset) >= cfg.min_offset_px)
        judged = None
        if applied and motion is not None and model is not None and first is not None:
            judged = [_first_frame_pde(model, motion, c, first[col].mask) for c in (cam, cam.shifted(*offset))]
            applied = bool(judged[1] <= cfg.pde_gain * judged[0])
        results.append(HeldOutOffset(name, (float(offset[0]), float(offset[1])) if applied else (0.0, 0.0),
                                     before, after, n, applied))
        if applied:
            offsets[name] = (float(offset[0]), float(offset[1]))
        log.info("held-out camera %s: a principal point moved by (%+.1f, %+.1f) px brings its keypoints of frames "
                 "%s from %.1f to %.1f px (median over %d) of those triangulated from the tracked cameras%s: %s",
                 name, offset[0], offset[1], ", ".join(map(str, frames)), before, after, n,
                 "" if judged is None else f"; the first frame's silhouette PDE {judged[0]:.2f}% as calibrated, "
                                           f"{judged[1]:.2f}% moved",
                 "refined" if applied else "left as calibrated")
    # The take's image pixels here are its files' (eval opens it at full size): the offsets apply as they are.
    return (take.shifted(offsets) if offsets else take), tuple(results)


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Everything `skintrack eval` reports.

    Attributes:
        motion: the evaluated motion.
        camera_names: (C,) cameras.
        pde: (F, C) float64 percent (NaN: not measured).
        iou: (F, C) float64 or None (not measured when PDE comes from motion.npz).
        pde_source: "take" (re-measured) or "motion.npz" (the tracker's figures).
        summaries: per-camera and overall PDE statistics (the paper's Table 1).
        joints: joint errors against ground truth, or None.
        gt_path: the ground truth used, or None.
        images: report images of chosen frames.
        videos: overlay videos written.
        keypoints: the tracked joints against triangulated body keypoints, or None.
        held_out: cameras of the take that the tracking did not use (its config.json `cameras`): their
            rows score the model against silhouettes it never saw, and "all" leaves them out.
        held_out_offsets: the principal points of held-out cameras refined against the tracked cameras
            (`refine_held_out`), where the run refined its own.
        run_frames: the frames the tracker recovered and those its loss test still flags, from the
            run's diagnostics.json (row i is motion frame i), or None when the run has none.
        stride: the PDE was re-measured on every stride-th frame (and on the report's frames); 1 when
            it comes from motion.npz.
    """

    motion: Motion
    camera_names: tuple[str, ...]
    pde: np.ndarray
    iou: np.ndarray | None
    pde_source: str
    summaries: tuple[PdeSummary, ...]
    joints: JointErrors | None
    gt_path: Path | None
    images: tuple[FrameImages, ...]
    videos: tuple[Path, ...]
    held_out: tuple[str, ...] = ()
    held_out_offsets: tuple[HeldOutOffset, ...] = ()
    keypoints: KeypointCheck | None = None
    run_frames: RunFrames | None = None
    stride: int = 1


@dataclass(frozen=True)
class ShownFrame:
    """A frame the report shows images of, and why it was chosen ("the middle frame", ...)."""

    frame: int
    reason: str


def _report_frames(motion: Motion) -> tuple[ShownFrame, ...]:
    """The middle frame and the frame with the worst mean stored PDE (when known), in frame order;
    a frame that is both is listed once with both reasons."""
    reasons: dict[int, list[str]] = {motion.n_frames // 2: ["the middle frame"]}
    if motion.pde.size and np.any(np.isfinite(motion.pde)):
        finite = np.isfinite(motion.pde)
        per_frame = np.where(finite, motion.pde, 0.0).sum(axis=1) / np.maximum(finite.sum(axis=1), 1)
        per_frame[~finite.any(axis=1)] = -np.inf
        worst = int(np.argmax(per_frame))
        reasons.setdefault(worst, []).append(
            f"the worst frame (highest mean PDE in motion.npz, {per_frame[worst]:.1f} %)")
    return tuple(ShownFrame(f, " and ".join(reasons[f])) for f in sorted(reasons))


def run_silhouette_config(out_dir: Path):
    """The `SilhouetteConfig` the run in `out_dir` tracked with (its config.json), or None when the
    run has no readable config.json (then the defaults are used, with a log line)."""
    from skintrack.cues.silhouette import SilhouetteConfig

    return run_settings(out_dir, SilhouetteConfig, ("cues", "silhouette"), "measuring with the defaults")


def run_tracked_cameras(out_dir: Path) -> tuple[str, ...]:
    """The cameras the run in `out_dir` tracked with (its config.json `cameras`); () for all of them."""
    import json

    try:
        data = json.loads((Path(out_dir) / "config.json").read_text(encoding="utf-8"))
        cameras = data["config"]["cameras"]
    except (OSError, ValueError, KeyError, TypeError):
        return ()
    return tuple(str(c) for c in cameras) if isinstance(cameras, list) else ()


def _summaries(table: np.ndarray, cams: tuple[str, ...], ious, held_out: tuple[str, ...]):
    """Per-camera rows and "all" over the tracked cameras, then a row per held-out camera."""
    if not held_out:
        return summarize_pde(table, cams, ious)
    used = [k for k, c in enumerate(cams) if c not in held_out]
    rows = list(summarize_pde(table[:, used], tuple(cams[k] for k in used), None if ious is None else ious[:, used]))
    for name in held_out:
        k = cams.index(name)
        row = summarize_pde(table[:, [k]], (name,), None if ious is None else ious[:, [k]])[0]
        rows.append(dataclasses.replace(row, name=f"{name} held out"))
    return tuple(rows)


def evaluate_output(
    out: str | Path,
    gt: str | Path | None = None,
    take: str | Path | None = None,
    stride: int = 1,
    bones: tuple[str, ...] | None = None,
    measure: bool = True,
    video: bool = False,
    model=None,
    keypoints: bool = False,
    progress: bool = True,
    refine_held: bool = True,
) -> Evaluation:
    """Evaluate a tracker output (its directory); writes only the overlay videos (when `video`).

    Args:
        out: the tracker's output directory (motion.npz inside).
        gt: ground-truth .npz, or None.
        take: the take's directory (default: the one recorded in motion.npz).
        bones: score the joints against `gt` over these bones only (those the run and `gt` share among
            them), or None for every bone the two share.
        stride: re-measure PDE on every stride-th frame.
        measure: re-measure PDE against the take (False: use motion.npz's figures, no images).
        video: write OUT/overlay_<camera>.mp4 (model outline and skeleton over the input).
        model: the motion's `BodyModel` if already loaded.
        keypoints: also compare the tracked joints with body keypoints detected in every camera and
            triangulated (`skintrack.evaluate.keypoints`; needs the `person` extra and the take).
        progress: show a progress bar (stderr) over the frames of the re-measure pass.
        refine_held: refine the principal points of held-out cameras as the run refined its own
            (`refine_held_out`); False scores them as calibrated.
    """
    if stride < 1:
        raise InputError(f"stride must be >= 1, got {stride}")
    motion = read_motion(out)
    out_dir = motion.path.parent
    if model is None:
        from skintrack.export import load_motion_model

        model = load_motion_model(motion)
    opened = open_motion_take(motion, take, "using the PDE stored in motion.npz, no images") if (measure or video) \
        else None
    if video and opened is None:
        raise InputError("--video needs the take (give --take)")
    silhouettes = run_silhouette_config(out_dir)
    held_offsets = ()
    if opened is not None and refine_held:
        opened, held_offsets = refine_held_out(opened, out_dir, None if silhouettes is None else silhouettes.person,
                                               motion, model)
    if keypoints and opened is None:
        raise InputError("the keypoint cross-check needs the take (give --take)")
    # Where the re-measure runs the person model on every frame anyway, the keypoint check shares its pass.
    collector = None
    if (keypoints and measure and stride == 1 and silhouettes is not None and silhouettes.method == "person"
            and not opened.has_masks):
        from skintrack.evaluate.keypoints import KeypointCollector

        collector = KeypointCollector(motion, opened.cameras)
    pde = _pde_measures(motion, model, opened, measure, video, stride, out_dir, silhouettes, collector, progress)
    joints, gt_path = (None, None) if gt is None else _ground_truth_errors(motion, model, gt, bones)
    check = None
    if collector is not None:
        check = collector.result()
    elif keypoints:
        from skintrack.evaluate.keypoints import keypoint_crosscheck

        check = keypoint_crosscheck(motion, opened, stride, None if silhouettes is None else silhouettes.person)
    cams = pde.camera_names
    tracked = run_tracked_cameras(out_dir)
    held_out = tuple(c for c in cams if tracked and c not in tracked) if pde.source == "take" else ()
    return Evaluation(motion, tuple(cams), pde.table, pde.iou, pde.source,
                      _summaries(pde.table, tuple(cams), pde.iou, held_out),
                      joints, gt_path, tuple(pde.images), tuple(pde.videos), held_out,
                      tuple(o for o in held_offsets if o.camera in held_out), check,
                      _motion_run_frames(read_run_frames(out_dir), motion.n_frames),
                      stride if pde.source == "take" else 1)


def open_motion_take(motion: Motion, take: str | Path | None, without: str):
    """The take of `motion`: `take`, else the one motion.npz names; None (with a warning saying what the
    caller does `without` it) where the motion names none or its own cannot be opened. A take given
    here that cannot be opened is an error (InputError)."""
    from skintrack.take.take import open_take

    take_dir = take if take is not None else (motion.take or None)
    if take_dir is None:
        log.warning("motion.npz names no take: %s", without)
        return None
    try:
        opened = open_take(take_dir, truncate=True)
    except InputError as e:
        if take is not None:
            raise
        log.warning("cannot open the motion's take (%s): %s", e, without)
        return None
    return with_run_offsets(opened, Path(motion.path).parent)


def with_run_offsets(take, out_dir: Path):
    """`take` with the camera offsets the run refined and tracked with (OUT/camera_offsets.json,
    `skintrack.camera.refine`), where it has them: eval, the overlays and the viewer then see the cameras
    as the tracker did."""
    from skintrack.camera.refine import OFFSETS_FILE, read_offsets

    path = Path(out_dir) / OFFSETS_FILE
    if not path.is_file():
        return take
    known = {n: o for n, o in read_offsets(path).offsets_px.items() if n in take.camera_names}
    if known:
        log.info("cameras as the run refined them (%s): %s", path, ", ".join(
            f"{n} ({o[0]:+.1f}, {o[1]:+.1f}) px" for n, o in known.items()))
    return take.shifted(known)


@dataclass(frozen=True, eq=False)
class _PdeMeasures:
    """The PDE table the evaluation reports, and what the re-measure pass wrote.

    Attributes:
        camera_names: (C,) cameras of the table.
        table: (F, C) float64 PDE percent (NaN: not measured).
        iou: (F, C) float64, or None when the PDE comes from motion.npz.
        source: "take" or "motion.npz".
        images: report images of the shown frames.
        videos: overlay videos written.
    """

    camera_names: tuple[str, ...]
    table: np.ndarray
    iou: np.ndarray | None
    source: str
    images: tuple[FrameImages, ...]
    videos: tuple[Path, ...]


def _pde_measures(motion: Motion, model, opened, measure: bool, video: bool, stride: int, out_dir: Path,
                  silhouettes, collector, progress: bool) -> _PdeMeasures:
    """Re-measure the PDE on the take `opened` (when `measure`; overlay videos into `out_dir` when
    `video`), else take motion.npz's figures (see `evaluate_output` for the options)."""
    if opened is not None and (measure or video):
        shown = [s.frame for s in _report_frames(motion)] if measure else ()
        m = measure_silhouettes(motion, model, opened, shown,
                                stride if measure else motion.n_frames + 1, out_dir if video else None,
                                silhouette_config=silhouettes,
                                on_person=None if collector is None else collector.add, progress=progress)
        if measure:
            return _PdeMeasures(m.camera_names, m.pde, m.iou, "take", m.images, m.videos)
        return _PdeMeasures(motion.camera_names, motion.pde, None, "motion.npz", (), m.videos)
    return _PdeMeasures(motion.camera_names, motion.pde, None, "motion.npz", (), ())


def _ground_truth_errors(motion: Motion, model, gt: str | Path,
                         bones: tuple[str, ...] | None = None) -> tuple[JointErrors, Path]:
    """Joint errors of `motion` against the ground truth file `gt` over their common first frames (and
    the bones of `bones` only, where given), and its path."""
    truth = read_ground_truth(gt)
    if bones is not None:
        wanted = set(bones)
        keep = [i for i, name in enumerate(truth.bone_names) if name in wanted]
        truth = dataclasses.replace(truth, bone_names=tuple(truth.bone_names[i] for i in keep),
                                    bone_heads_world=truth.bone_heads_world[:, keep])
    n = min(truth.n_frames, motion.n_frames)
    if truth.n_frames != motion.n_frames:
        log.warning("ground truth has %d frames, the motion %d: comparing the first %d",
                    truth.n_frames, motion.n_frames, n)
    joints = joint_errors(
        motion.bone_names, motion.bone_heads_world[:n], truth.bone_names, truth.bone_heads_world[:n],
        parents=np.asarray(model.parents), dofs=tuple(model.dofs),
        pred_theta=motion.theta[:n], pred_dof_names=motion.dof_names,
        gt_theta=None if truth.theta is None else truth.theta[:n], gt_dof_names=truth.dof_names,
    )
    return joints, truth.path


def _motion_run_frames(rf: RunFrames | None, n_frames: int) -> RunFrames | None:
    """`rf` cut to the motion's `n_frames` rows (diagnostics.json row i is motion frame i)."""
    if rf is None or len(rf.frame_indices) == n_frames:
        return rf
    log.warning("diagnostics.json has %d frames, the motion %d: marking the first %d",
                len(rf.frame_indices), n_frames, min(len(rf.frame_indices), n_frames))
    n = min(len(rf.frame_indices), n_frames)
    return rf.first(n)


def _num(v: float, digits: int = 2):
    return None if not np.isfinite(v) else round(float(v), digits)


def metrics_dict(ev: Evaluation) -> dict:
    """The content of metrics.json (lengths in millimetres, angles in degrees, PDE in percent; frames
    are motion frames, counted from 0). "tracking" holds the frames the tracker recovered and those its
    own loss test still flags (no ground truth); "joints" "lost_frames" are those over the MPJPE
    threshold against ground truth."""
    d: dict = {
        "skintrack_version": __version__,
        "motion": str(ev.motion.path),
        "frames": ev.motion.n_frames,
        "fps": ev.motion.fps,
        "pde_source": ev.pde_source,
        "pde": {
            "summary": [
                {"camera": s.name, "frames": s.frames, "mean_percent": _num(s.mean, 3),
                 "std_percent": _num(s.std, 3), "max_percent": _num(s.max, 3), "mean_iou": _num(s.mean_iou, 4)}
                for s in ev.summaries
            ],
            "cameras": list(ev.camera_names),
            "held_out": list(ev.held_out),
            "held_out_offsets": {o.camera: {"offset_px": list(o.offset_px), "applied": o.applied,
                                            "median_before_px": round(o.median_before_px, 2),
                                            "median_after_px": round(o.median_after_px, 2), "keypoints": o.points}
                                 for o in ev.held_out_offsets},
            "per_frame_percent": [[_num(v, 3) for v in row] for row in ev.pde],
        },
    }
    if ev.run_frames is not None:
        rf = ev.run_frames
        lost = np.flatnonzero(rf.lost)
        d["tracking"] = {
            "source": "diagnostics.json",
            "frames": int(rf.lost.size),
            "recovered": rf.n_recovered,
            "lost": rf.n_lost,
            "recovered_frames": [int(f) for f in np.flatnonzero(rf.recovered)],
            "lost_frames": [int(f) for f in lost],
            "lost_reasons": [rf.reasons[f] for f in lost],
            "tracked_back_frames": [int(f) for f in np.flatnonzero(rf.tracked_back)],
        }
    if ev.keypoints is not None:
        k = ev.keypoints
        d["keypoints"] = {
            "frames": k.frames,
            "mean_mm": _num(1000 * k.mean_m),
            "per_joint_mm": {n: _num(1000 * v) for n, v in zip(k.names, k.per_joint_m)},
            "bones": dict(zip(k.names, k.bones)),
        }
    if ev.joints is not None:
        j = ev.joints
        d["joints"] = {
            "ground_truth": str(ev.gt_path),
            "bones": list(j.bone_names),
            "mpjpe_mm": _num(1000 * j.mpjpe),
            "pa_mpjpe_mm": _num(1000 * j.pa_mpjpe),
            "per_joint_mm": {n: _num(1000 * v) for n, v in zip(j.bone_names, j.per_joint)},
            "per_frame_mm": [_num(1000 * v) for v in j.per_frame],
            "pa_per_frame_mm": [_num(1000 * v) for v in j.pa_per_frame],
            "lost_threshold_mm": 1000 * j.lost_threshold,
            "lost_frames": [int(f) for f in j.lost_frames],
            "hinges": [{"bone": h.bone, "method": h.method, "mean_deg": _num(h.mean_deg),
                        "max_deg": _num(float(np.max(h.per_frame_deg)) if h.per_frame_deg.size else np.nan)}
                       for h in j.hinges],
        }
    return d


def _mm(metres: float) -> str:
    return "-" if not np.isfinite(metres) else f"{1000 * metres:.0f} mm"


def table_text(ev: Evaluation) -> str:
    """The console table: PDE per camera and overall (frames, mean %, st. dev. %), then joint errors."""
    lines = [f"PDE ({_SOURCE[ev.pde_source]}), {ev.motion.n_frames} frames at {ev.motion.fps:g} fps"]
    lines.append(f"{'camera':<16}{'frames':>8}{'mean %':>10}{'st.dev %':>10}{'max %':>10}{'IoU':>8}")
    for s in ev.summaries:
        lines.append(f"{s.name:<16}{s.frames:>8d}{s.mean:>10.2f}{s.std:>10.2f}{s.max:>10.2f}"
                     f"{'' if not np.isfinite(s.mean_iou) else f'{s.mean_iou:.3f}':>8}")
    if ev.held_out:
        lines.append(f"held out: {', '.join(ev.held_out)}, which the tracking did not use ('all' leaves them out)")
        for o in ev.held_out_offsets:
            lines.append(f"held-out camera {o.camera}: principal point "
                         + (f"refined by ({o.offset_px[0]:+.1f}, {o.offset_px[1]:+.1f}) px" if o.applied
                            else "as calibrated")
                         + f" (its keypoints {o.median_before_px:.1f} -> {o.median_after_px:.1f} px from those of the "
                           "tracked cameras; --held-out-as-calibrated scores it unrefined)")
    if ev.keypoints is not None:
        k = ev.keypoints
        lines.append("")
        lines.append(f"Keypoint cross-check over {k.frames} frames: tracked joints {1000 * k.mean_m:.0f} mm from the "
                     "joints triangulated from 2D body keypoints")
        lines.append("  " + ", ".join(f"{n} {_mm(v)}" for n, v in zip(k.names, k.per_joint_m)))
    if ev.joints is not None:
        j = ev.joints
        lines.append("")
        lines.append(f"Joint errors over {len(j.bone_names)} bones ({ev.gt_path.name}):")
        lines.append(f"  MPJPE {1000 * j.mpjpe:.1f} mm   PA-MPJPE {1000 * j.pa_mpjpe:.1f} mm   "
                     f"lost frames (> {1000 * j.lost_threshold:.0f} mm): {len(j.lost_frames)}")
        worst = np.argsort(j.per_joint)[::-1][:5]
        lines.append("  worst joints: " + ", ".join(f"{j.bone_names[i]} {1000 * j.per_joint[i]:.0f} mm"
                                                   for i in worst))
        for h in j.hinges:
            lines.append(f"  hinge {h.bone:<18} {h.mean_deg:6.1f} deg ({h.method})")
    return "\n".join(lines)


def _cell(v: float, fmt: str = "{:.2f}") -> str:
    return "\u2013" if not np.isfinite(v) else fmt.format(v)


def frame_list(frames, limit: int = 40) -> str:
    """Frame numbers (K,) int as text, consecutive runs joined: "42, 64\u201366, 90"; at most `limit`
    runs, then how many frames are left out."""
    f = np.unique(np.asarray(frames, dtype=np.int64))
    if f.size == 0:
        return "none"
    breaks = np.flatnonzero(np.diff(f) > 1)
    runs = list(zip(np.concatenate([[0], breaks + 1]), np.concatenate([breaks, [f.size - 1]])))
    parts = [f"{f[a]}" if a == b else f"{f[a]}\u2013{f[b]}" for a, b in runs[:limit]]
    if len(runs) > limit:
        parts.append(f"and {int(f.size - runs[limit][0])} more")
    return ", ".join(parts)


def _hex(bgr: tuple[int, int, int]) -> str:
    """"#rrggbb" of a BGR colour of `images`."""
    b, g, r = bgr
    return f"#{r:02x}{g:02x}{b:02x}"


@dataclass(frozen=True)
class Image:
    """One image of the report: a PNG data URI and its caption."""

    uri: str
    caption: str


@dataclass(frozen=True)
class FrameView:
    """The images of one shown frame, under a heading that says why it was chosen."""

    heading: str
    images: tuple[Image, ...]


@dataclass(frozen=True)
class Table:
    """A table of text: header (K,), rows of K cells each."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class ReportView:
    """What report.html.j2 shows, all text already formatted; the plots are SVG markup (`Markup`).

    Attributes:
        intro: the run, its model and take, the version and date.
        pde_note: how the PDE was obtained.
        pde_table: the per-camera summary.
        held_out: a sentence on the held-out cameras, or "".
        pde_plot: PDE per frame, or "".
        tracking: a sentence on the recovered and lost frames, or "" when the run has no diagnostics.
        lost_table: why each lost frame looks lost (or None).
        joints_note, joints_table, joint_plots: the joint errors against ground truth (None / () without).
        keypoints_note: the keypoint cross-check, or "".
        key: the silhouette comparison's colour key, (label, background colour) pairs.
        frames: the shown frames.
        videos: a sentence on the overlay videos, or "".
    """

    intro: str
    pde_note: str
    pde_table: Table
    held_out: str
    pde_plot: str
    tracking: str
    lost_table: Table | None
    joints_note: str
    joints_table: Table | None
    joint_plots: tuple[str, ...]
    keypoints_note: str
    key: tuple[tuple[str, str], ...]
    frames: tuple[FrameView, ...]
    videos: str


def _measured_rows(ev: Evaluation) -> np.ndarray:
    """(N,) int64 motion frames whose PDE was measured (every stride-th and the shown frames)."""
    rows = np.arange(0, ev.motion.n_frames, ev.stride)
    if ev.stride > 1:
        rows = np.union1d(rows, [fi.frame for fi in ev.images]).astype(np.int64)
    return rows


#: At most this many lost frames are listed with their reasons in the report (metrics.json has all).
LOST_ROWS = 20


def _tracking_text(ev: Evaluation) -> tuple[str, Table | None]:
    """The sentence on the recovered and lost frames, and the table of why each lost frame looks lost."""
    rf = ev.run_frames
    if rf is None:
        return "", None
    rec, lost = np.flatnonzero(rf.recovered), np.flatnonzero(rf.lost)

    def listed(frames):
        return f" ({frame_list(frames)})" if frames.size else ""

    text = (f"From the run's own records (diagnostics.json, the tracker's loss test on its final estimates; "
            f"no ground truth): {rf.n_recovered} of {rf.lost.size} frames were recovered by the recovery "
            f"search{listed(rec)}, and {rf.n_lost} still look{'s' if rf.n_lost == 1 else ''} lost{listed(lost)}.")
    back = np.flatnonzero(rf.tracked_back)
    if back.size:
        text += (f" {back.size} frame{'s' if back.size != 1 else ''} took {'their' if back.size != 1 else 'its'} pose "
                 f"from the second pass, tracked backwards from a later well-tracked frame{listed(back)}.")
    if not lost.size:
        return text, None
    rows = tuple((str(f), str(rf.reasons[f])) for f in lost[:LOST_ROWS])
    if lost.size > LOST_ROWS:
        rows += (("…", f"{lost.size - LOST_ROWS} more in metrics.json"),)
    return text, Table(("frame", "why it looks lost"), rows)


def report_view(ev: Evaluation, now: datetime.datetime | None = None) -> ReportView:
    """The view model of the report (plots drawn, images encoded); `now` stamps it (default: now)."""
    from markupsafe import Markup

    from skintrack.evaluate import plots

    m = ev.motion
    now = now if now is not None else datetime.datetime.now()
    frames = np.arange(m.n_frames)
    marks = None
    if ev.run_frames is not None:
        marks = plots.FrameMarks(np.flatnonzero(ev.run_frames.recovered), np.flatnonzero(ev.run_frames.lost))
    pde_table = Table(("camera", "frames", "mean %", "st. dev. %", "max %", "IoU"), tuple(
        (s.name, str(s.frames), _cell(s.mean), _cell(s.std), _cell(s.max), _cell(s.mean_iou, "{:.3f}"))
        for s in ev.summaries))
    pde_note = ("PDE: pixels where the observed and the model silhouettes disagree, as a percentage of the observed "
                f"silhouette's pixels, per camera and frame ({_SOURCE[ev.pde_source]}"
                + (f", one frame in {ev.stride} and the frames shown below" if ev.stride > 1 else "") + ").")
    held_out = (f"Held out: {', '.join(ev.held_out)}, which the tracking did not use; \"all\" leaves "
                f"{'it' if len(ev.held_out) == 1 else 'them'} out." if ev.held_out else "")
    pde_plot = ""
    if ev.pde.shape[1]:
        rows = _measured_rows(ev)
        pde_plot = Markup(plots.pde_plot_svg(rows, ev.pde[rows], ev.camera_names, marks, m.n_frames))
    tracking, lost_table = _tracking_text(ev)

    joints_note, joints_table, joint_plots = "", None, ()
    if ev.joints is not None:
        j = ev.joints
        n = j.per_frame.size
        joints_note = (f"Against {ev.gt_path}, over the {len(j.bone_names)} bones named alike in both. "
                       "PA-MPJPE: after a per-frame similarity (Procrustes with scale) alignment.")
        rows_j = [("MPJPE", f"{1000 * j.mpjpe:.1f} mm"), ("PA-MPJPE", f"{1000 * j.pa_mpjpe:.1f} mm"),
                  (f"lost frames (MPJPE > {1000 * j.lost_threshold:.0f} mm)",
                   f"{len(j.lost_frames)} of {n}" + (f": {frame_list(j.lost_frames)}" if len(j.lost_frames) else ""))]
        rows_j += [(f"hinge {hg.bone} ({hg.method})", f"{hg.mean_deg:.1f}\u00b0") for hg in j.hinges]
        joints_table = Table(("metric", "value"), tuple(rows_j))
        joint_plots = (
            Markup(plots.joint_error_plot_svg(frames[:n], 1000 * j.per_frame, 1000 * j.pa_per_frame,
                                              1000 * j.lost_threshold, j.lost_frames, marks)),
            Markup(plots.joint_bar_plot_svg(j.bone_names, 1000 * j.per_joint)),
        )
        if j.hinges:
            joint_plots += (Markup(plots.hinge_plot_svg(frames[:n], [(hg.bone, hg.per_frame_deg) for hg in j.hinges],
                                                        marks)),)
    keypoints_note = ""
    if ev.keypoints is not None:
        k = ev.keypoints
        keypoints_note = (f"Keypoint cross-check over {k.frames} frames: the tracked joints are {1000 * k.mean_m:.0f} mm "
                          "from the joints triangulated from 2D body keypoints ("
                          + ", ".join(f"{n} {_mm(v)}" for n, v in zip(k.names, k.per_joint_m)) + ").")

    reasons = {s.frame: s.reason for s in _report_frames(m)}
    views = []
    for fi in ev.images:
        images = []
        for c, (cmp_img, over) in enumerate(zip(fi.comparison, fi.overlay)):
            cam, pde_text = ev.camera_names[c], _cell(fi.pde[c])
            for img, what in ((cmp_img, "Silhouette comparison"), (over, "Model outline and skeleton over the input")):
                images.append(Image(png_data_uri(label(fit_width(img, IMAGE_WIDTH), cam)),
                                    f"{what}, camera {cam}: PDE {pde_text} %"))
        reason = reasons.get(fi.frame)
        views.append(FrameView(f"Frame {fi.frame}: {reason}" if reason else f"Frame {fi.frame}", tuple(images)))
    # The colour key stays three styled words of HTML rather than a drawn legend: it is text next to the
    # images it explains, a few hundred bytes against several kB of SVG, and its colours come from the
    # same constants as the images, so the two cannot drift apart.
    key = (("observed only", _hex(report_images.OBSERVED_ONLY)), ("model only", _hex(report_images.MODEL_ONLY)),
           ("both", _hex(report_images.BOTH)))
    videos = ("Overlay videos: " + ", ".join(p.name for p in ev.videos) + " (beside this report).") if ev.videos else ""
    intro = (f"{m.path}: {m.n_frames} frames at {m.fps:g} fps, model {m.model}, take {m.take or 'unknown'}. "
             f"skintrack {__version__}, {now.strftime('%Y-%m-%d %H:%M')}.")
    return ReportView(intro, pde_note, pde_table, held_out, pde_plot, tracking, lost_table, joints_note,
                      joints_table, joint_plots, keypoints_note, key, tuple(views), videos)


def _environment():
    """The jinja2 environment of the report template (skintrack/data), HTML autoescaped."""
    import jinja2

    return jinja2.Environment(loader=jinja2.PackageLoader("skintrack", "data"), autoescape=True,
                              undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                              keep_trailing_newline=True)


def report_html(ev: Evaluation, now: datetime.datetime | None = None) -> str:
    """The self-contained HTML report (the template filled with `report_view`)."""
    return _environment().get_template(TEMPLATE).render(v=report_view(ev, now))


def run_eval(out: str | Path, **options) -> Evaluation:
    """Evaluate (see `evaluate_output` for the options) and write OUT/metrics.json and OUT/report.html."""
    from skintrack.export.motion import motion_path
    from skintrack.io_utils import prepare_output_dir

    prepare_output_dir(motion_path(out).parent, "run folder")  # before the work, not after it
    ev = evaluate_output(out, **options)
    out_dir = ev.motion.path.parent
    write_json_atomic(out_dir / METRICS_FILE, metrics_dict(ev))
    write_text_atomic(out_dir / REPORT_FILE, report_html(ev))
    return ev
