"""The frame-to-frame tracker: theta(t) from theta(t-1), the images at t-1 and t, and the model.

For every frame after the first: cues (silhouette, border map, KLT tracks from t-1 to t) are
extracted for all cameras; the tracks are attached to the model rendered at theta(t-1) (flow
correspondences); the start pose is predicted; `solve_frame` alternates silhouette correspondences
and bounded LM. The first frame is refined from the initial placement with silhouettes only.
The model rendered at the final pose gives the PDE and the next frame's flow correspondences.

State is checkpointed after each frame (`checkpoint.py`); outputs are written atomically at the end.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from skintrack import __version__
from skintrack.cues.border import BorderMap
from skintrack.cues.consistency import ConsistencyConfig, consistent_masks
from skintrack.cues.extract import CameraCues, CueConfig, FrameCues
from skintrack.cues.from_take import extractor_for_take, masks_are_silhouettes
from skintrack.errors import InputError
from skintrack.io_utils import write_json_atomic
from skintrack.threads import in_background, one_ahead, opencv_threads
from skintrack.track.checkpoint import STAGES, Checkpoint, fingerprint, frames_per_second, load_checkpoint
from skintrack.track.correspondence import Correspondences
from skintrack.track.matching import FlowMatchConfig, flow_correspondences
from skintrack.track.recovery import LossConfig, RecoveryConfig, loss_reason, recover
from skintrack.track.second_pass import (SecondPassConfig, SecondPassResult, lost_flags, lost_stretches,
                                         second_pass)
from skintrack.track.scene import Scene
from skintrack.track.shape_fit import ShapeCheckConfig, ShapeFitConfig
from skintrack.track.solver import FrameSolution, SolverConfig, solve_frame
from skintrack.track.views import missed_parts, views_pde

log = logging.getLogger(__name__)

#: `TrackConfig.fit_shape` values.
FIT_SHAPE_MODES = ("auto", "on", "off")
#: `TrackConfig.refine_calibration` values.
REFINE_CALIBRATION_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class TrackConfig:
    """Everything that determines a tracking run's result (saved as OUT/config.json)."""

    #: The per-frame minimisation: weights, robust losses, rounds (`SolverConfig`).
    solver: SolverConfig = field(default_factory=SolverConfig)
    #: How flow tracks become correspondences (`FlowMatchConfig`).
    flow_match: FlowMatchConfig = field(default_factory=FlowMatchConfig)
    #: The image cues: silhouettes and KLT flow (`CueConfig`).
    cues: CueConfig = field(default_factory=CueConfig)
    #: Use the flow cue (ablations switch one cue off).
    use_flow: bool = True
    #: Use the silhouette cue.
    use_silhouettes: bool = True
    #: Start pose of each frame: "previous" (theta(t-1), the paper) or "constant_velocity".
    prediction: str = "constant_velocity"
    #: Outer rounds for the first frame (silhouettes only, from the initial placement); 0 takes the start pose
    #: as init.json states it. Automatic placement refines on its own. Measurements: docs/history/settings.md.
    first_frame_rounds: int = 0
    #: Border offset (pixels) of the silhouette matches where they are keyed (chroma key or plate), not the take's
    #: masks (`SilhouetteMatchConfig.border_offset_px`); None: the solver's. Measurements: docs/history/settings.md.
    keyed_border_offset_px: float | None = 0.0
    #: Fit the subject's shape (per-bone scales, `shape_fit.py`) at the first frame (an open A- or T-pose): "on"
    #: always, "off" never, "auto" where the model disagrees with that frame (the rules: `shape_check`).
    fit_shape: str = "auto"
    #: Move each camera's principal point so that the body keypoints of the first `refine_frames` frames agree
    #: across the views (`skintrack.camera.refine`): "auto" with person silhouettes (real footage), "on" always
    #: (needs the person model), "off" never. Kept only where it lowers the keypoints' reprojection error.
    refine_calibration: str = "auto"
    #: Frames whose keypoints the refinement uses, every `refine_step`-th from the run's start.
    refine_frames: int = 5
    refine_step: int = 2
    #: Rounds, priors and bounds of that shape fit (`ShapeFitConfig`).
    shape_fit: ShapeFitConfig = field(default_factory=ShapeFitConfig)
    #: When the shape is fitted and a fitted shape kept (`ShapeCheckConfig`).
    shape_check: ShapeCheckConfig = field(default_factory=ShapeCheckConfig)
    #: Vertices of the decimated mesh the solver renders for its silhouette correspondences (`model.decimate`); None:
    #: the model's own mesh (the PDE and the flow always use it). Lower: faster, a coarser outline.
    render_vertices: int | None = 4000
    #: Restrict every camera's silhouette to the projection of all cameras' visual hull (`cues/consistency.py`), carved
    #: around the last finished pose: drops what only one camera sees (a second person's shadow, a badly keyed patch).
    consistent_silhouettes: bool = False
    #: Voxel sizes and margins of that hull (`ConsistencyConfig`).
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)
    #: Camera names to use (empty: all).
    cameras: tuple[str, ...] = ()
    #: Working size (pixels): a camera's images whose larger side exceeds it are tracked resized to it (1080 x 1920 at
    #: 1280: 720 x 1280); None: as they are. Lower: faster, coarser. Notes: docs/history/settings.md.
    max_image_side: int | None = 1280
    #: Height of the studio floor along world +Z (metres): the floor hides what of the model is below
    #: it (`floor.py`); None: no floor.
    floor_height: float | None = None
    #: Detect lost frames and re-search them with wider hypotheses (`recovery.py`).
    recovery: bool = True
    #: When a frame counts as lost (`LossConfig`).
    loss: LossConfig = field(default_factory=LossConfig)
    #: The hypotheses and refinement of the re-search (`RecoveryConfig`).
    recovery_search: RecoveryConfig = field(default_factory=RecoveryConfig)
    #: Frames that still look lost after the forward pass, tracked backwards from the next well-tracked
    #: frame, keeping the better pose per frame (`second_pass.py`; with `recovery` on).
    second_pass: SecondPassConfig = field(default_factory=SecondPassConfig)

    def __post_init__(self) -> None:
        if self.fit_shape not in FIT_SHAPE_MODES:
            raise InputError(f"fit_shape must be one of {', '.join(FIT_SHAPE_MODES)}, got {self.fit_shape!r}")
        if self.refine_calibration not in REFINE_CALIBRATION_MODES:
            raise InputError(f"refine_calibration must be one of {', '.join(REFINE_CALIBRATION_MODES)}, "
                             f"got {self.refine_calibration!r}")
        if self.refine_frames < 1 or self.refine_step < 1:
            raise InputError(f"refine_frames and refine_step must be at least 1, got {self.refine_frames} and "
                             f"{self.refine_step}")
        if self.prediction not in ("previous", "constant_velocity"):
            raise InputError(f"prediction must be 'previous' or 'constant_velocity', got {self.prediction!r}")
        if not (self.use_flow or self.use_silhouettes):
            raise InputError("at least one cue (flow or silhouettes) must be used")
        if self.max_image_side is not None and self.max_image_side < 64:
            raise InputError(f"max_image_side must be at least 64 pixels (or None), got {self.max_image_side}")
        if self.render_vertices is not None and self.render_vertices < 100:
            raise InputError(f"render_vertices must be at least 100 (or 0/None for the full mesh), "
                             f"got {self.render_vertices}")


@dataclass(frozen=True, eq=False)
class TrackResult:
    """A finished run: its frames (the checkpoint's, with the second pass's poses where it ran) plus
    where the outputs went (the joints: OUT/motion.npz)."""

    out_dir: Path
    frames: Checkpoint
    seconds_total: float


def config_dict(config: TrackConfig) -> dict:
    return dataclasses.asdict(config)


def solver_for_take(take, config: TrackConfig) -> SolverConfig:
    """config.solver, with `keyed_border_offset_px` as the matches' offset where the silhouettes are keyed."""
    if config.keyed_border_offset_px is None or masks_are_silhouettes(take, config.cues):
        return config.solver
    sil = dataclasses.replace(config.solver.silhouette, border_offset_px=config.keyed_border_offset_px)
    return dataclasses.replace(config.solver, silhouette=sil)


#: The checkpoint is saved after every frame up to this many, then at most every CHECKPOINT_SECONDS (a
#: run killed loses at most that much work; a resumed one gives the same motion either way).
CHECKPOINT_EVERY_FRAME_UP_TO = 500
CHECKPOINT_SECONDS = 1.0

#: Frames of a run's start the synchronisation watch looks at (2 cameras or more).
SYNC_WATCH_FRAMES = 40


def _person_guides(scene: Scene, theta: np.ndarray) -> list:
    """Per camera, where the person model should find the subject posed at `theta` (`PersonGuide`)."""
    model, world_from_model, cameras = scene.model, scene.world_from_model, scene.cameras
    from skintrack.cues.person import KEYPOINT_NAMES, PersonGuide, roi_from_joints
    from skintrack.evaluate.capture import project_joints
    from skintrack.track.keypoint_start import KEYPOINT_BONES

    names = model.bone_names
    hip_bones = (KEYPOINT_BONES["left_hip"], KEYPOINT_BONES["right_hip"])
    if not all(n in names for n in (*hip_bones, "head")):
        return [None] * len(cameras)
    hips, head = (names.index(hip_bones[0]), names.index(hip_bones[1])), names.index("head")
    pairs = [(KEYPOINT_NAMES.index(k), names.index(b)) for k, b in KEYPOINT_BONES.items() if b in names]
    joints, _ = model.joints_and_jacobian(theta)
    joints_world = joints @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    guides = []
    for cam in cameras:
        uv = project_joints(joints_world, cam)
        roi = roi_from_joints(uv, hips, head)
        keypoints = np.full((33, 2), np.nan)
        for k, b in pairs:
            keypoints[k] = uv[b]
        guides.append(None if roi is None else PersonGuide(roi, keypoints))
    return guides


def _sync_watch(take, cameras, config: TrackConfig, start: int, first_todo: int, stop: int):
    """A `SyncWatch` over the run's first frames (2 cameras or more, a run long enough, not resumed), else
    None: on the person silhouettes' keypoints, or on keyed silhouettes' epipolar tangents."""
    if len(cameras) < 2 or first_todo != start or stop - start < SYNC_WATCH_FRAMES:
        return None
    from skintrack.take.sync import SyncWatch

    cues = "keypoints" if config.cues.silhouette.method == "person" else "silhouettes"
    return SyncWatch(take.path, [c.name for c in cameras], cameras, window=SYNC_WATCH_FRAMES, cues=cues)


def _previous_resolved(out_dir: Path) -> dict | None:
    """What the last run in `out_dir` was started with (its config.json, less `stop`), or None."""
    path = out_dir / "config.json"
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict):
        return None
    data.pop("stop", None)
    return data


def predict_start(ck: Checkpoint, mode: str, model) -> np.ndarray:
    """The start pose (D,) of the next frame. Velocities are taken between equivalent exp-map vectors
    (`BodyModel.nearest_equivalent`), and the result is canonical: a spin goes on through a half turn."""
    prev = ck.theta[-1]
    if mode == "constant_velocity" and len(ck) >= 2:
        before = model.nearest_equivalent(ck.theta[-2], prev)
        return model.clip(model.canonical(prev + (prev - before)))
    return prev


def track(
    take,
    model,
    out_dir: str | Path,
    world_from_model: np.ndarray,
    theta_init: np.ndarray | None = None,
    config: TrackConfig = TrackConfig(),
    start: int = 0,
    stop: int | None = None,
    identity: dict | None = None,
    progress: bool = True,
    on_frame: Callable[[int, float, float], None] | None = None,
    extractor=None,
    save_vertices: bool = False,
) -> TrackResult:
    """Track frames [start, stop) of `take` with `model`; resumable in `out_dir`.

    Args:
        take: an opened `Take`; model: a `BodyModel`.
        out_dir: output folder (created); holds checkpoint.npz while running.
        world_from_model: (4, 4) float64 placement of the model frame at frame `start`.
        theta_init: (D,) float64 pose at frame `start` (default the rest pose, zeros).
        identity: what else identifies the run (paths of take, model, spec, init) for the fingerprint.
        on_frame: called after each frame with (frame index, mean PDE, frames per second).
        extractor: a `CueExtractor` for the cameras of `config.cameras`, prepared
            (`extractor_for_take`); the caller closes it. None: prepared here, while the start is rendered.
        save_vertices: add the posed vertices (F, V, 3) to motion.npz (`export.motion.write_motion`).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stop = take.n_frames if stop is None else stop
    if not 0 <= start < stop <= take.n_frames:
        raise InputError(f"frame range {start}-{stop} is outside the take's 0-{take.n_frames}", take.path)
    scene = Scene.of_take(take, model, world_from_model, config.cameras, config.render_vertices, config.floor_height)
    theta0 = np.zeros(model.n_dofs) if theta_init is None else np.asarray(theta_init, dtype=np.float64)
    ck = _open_checkpoint(out_dir, scene, config, start, stop, theta0, identity)
    run = FrameStep(scene, config, solver_for_take(take, config),
                    config.loss.for_silhouettes(config.cues.silhouette.method), start, theta0)
    t_begin = time.perf_counter()
    if start + len(ck) < stop:
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=stop - start, initial=len(ck), unit="frame", desc="track", dynamic_ncols=True)
        try:
            ck = _track_frames(take, run, ck, stop, out_dir, extractor, bar, on_frame)
        finally:
            if bar is not None:
                bar.close()
    second = _second_pass(take, run, ck, extractor)  # not checkpointed: it depends on ck and the images only
    return _finish(take, scene, out_dir, ck if second is None else second.checkpoint, identity or {},
                   time.perf_counter() - t_begin, save_vertices, second)


def _second_pass(take, run: FrameStep, ck: Checkpoint, extractor) -> SecondPassResult | None:
    """The second pass over the frames `ck` still has looking lost (`second_pass.py`), or None where it is
    off or there is nothing to track back from. Uses the caller's extractor, else prepares one."""
    settings = run.config.second_pass
    if not settings.enabled or len(ck) < 2 or not run.config.recovery:
        return None
    lost = lost_flags(ck, run.loss)
    if not lost_stretches(ck.frame_indices, lost, settings.margin, settings.max_frames):
        return None
    own = extractor is None
    if own:
        extractor = extractor_for_take(take, run.config.cues, camera_indices=list(run.scene.camera_ids))
    try:
        with opencv_threads(1):
            return second_pass(take, run, ck, extractor, lost)
    finally:
        if own:
            extractor.close()


def _open_checkpoint(out_dir: Path, scene: Scene, config: TrackConfig, start: int, stop: int,
                     theta0: np.ndarray, identity: dict | None) -> Checkpoint:
    """The run's checkpoint: its finished frames when `out_dir` holds this run's (same fingerprint),
    else empty; another run's is refused, naming what changed. Writes OUT/config.json."""
    resolved = {
        "config": config_dict(config),
        "start": start,
        "world_from_model": np.asarray(scene.world_from_model).round(12).tolist(),
        "theta_init": theta0.round(12).tolist(),
        # The model's shape (a fit at the start may reshape it) and the code: a resumed run must go on
        # with the same model and the same version, or its frames would not be one run's.
        "bone_scales": scene.model.scales.round(12).tolist(),
        "skintrack_version": __version__,
        **(identity or {}),
    }
    # `stop` is not part of the fingerprint: a finished frame does not depend on it, so a run can be
    # extended by rerunning it with a later stop.
    fp = fingerprint(resolved)
    try:
        ck = load_checkpoint(out_dir, fp)
    except InputError as e:
        previous = _previous_resolved(out_dir)  # config.json: what the checkpoint's run was started with
        changed = sorted(k for k in set(resolved) | set(previous or {})
                         if previous is not None and previous.get(k) != json.loads(json.dumps(resolved.get(k))))
        if changed:
            raise InputError(f"{e.problem} (changed: {', '.join(changed)})", e.path) from None
        raise
    write_json_atomic(out_dir / "config.json", {"stop": stop, **resolved})
    if ck is None:
        return Checkpoint.empty(fp, scene.model.n_dofs, len(scene.cameras))
    if len(ck):
        log.info("resuming %s after frame %d (%d frames done)", out_dir, int(ck.frame_indices[-1]), len(ck))
        if len(ck) > stop - start:
            ck = ck.first(stop - start)
    return ck


class _LastFinished:
    """What the prefetch thread, a frame or two ahead, reads of the last finished frame: its pose
    (where the person model should look) and the subject's box (for the consistency check). Written
    by the solving thread only."""

    def __init__(self, scene: Scene, theta: np.ndarray, consistent: bool):
        self.scene, self.consistent = scene, consistent
        self.update(theta)

    def update(self, theta: np.ndarray) -> None:
        self.box = _box(self.scene, theta) if self.consistent else None
        self.theta = theta


def _cue_stream(take, run: FrameStep, extractor, first_todo: int, stop: int, last: _LastFinished, watch,
                resume_points, resume_people=None):
    """Yield (take frame, its `FrameCues`, {"decode": s, "cues": s}) from the frame before `first_todo`
    (whose image starts the flow) to `stop`; runs in the prefetch thread. `resume_points`,
    `resume_people`: a resumed run's KLT tracks and person segmenter states as the interrupted run had
    them after its last finished frame, or None."""
    scene, config = run.scene, run.config
    # The take's masks are read only where they are the silhouettes (the extractor's rule).
    frames = iter(take.frames(max(run.start, first_todo - 1), stop, masks=masks_are_silhouettes(take, config.cues)))
    while True:
        t_decode = time.perf_counter()
        tf = next(frames, None)
        if tf is None:
            return
        t_cues = time.perf_counter()
        cues = frame_cues(run, extractor, tf, last.theta)
        if tf.index == first_todo - 1 and resume_points is not None:
            extractor.restore_flow(resume_points)
        if tf.index == first_todo - 1 and resume_people is not None:
            extractor.restore_people(resume_people)
        if watch is not None:
            watch.add(cues)
        if config.consistent_silhouettes:
            cues = _consistent(cues, scene.cameras, last.box, config)
        yield tf, cues, {"decode": t_cues - t_decode, "cues": time.perf_counter() - t_cues}


def frame_cues(run: FrameStep, extractor, tf, theta_guide: np.ndarray) -> FrameCues:
    """`extractor`'s cues of take frame `tf` in the run's cameras; with person silhouettes the person
    model is guided by the pose theta_guide (D,) (the last finished one, `_person_guides`)."""
    scene = run.scene
    masks = None if tf.masks is None else [tf.masks[i] for i in scene.camera_ids]
    guides = _person_guides(scene, theta_guide) if run.config.cues.silhouette.method == "person" else None
    return extractor.process(tf.index, [tf.images[i] for i in scene.camera_ids], masks, guides)


def _track_frames(take, run: FrameStep, ck: Checkpoint, stop: int, out_dir: Path, extractor, bar,
                  on_frame) -> Checkpoint:
    """The per-frame loop: cues of frame t+1 prefetched while frame t is stepped, the checkpoint saved."""
    first_todo = run.start + len(ck)
    views_theta = ck.theta[-1] if len(ck) else run.theta0
    if extractor is None:
        # The backgrounds are sampled (`Take.sample_images`) in a thread while this one renders the pose
        # the run goes on from, loading the render kernels on the way (about 0.6 s).
        with in_background(extractor_for_take, take, run.config.cues, camera_indices=list(run.scene.camera_ids)) as job:
            views = run.scene.views(views_theta)
        cue_source = job.result()  # closed when the loop ends
    else:
        views = run.scene.views(views_theta)
        cue_source = nullcontext(extractor)  # the caller's
    last = _LastFinished(run.scene, views_theta, run.config.consistent_silhouettes)
    resume_points = ck.flow_points if len(ck) and run.config.cues.flow else None
    if len(ck) and run.config.cues.flow and resume_points is None:
        log.info("the checkpoint has no KLT tracks (an older run): flow restarts at frame %d", first_todo)
    person = run.config.cues.silhouette.method == "person"
    resume_people = ck.person_states if len(ck) and person else None
    if len(ck) and person and resume_people is None:
        log.info("the checkpoint has no person tracker states (an older run): the person model restarts at "
                 "frame %d", first_todo)
    # The cameras as calibrated: a refinement of the principal points (`run.refine_calibration`) may have
    # taken a camera's lag for a shift, which these still show.
    calibrated = getattr(take, "calibrated_cameras", take.cameras)
    watch = _sync_watch(take, [calibrated[i] for i in run.scene.camera_ids], run.config, run.start, first_todo, stop)
    # The extractor runs the cameras in threads: OpenCV's own would only add CPU time beside them.
    with cue_source as extractor, opencv_threads(1):
        t0 = last_save = time.perf_counter()
        for tf, cues, stages in one_ahead(_cue_stream(take, run, extractor, first_todo, stop, last, watch, resume_points,
                                                      resume_people)):
            if tf.index < first_todo:
                continue  # decoded only to start the flow from the last finished frame
            stages["wait"] = time.perf_counter() - t0
            record = step_frame(run, ck, tf.index, cues, views, views_theta, stages)
            views, views_theta = record.views, record.solution.theta
            points = [c.klt_points for c in cues.cameras]
            people = [c.person_state for c in cues.cameras]
            sol = record.solution
            ck = ck.appended(tf.index, sol.theta, record.pde, sol.iterations, sol.cost, sol.n_flow, sol.n_silhouette,
                             time.perf_counter() - t0, record.recovered,
                             flow_points=None if any(p is None for p in points) else points, stages=stages,
                             person_states=None if any(p is None for p in people) else np.stack(people),
                             missed=record.missed)
            last.update(sol.theta)
            # Every frame while the checkpoint is small; then at most once a second, as rewriting it
            # costs time in proportion to the frames done (25 ms at 12,600 frames).
            if (len(ck) <= CHECKPOINT_EVERY_FRAME_UP_TO or tf.index == stop - 1
                    or time.perf_counter() - last_save >= CHECKPOINT_SECONDS):
                ck.save(out_dir)
                last_save = time.perf_counter()
            _report(ck, record, bar, on_frame)
            t0 = time.perf_counter()
    return ck


def _report(ck: Checkpoint, record: FrameRecord, bar, on_frame) -> None:
    """The progress bar's step and the caller's `on_frame` after a finished frame."""
    pde = record.pde
    mean_pde = float(np.nanmean(pde)) if np.any(np.isfinite(pde)) else float("nan")
    if bar is not None:
        bar.set_postfix(fps=f"{1.0 / max(np.mean(ck.seconds[-10:]), 1e-9):.2f}", pde=f"{mean_pde:.1f}%")
        bar.update(1)
    if on_frame is not None:
        on_frame(record.index, mean_pde, 1.0 / max(float(ck.seconds[-1]), 1e-9))


@dataclass(frozen=True, eq=False)
class FrameStep:
    """What steps every frame of a run: the scene, the settings (the solver's for this take, the loss
    test's for its silhouettes), the first frame and its pose (D,) float64."""

    scene: Scene
    config: TrackConfig
    solver: SolverConfig
    loss: LossConfig
    start: int
    theta0: np.ndarray


@dataclass(frozen=True, eq=False)
class FrameRecord:
    """One stepped frame: its solution (the final, canonical pose), (C,) float64 PDE per camera, whether
    the recovery replaced the estimate, the views rendered at the pose (the next frame's flow) and (C,)
    float64 its missed parts per camera (percent, `views.missed_parts`)."""

    index: int
    solution: FrameSolution
    pde: np.ndarray
    recovered: bool
    views: tuple
    missed: np.ndarray


def step_frame(run: FrameStep, ck: Checkpoint, index: int, cues: FrameCues, views_prev: Sequence,
               views_theta: np.ndarray, stages: dict) -> FrameRecord:
    """Track frame `index` from the finished frames `ck`: flow, prediction, solve, PDE and, where the
    loss test fires, recovery. `views_prev`: the views rendered at `views_theta` (D,), the last finished
    pose (or the start); `stages`: seconds per stage, added to."""
    scene, config = run.scene, run.config
    stage = _stage_timer(stages)
    sol = _solve(run, ck, index, cues, views_prev, stage)
    # The same pose with its free rotations' angles at most pi, before it is rendered: the
    # next frame starts from it, and a resumed run renders the canonical pose it saved.
    sol = dataclasses.replace(sol, theta=scene.model.canonical(sol.theta))
    masks = [c.mask for c in cues.cameras]
    with stage("render"):
        # (the first frame may stay at theta_init)
        views = views_prev if np.array_equal(sol.theta, views_theta) else scene.views(sol.theta)
        pde = views_pde(views, masks)
        missed = missed_parts(views, masks, run.loss.missed_part_opening_px)
    recovered = False
    t_recovery = time.perf_counter()
    reason = None
    if config.recovery and index != run.start:
        reason = loss_reason(np.vstack([ck.pde, pde]), np.append(ck.n_silhouette.sum(1), sol.n_silhouette.sum()),
                             run.loss, missed)
    if reason is not None:
        rec = recover(scene, sol.theta, _borders(cues, config), masks, config.recovery_search, solver=run.solver,
                      theta_last=ck.theta[-1] if len(ck) else None)
        rec = dataclasses.replace(rec, theta=scene.model.canonical(rec.theta))
        views_rec = scene.views(rec.theta)
        pde_rec = views_pde(views_rec, masks)
        log.info("frame %d looked lost (%s); recovery (%s): PDE %.1f%% -> %.1f%%", index, reason,
                 rec.hypothesis, np.nanmean(pde), np.nanmean(pde_rec))
        if np.nanmean(pde_rec) < np.nanmean(pde):
            sol = dataclasses.replace(sol, theta=rec.theta)
            views, pde, recovered = views_rec, pde_rec, True
            missed = missed_parts(views, masks, run.loss.missed_part_opening_px)
    stages["recovery"] = time.perf_counter() - t_recovery
    return FrameRecord(index, sol, pde, recovered, tuple(views), missed)


def _borders(cues: FrameCues, config: TrackConfig) -> list:
    """The cameras' border maps, or None for each where silhouettes are not used."""
    return [c.border for c in cues.cameras] if config.use_silhouettes else [None] * len(cues.cameras)


def _solve(run: FrameStep, ck: Checkpoint, index: int, cues: FrameCues, views_prev: Sequence, stage) -> FrameSolution:
    """The frame's solution before recovery: the start pose as given (the first frame, no rounds), refined
    on silhouettes (the first frame), or flow and silhouettes from the predicted pose."""
    scene, config = run.scene, run.config
    args = (scene.model, scene.cameras, scene.world_from_model)
    n = len(scene.cameras)
    if index == run.start and config.first_frame_rounds == 0:
        return FrameSolution(theta=run.theta0.copy(), cost=0.0, iterations=0, rounds=0,
                             n_flow=np.zeros(n, np.int64), n_silhouette=np.zeros(n, np.int64))
    if index == run.start:
        first = dataclasses.replace(run.solver, outer_iterations=config.first_frame_rounds, prior_sigma_rotation=1.0)
        with stage("solve"):
            return solve_frame(*args, run.theta0, Correspondences.empty(), [c.border for c in cues.cameras], first,
                               theta_prior=run.theta0, mesh=scene.solve_mesh, floor=scene.floor)
    flow = Correspondences.empty()
    if config.use_flow:
        with stage("flow_match"):
            flow = flow_correspondences(views_prev, [_valid(c.flow) for c in cues.cameras], config.flow_match)
    theta_start = predict_start(ck, config.prediction, scene.model)
    with stage("solve"):
        return solve_frame(*args, theta_start, flow, _borders(cues, config), run.solver, theta_prior=theta_start,
                           mesh=scene.solve_mesh, floor=scene.floor)


def _stage_timer(stages: dict):
    """A context manager factory adding the seconds of its blocks to `stages[name]`."""

    @contextmanager
    def stage(name: str):
        t = time.perf_counter()
        try:
            yield
        finally:
            stages[name] = stages.get(name, 0.0) + time.perf_counter() - t

    return stage


def _box(scene: Scene, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)) world box of the model's bone heads at theta, widened by 0.15 m."""
    joints = scene.joints_world(theta)
    return joints.min(axis=0) - 0.15, joints.max(axis=0) + 0.15


def _consistent(cues: FrameCues, cameras, box, config: TrackConfig) -> FrameCues:
    """`cues` with multi-view consistent silhouettes (border maps rebuilt where a mask changed)."""
    masks = consistent_masks(cameras, [c.mask for c in cues.cameras], box, config.consistency)
    out = []
    for c, m in zip(cues.cameras, masks):
        if np.array_equal(m, c.mask):
            out.append(c)
        else:
            # Where the check cut the silhouette, the new outline is the hull's, not the subject's.
            removed = (np.asarray(c.mask) != 0) & (m == 0)
            border = BorderMap.from_mask(m, config.cues.normal_sigma_px, config.cues.lookup_margin_px,
                                         removed=removed)
            out.append(CameraCues(mask=m, border=border, flow=c.flow))
    return FrameCues(index=cues.index, cameras=tuple(out))


def _valid(flow):
    """(start, end) of the accepted tracks of a camera's `FlowTracks`, or None without flow."""
    return None if flow is None else flow.valid()


def stage_ms_mean(stage_seconds: np.ndarray) -> dict:
    """{stage: mean milliseconds a frame} over the frames that measured it (`checkpoint.STAGES`; None
    where none did), from (F, S) seconds."""
    out = {}
    for k, name in enumerate(STAGES):
        column = stage_seconds[:, k] if len(stage_seconds) else np.zeros(0)
        column = column[np.isfinite(column)]
        out[name] = round(1000.0 * float(column.mean()), 3) if column.size else None
    return out


def _finish(take, scene: Scene, out_dir: Path, ck: Checkpoint, identity: dict, seconds: float,
            save_vertices: bool = False, second: SecondPassResult | None = None) -> TrackResult:
    """Write motion.npz (`export.motion.write_motion`, with the posed vertices when `save_vertices`) and
    diagnostics.json from the finished frames (after the second pass, `second`, where it ran)."""
    from skintrack.export.motion import write_motion

    cameras = scene.cameras
    write_motion(out_dir, scene.model, ck.theta, scene.world_from_model, float(take.fps) if take.fps else 0.0, ck.pde,
                 [c.name for c in cameras], ck.frame_indices, str(identity.get("model", "")),
                 str(identity.get("spec", "") or ""), str(take.path), save_vertices)
    diagnostics = {
        "skintrack_version": __version__,
        "frames": len(ck),
        "seconds_tracking": float(np.sum(ck.seconds)),
        "fps_tracking": frames_per_second(ck.seconds),
        "pde_mean": float(np.nanmean(ck.pde)) if ck.pde.size else None,
        "frames_recovered": int(np.sum(ck.recovered)),
        "per_frame": [
            {
                "frame": int(ck.frame_indices[i]),
                "iterations": int(ck.iterations[i]),
                "cost": float(ck.cost[i]),
                "seconds": float(ck.seconds[i]),
                "pde": ck.pde[i].round(4).tolist(),
                "n_flow": ck.n_flow[i].tolist(),
                "n_silhouette": ck.n_silhouette[i].tolist(),
                "recovered": bool(ck.recovered[i]),
                # The largest region of each camera's observed silhouette the model leaves uncovered, percent.
                "missed": [None if not np.isfinite(v) else round(float(v), 3) for v in ck.missed[i]],
                "stages": {name: (None if not np.isfinite(ck.stage_seconds[i, k]) else round(float(ck.stage_seconds[i, k]), 6))
                           for k, name in enumerate(STAGES)},
            }
            for i in range(len(ck))
        ],
        # Milliseconds a frame per stage (`checkpoint.STAGES`), means over the frames that measured them:
        # decode and cues run in the prefetch thread beside the rest; wait is the solve's wait for them.
        "stage_ms_mean": stage_ms_mean(ck.stage_seconds),
        "camera_names": [c.name for c in cameras],
        # The frames the second pass tracked back over and those whose pose it gave (None: it did not run).
        "second_pass": None if second is None else second.summary(),
    }
    write_json_atomic(out_dir / "diagnostics.json", diagnostics)
    return TrackResult(out_dir, ck, seconds)
