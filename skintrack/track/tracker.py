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
from concurrent.futures import ThreadPoolExecutor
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
from skintrack.evaluate.silhouette import pde_from_counts
from skintrack.io_utils import save_npz_atomic, write_json_atomic
from skintrack.threads import lower_priority, opencv_threads
from skintrack.track.checkpoint import STAGES, Checkpoint, fingerprint, frames_per_second, load_checkpoint
from skintrack.track.correspondence import Correspondences
from skintrack.track.floor import FloorOccluder
from skintrack.track.matching import FlowMatchConfig, flow_correspondences
from skintrack.track.recovery import LossConfig, RecoveryConfig, detect_loss, recover
from skintrack.track.shape_fit import ShapeFitConfig
from skintrack.track.solver import FrameSolution, SolverConfig, solve_frame
from skintrack.track.views import ModelView, RenderMesh, render_views

log = logging.getLogger(__name__)

#: `TrackConfig.fit_shape` values.
FIT_SHAPE_MODES = ("auto", "on", "off")


@dataclass(frozen=True)
class TrackConfig:
    """Everything that determines a tracking run's result (saved as OUT/config.json)."""

    solver: SolverConfig = field(default_factory=SolverConfig)
    flow_match: FlowMatchConfig = field(default_factory=FlowMatchConfig)
    cues: CueConfig = field(default_factory=CueConfig)
    #: Use the flow and the silhouette cues (ablations switch one off).
    use_flow: bool = True
    use_silhouettes: bool = True
    #: Start pose of each frame: "previous" (theta(t-1), the paper) or "constant_velocity".
    prediction: str = "constant_velocity"
    #: Outer rounds for the first frame (silhouettes only, from the initial placement); 0 takes the
    #: start pose as it is. The default trusts init.json (it states the pose at frame 0): refining it
    #: against silhouettes that miss a part of the body (dark shoes keyed out on the sample cartwheel
    #: take) turned the exact placement by 30 degrees (35 mm MPJPE at frame 0, against 0.0 unrefined).
    #: Automatic placement refines on its own.
    first_frame_rounds: int = 0
    #: Border offset of the silhouette matches (`SilhouetteMatchConfig.border_offset_px`) where the
    #: silhouettes are keyed (chroma key or background plate) rather than the take's masks; None keeps
    #: the solver's. At the true pose of the benchmark walk's keyed frames 0, 40 and 80 the mean
    #: point-to-line residual is -0.05 to +0.07 px with 0 and -0.43 to -0.55 px with 0.5 (model inside
    #: its targets). Measured, PDE % / MPJPE mm, 0 against 0.5 (`skintrack bench --variants default`):
    #: walk 2.83 / 3.2 against 2.96 / 3.5, hop 2.99 / 3.6 against 3.27 / 4.2, forward jumps 2.48 / 2.4
    #: against 2.75 / 3.2, hand stand 3.52 / 4.4 against 5.77 / 16.8, ground motion 3.78 / 4.3 against
    #: 3.84 / 4.3, dance whirl 10.97 / 27.6 against 10.80 / 25.8, run 3.36 / 4.7 against 2.99 / 4.2;
    #: the 8 s walk 2.82 / 3.3 against 2.90 / 3.4, the 8 s hop 3.34 / 5.0 against 3.47 / 5.2. With exact
    #: masks 0 is biased the other way (+0.14 to +0.26 px on the built-in test take).
    keyed_border_offset_px: float | None = 0.0
    #: Fit the subject's shape (per-bone scales, `shape_fit.py`) and pose to the first frame's
    #: silhouettes before tracking, for a model that does not match its subject exactly; the first
    #: frame should show the subject in an open (A- or T-) pose. "on": always; "auto": where the
    #: model at the start pose disagrees with the first frame's silhouettes by more than
    #: `run.SHAPE_CHECK_PDE` and `run.SHAPE_CHECK_BAND_PX`; "off": never. The fitted shape is kept
    #: only where it lowers that frame's PDE by `run.SHAPE_FIT_GAIN` (`run.fit_subject_shape`).
    fit_shape: str = "auto"
    shape_fit: ShapeFitConfig = field(default_factory=ShapeFitConfig)
    #: Vertices of the decimated mesh the solver renders in its rounds for the silhouette
    #: correspondences (`skintrack.model.decimate`); None renders the model's own mesh. The PDE and
    #: the flow correspondences always use the model's own mesh at full resolution.
    render_vertices: int | None = 4000
    #: Restrict every camera's silhouette to the projection of the visual hull of all of them
    #: (`cues/consistency.py`): drops a region only one camera sees (a second person's shadow, a
    #: badly keyed patch). The hull is carved around the last finished frame's pose.
    consistent_silhouettes: bool = False
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)
    #: Camera names to use (empty: all).
    cameras: tuple[str, ...] = ()
    #: Working size: the images of a camera whose larger side exceeds this many pixels are tracked
    #: resized to it (cues, silhouettes and the solve; `open_take(max_image_side=...)`); None: as
    #: they are. 1280 leaves the benchmark's 1034 x 778 takes and the shared sample takes as they
    #: are and takes 1080 x 1920 footage at 720 x 1280.
    max_image_side: int | None = 1280
    #: Height of the studio floor along world +Z (metres): the floor hides what of the model is below
    #: it (`floor.py`); None: no floor.
    floor_height: float | None = None
    #: Detect lost frames and re-search them with wider hypotheses (`recovery.py`).
    recovery: bool = True
    loss: LossConfig = field(default_factory=LossConfig)
    recovery_search: RecoveryConfig = field(default_factory=RecoveryConfig)

    def __post_init__(self) -> None:
        if self.fit_shape not in FIT_SHAPE_MODES:
            raise InputError(f"fit_shape must be one of {', '.join(FIT_SHAPE_MODES)}, got {self.fit_shape!r}")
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
    """A finished run: the checkpoint's arrays plus where the outputs went."""

    out_dir: Path
    frames: Checkpoint
    bone_heads_world: np.ndarray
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


def _person_guides(model, theta: np.ndarray, world_from_model: np.ndarray, cameras) -> list:
    """Per camera, where the person model should find the subject posed at `theta` (`PersonGuide`)."""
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


def camera_indices(take, names: Sequence[str]) -> list[int]:
    """Indices into take.cameras of the cameras named (all of them when `names` is empty)."""
    have = take.camera_names
    if not names:
        return list(range(len(have)))
    missing = [c for c in names if c not in have]
    if missing:
        raise InputError(f"no camera named {', '.join(missing)} (the take has {', '.join(have)})", take.path)
    return [have.index(c) for c in names]


def predict_start(ck: Checkpoint, mode: str, model) -> np.ndarray:
    """The start pose (D,) of the next frame. Velocities are taken between equivalent exp-map vectors
    (`BodyModel.nearest_equivalent`), and the result is canonical: a spin goes on through a half turn."""
    prev = ck.theta[-1]
    if mode == "constant_velocity" and len(ck) >= 2:
        before = model.nearest_equivalent(ck.theta[-2], prev)
        return model.clip(model.canonical(prev + (prev - before)))
    return prev


def silhouette_counts(views: Sequence[ModelView], masks: Sequence[np.ndarray]) -> np.ndarray:
    """(C, 2) int64 per view: pixels where its model silhouette and the observed mask (H, W) at the
    view's resolution disagree, and the mask's pixels (`ModelView.disagreement`)."""
    return np.array([v.disagreement(m != 0) for v, m in zip(views, masks)], dtype=np.int64).reshape(-1, 2)


def silhouette_pde(views: Sequence[ModelView], masks: Sequence[np.ndarray]) -> np.ndarray:
    """(C,) float64 PDE (percent, `evaluate.silhouette.pde`) of each view's model silhouette against its
    observed mask (H, W) at the view's resolution (compared inside the view's raster window only)."""
    counts = silhouette_counts(views, masks)
    return np.asarray(pde_from_counts(counts[:, 0], counts[:, 1]), dtype=np.float64)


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
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stop = take.n_frames if stop is None else stop
    if not 0 <= start < stop <= take.n_frames:
        raise InputError(f"frame range {start}-{stop} is outside the take's 0-{take.n_frames}", take.path)
    cam_idx = camera_indices(take, config.cameras)
    cameras = [take.cameras[i] for i in cam_idx]
    theta0 = np.zeros(model.n_dofs) if theta_init is None else np.asarray(theta_init, dtype=np.float64)
    resolved = {
        "config": config_dict(config),
        "start": start,
        "world_from_model": np.asarray(world_from_model).round(12).tolist(),
        "theta_init": theta0.round(12).tolist(),
        # The model's shape (a fit at the start may reshape it) and the code: a resumed run must go on
        # with the same model and the same version, or its frames would not be one run's.
        "bone_scales": model.scales.round(12).tolist(),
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
        ck = Checkpoint.empty(fp, model.n_dofs, len(cameras))
    elif len(ck):
        log.info("resuming %s after frame %d (%d frames done)", out_dir, int(ck.frame_indices[-1]), len(ck))
        if len(ck) > stop - start:
            ck = ck.first(stop - start)
    first_todo = start + len(ck)

    full_mesh = RenderMesh.of_model(model)
    solve_mesh = full_mesh if config.render_vertices is None else RenderMesh.of_model(model, config.render_vertices)
    solver_cfg = solver_for_take(take, config)
    loss_cfg = config.loss.for_silhouettes(config.cues.silhouette.method)
    t_begin = time.perf_counter()
    bar = None
    if progress and first_todo < stop:
        from tqdm import tqdm

        bar = tqdm(total=stop - start, initial=len(ck), unit="frame", desc="track", dynamic_ncols=True)

    floor = None if config.floor_height is None else FloorOccluder(cameras, config.floor_height)

    def views_at(theta, scale=1.0):
        # Scored (PDE) and used to attach the next frame's flow: no contour needed.
        return render_views(model, theta, world_from_model, cameras, scale=scale, mesh=full_mesh, floor=floor,
                            with_contour=False)

    if first_todo < stop:
        decode_from = max(start, first_todo - 1)
        # The backgrounds are sampled (`Take.sample_images`) in a thread while this one renders the pose
        # the run goes on from, loading the render kernels on the way (about 0.6 s).
        views_theta = ck.theta[-1] if len(ck) else theta0
        if extractor is None:
            with in_background(extractor_for_take, take, config.cues, camera_indices=cam_idx) as preparing:
                views_prev = views_at(views_theta)
            cue_source = preparing.result()  # closed when the loop ends
        else:
            views_prev = views_at(views_theta)
            cue_source = nullcontext(extractor)  # the caller's
        # The extractor runs the cameras in threads: OpenCV's own would only add CPU time beside them.
        with cue_source as extractor, opencv_threads(1):

            # The take's masks are read only where they are the silhouettes (the extractor's rule).
            use_masks = masks_are_silhouettes(take, config.cues)

            # The subject's box for the consistency check: the last finished pose (read by the
            # prefetch thread, which runs up to two frames ahead of it).
            last_box = [None if not len(ck) else _box(model, ck.theta[-1], world_from_model)]

            watch = _sync_watch(take, cameras, config, start, first_todo, stop)
            # With person silhouettes, where each camera should find the subject: the last finished pose
            # (the prefetch runs a frame or two ahead of the solve; extrapolating to the frame at constant
            # velocity gave the same on bench_distractor.py: 13.5 / 16.0 mm against 13.8 / 12.1).
            last_theta = [ck.theta[-1] if len(ck) else theta0]
            guided = config.cues.silhouette.method == "person"
            # A resumed run's KLT tracks as the interrupted run had them after its last finished frame
            # (the frame before the first to do is decoded again for its image).
            resume_points = ck.flow_points if len(ck) and config.cues.flow else None
            if len(ck) and config.cues.flow and resume_points is None:
                log.info("the checkpoint has no KLT tracks (an older run): flow restarts at frame %d", first_todo)

            def cue_stream():
                frames = iter(take.frames(decode_from, stop, masks=use_masks))
                while True:
                    t_decode = time.perf_counter()
                    tf = next(frames, None)
                    if tf is None:
                        return
                    t_cues = time.perf_counter()
                    masks = None if tf.masks is None else [tf.masks[i] for i in cam_idx]
                    guides = _person_guides(model, last_theta[0], world_from_model, cameras) if guided else None
                    cues = extractor.process(tf.index, [tf.images[i] for i in cam_idx], masks, guides)
                    if tf.index == first_todo - 1 and resume_points is not None:
                        extractor.restore_flow(resume_points)
                    if watch is not None:
                        watch.add(cues)
                    if config.consistent_silhouettes:
                        box = last_box[0] if last_box[0] is not None else _box(model, theta0, world_from_model)
                        cues = _consistent(cues, cameras, box, config)
                    now = time.perf_counter()
                    yield tf, cues, {"decode": t_cues - t_decode, "cues": now - t_cues}

            t0 = time.perf_counter()
            last_save = t0
            for tf, cues, stages in _one_ahead(cue_stream()):
                if tf.index < first_todo:
                    continue  # decoded only to start the flow from the last finished frame
                stages["wait"] = time.perf_counter() - t0
                stage = _stage_timer(stages)
                borders = [c.border for c in cues.cameras] if config.use_silhouettes else [None] * len(cameras)
                if tf.index == start and config.first_frame_rounds == 0:
                    sol = FrameSolution(theta=theta0.copy(), cost=0.0, iterations=0, rounds=0,
                                        n_flow=np.zeros(len(cameras), np.int64),
                                        n_silhouette=np.zeros(len(cameras), np.int64))
                elif tf.index == start:
                    first = dataclasses.replace(
                        solver_cfg, outer_iterations=config.first_frame_rounds, prior_sigma_rotation=1.0,
                    )
                    with stage("solve"):
                        sol = solve_frame(model, cameras, world_from_model, theta0, Correspondences.empty(),
                                          [c.border for c in cues.cameras], first, theta_prior=theta0,
                                          mesh=solve_mesh, floor=floor)
                else:
                    flow = Correspondences.empty()
                    if config.use_flow:
                        with stage("flow_match"):
                            flow = flow_correspondences(views_prev, [_valid(c.flow) for c in cues.cameras],
                                                        config.flow_match)
                    theta_start = predict_start(ck, config.prediction, model)
                    with stage("solve"):
                        sol = solve_frame(model, cameras, world_from_model, theta_start, flow, borders, solver_cfg,
                                          theta_prior=theta_start, mesh=solve_mesh, floor=floor)
                # The same pose with its free rotations' angles at most pi, before it is rendered: the
                # next frame starts from it, and a resumed run renders the canonical pose it saved.
                sol = dataclasses.replace(sol, theta=model.canonical(sol.theta))
                with stage("render"):
                    if not np.array_equal(sol.theta, views_theta):  # (the first frame may stay at theta_init)
                        views_prev = views_at(sol.theta)
                    views_theta = sol.theta
                    masks_t = [c.mask for c in cues.cameras]
                    frame_pde = silhouette_pde(views_prev, masks_t)
                recovered = False
                t_recovery = time.perf_counter()
                if config.recovery and tf.index != start and detect_loss(
                    np.vstack([ck.pde, frame_pde]), np.append(ck.n_silhouette.sum(1), sol.n_silhouette.sum()),
                    loss_cfg,
                ):
                    rec = recover(model, cameras, world_from_model, sol.theta, borders, masks_t,
                                  config.recovery_search, mesh=solve_mesh, solver=solver_cfg,
                                  theta_last=ck.theta[-1] if len(ck) else None, floor=floor)
                    rec = dataclasses.replace(rec, theta=model.canonical(rec.theta))
                    views_rec = views_at(rec.theta)
                    pde_rec = silhouette_pde(views_rec, masks_t)
                    log.info("frame %d looked lost (PDE %.1f%%); recovery (%s): PDE %.1f%%", tf.index,
                             np.nanmean(frame_pde), rec.hypothesis, np.nanmean(pde_rec))
                    if np.nanmean(pde_rec) < np.nanmean(frame_pde):
                        sol = dataclasses.replace(sol, theta=rec.theta)
                        views_prev, views_theta, frame_pde, recovered = views_rec, rec.theta, pde_rec, True
                stages["recovery"] = time.perf_counter() - t_recovery
                seconds = time.perf_counter() - t0
                points = [c.klt_points for c in cues.cameras]
                ck = ck.appended(tf.index, sol.theta, frame_pde, sol.iterations, sol.cost, sol.n_flow,
                                 sol.n_silhouette, seconds, recovered,
                                 flow_points=None if any(p is None for p in points) else points, stages=stages)
                if config.consistent_silhouettes:
                    last_box[0] = _box(model, sol.theta, world_from_model)
                last_theta[0] = sol.theta
                # Every frame while the checkpoint is small; then at most once a second, as rewriting it
                # costs time in proportion to the frames done (25 ms at 12,600 frames).
                if (len(ck) <= CHECKPOINT_EVERY_FRAME_UP_TO or tf.index == stop - 1
                        or time.perf_counter() - last_save >= CHECKPOINT_SECONDS):
                    ck.save(out_dir)
                    last_save = time.perf_counter()
                mean_pde = float(np.nanmean(frame_pde)) if np.any(np.isfinite(frame_pde)) else float("nan")
                if bar is not None:
                    done_recent = ck.seconds[-10:]
                    bar.set_postfix(fps=f"{1.0 / max(np.mean(done_recent), 1e-9):.2f}", pde=f"{mean_pde:.1f}%")
                    bar.update(1)
                if on_frame is not None:
                    on_frame(tf.index, mean_pde, 1.0 / max(seconds, 1e-9))
                t0 = time.perf_counter()
    if bar is not None:
        bar.close()
    return _finish(take, model, out_dir, world_from_model, ck, cameras, identity or {}, time.perf_counter() - t_begin)


_END = object()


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


@contextmanager
def in_background(function: Callable, *args, **kwargs):
    """Run `function(*args, **kwargs)` in a thread while the body of the `with` runs; yields its
    Future, done when the block ends. If the body fails, a result with a close() is closed."""
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="background", initializer=lower_priority)
    job = pool.submit(function, *args, **kwargs)
    try:
        yield job
    except BaseException:
        pool.shutdown(wait=True)
        if job.exception() is None and hasattr(job.result(), "close"):
            job.result().close()
        raise
    pool.shutdown(wait=True)


def _one_ahead(iterator):
    """Yield the items of `iterator`, computing the next one in a background thread meanwhile.

    The tracker solves frame t while frame t+1 is decoded and its cues extracted (OpenCV and PyAV
    release the GIL), so the two share the cores instead of taking turns.
    """
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="prefetch", initializer=lower_priority) as pool:
        pending = pool.submit(next, iterator, _END)
        while True:
            item = pending.result()
            if item is _END:
                return
            pending = pool.submit(next, iterator, _END)
            yield item


def _box(model, theta: np.ndarray, world_from_model: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)) world box of the model's bone heads at theta."""
    heads = model.bone_transforms(theta)[0][:, :3, 3]
    joints = heads @ world_from_model[:3, :3].T + world_from_model[:3, 3]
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


def _finish(take, model, out_dir: Path, world_from_model, ck: Checkpoint, cameras, identity: dict,
            seconds: float) -> TrackResult:
    """Write motion.npz and diagnostics.json from the finished frames."""
    # The joints alone: skinning every frame's mesh here held F x V vertices at once.
    joints_model = model.joints(ck.theta) if len(ck) else np.zeros((0, model.n_bones, 3))
    R, t = world_from_model[:3, :3], world_from_model[:3, 3]
    heads_world = joints_model @ R.T + t
    fps = float(take.fps) if take.fps else 0.0
    save_npz_atomic(
        out_dir / "motion.npz",
        bone_names=np.array(model.bone_names),
        bone_heads_world=heads_world,
        theta=ck.theta,
        dof_names=np.array(model.dof_names),
        fps=np.array(fps),
        pde=ck.pde,
        world_from_model=np.asarray(world_from_model, dtype=np.float64),
        model=np.array(str(identity.get("model", ""))),
        spec=np.array(str(identity.get("spec", "") or "")),
        take=np.array(str(take.path)),
        camera_names=np.array([c.name for c in cameras]),
        frame_indices=ck.frame_indices,
        bone_scales=model.scales,
    )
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
                "stages": {name: (None if not np.isfinite(ck.stage_seconds[i, k]) else round(float(ck.stage_seconds[i, k]), 6))
                           for k, name in enumerate(STAGES)},
            }
            for i in range(len(ck))
        ],
        # Milliseconds a frame per stage (`checkpoint.STAGES`), means over the frames that measured them:
        # decode and cues run in the prefetch thread beside the rest; wait is the solve's wait for them.
        "stage_ms_mean": stage_ms_mean(ck.stage_seconds),
        "camera_names": [c.name for c in cameras],
    }
    write_json_atomic(out_dir / "diagnostics.json", diagnostics)
    return TrackResult(out_dir, ck, heads_world, seconds)
