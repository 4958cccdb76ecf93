"""`run_track`: open a take and a model, resolve the start placement, track, write the outputs.

The start of a run is either init.json (the subject in the model's rest pose, placed by
`world_from_model`; see docs/take_format.md) or a pose file: an .npz with `theta` (D,) float64 in the
model's DoF order (or (F, D) with `frame`, as motion.npz) and `world_from_model` (4, 4).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.cues.from_take import extractor_for_take, resolve_sampled
from skintrack.errors import InputError, require_file
from skintrack.evaluate.silhouette import pde_from_counts
from skintrack.io_utils import write_json_atomic
from skintrack.kernels import compile_ahead
from skintrack.take.init import read_init
from skintrack.threads import in_background, opencv_threads
from skintrack.track.scene import Scene, camera_indices
from skintrack.track.shape_fit import ShapeCheckConfig
from skintrack.track.tracker import TrackConfig, TrackResult, solver_for_take, track
from skintrack.track.views import RenderMesh, views_counts, views_pde

log = logging.getLogger(__name__)

@dataclass(frozen=True, eq=False)
class StartPose:
    """Where tracking starts: world_from_model (4, 4) float64 and theta (D,) float64."""

    world_from_model: np.ndarray
    theta: np.ndarray
    source: str


def read_start(path: str | Path | None, take, model, frame: int = 0, cue_config=None, solver=None,
               detections=None) -> StartPose:
    """The start pose from `path` (init.json, a pose .npz, or "auto"), else the take's own init.json.

    "auto" (or no path and no init.json) finds the subject in `frame`: with person silhouettes, the
    model is fitted to the body keypoints triangulated from every camera (any pose,
    `skintrack.track.keypoint_start`); otherwise the rest-pose model is placed in the silhouettes
    (`skintrack.track.autoinit`). `cue_config` gives the silhouettes the run uses, `solver` its solver
    settings (`SolverConfig`; the placement refines with them, with its own rounds). `detections`: the
    body keypoints already found in `frame` (`refine_calibration`), which the keypoint start then uses.
    """
    if (path is None and take.init is None) or (path is not None and str(path) == "auto"):
        if path is None:
            log.info("%s has no init.json: placing the subject from frame %d", take.path, frame)
        method = cue_config.silhouette.method if cue_config is not None else "auto"
        if method == "person":
            from skintrack.track.keypoint_start import keypoint_start_of_take

            ks = keypoint_start_of_take(take, model, frame=frame, cue_config=cue_config, detections=detections)
            return StartPose(ks.world_from_model, ks.theta, "auto")
        from skintrack.track.autoinit import auto_initialise_take

        ai = auto_initialise_take(take, model, frame=frame, cue_config=cue_config, solver=solver)
        log.info("automatic placement: PDE %.1f%% after %d candidates", ai.mean_pde, len(ai.candidates))
        return StartPose(ai.world_from_model, ai.theta, "auto")
    if path is None:
        return StartPose(np.asarray(take.init.world_from_model, dtype=np.float64), np.zeros(model.n_dofs),
                         str(Path(take.path) / "init.json"))
    p = require_file(path, "init file")
    if p.suffix.lower() == ".json":
        placement = read_init(p)
        return StartPose(placement.world_from_model, np.zeros(model.n_dofs), str(p))
    if p.suffix.lower() != ".npz":
        raise InputError("init file must be init.json or a pose .npz", p)
    from skintrack.documents import open_npz

    try:
        with open_npz(p, "pose file") as z:
            theta = np.asarray(z["theta"], dtype=np.float64)
            wfm = np.asarray(z["world_from_model"], dtype=np.float64)
            names = tuple(str(n) for n in z["dof_names"]) if "dof_names" in z.files else None
    except KeyError as e:
        raise InputError(f"pose file lacks {e}", p) from None
    except InputError:
        raise
    except (OSError, ValueError) as e:
        raise InputError(f"unreadable pose file ({e})", p) from None
    if theta.ndim == 2:
        if not 0 <= frame < theta.shape[0]:
            raise InputError(f"pose file has {theta.shape[0]} frames, no frame {frame}", p)
        theta = theta[frame]
    if names is not None and names != model.dof_names:
        raise InputError("pose file's dof_names differ from the model's", p)
    if theta.shape != (model.n_dofs,) or wfm.shape != (4, 4) or not np.all(np.isfinite(theta)):
        raise InputError(f"pose file needs theta ({model.n_dofs},) and world_from_model (4, 4)", p)
    return StartPose(wfm, model.clip(theta), str(p))


#: Rounds of those two fits, every one run (a comparison: on the shared real take 25.3 % against 21.5 % after 10
#: rounds).
REFINE_JUDGE_ROUNDS = 5


def refinement_keypoints(take, config: TrackConfig, start: int):
    """What `refine_calibration` works from: (frames, keypoints (F, C, 33, 2), visibility (F, C, 33), frame
    `start`'s C `PersonView`s) of the tracked cameras, or None where it does not look
    (`config.refine_calibration` "off", "auto" without person silhouettes, fewer than 2 cameras). The
    person model's work: it runs in a thread while the model is read."""
    mode = config.refine_calibration
    ids = camera_indices(take, config.cameras)
    if mode == "off" or (mode == "auto" and config.cues.silhouette.method != "person") or len(ids) < 2:
        return None
    from skintrack.cues.person import detect_keypoints

    stop = min(take.n_frames, start + config.refine_frames * config.refine_step)
    keypoints, visibility, first = detect_keypoints(take, ids, start, stop, config.cues.silhouette.person,
                                                    first_views=True, step=config.refine_step)
    return range(start, stop, config.refine_step), keypoints, visibility, first


def refine_calibration(take, model, init_path, config: TrackConfig, start: int, out_dir: Path, found=None):
    """(take, start_pose): the take with its tracked cameras' principal points refined
    (`skintrack.camera.refine`), and the start pose found with it, or (take, None) where nothing was looked
    at (`config.refine_calibration` "off", or "auto" without person silhouettes) and the caller finds the
    start pose.

    The offsets come from the body keypoints of frames [start, start + config.refine_frames). A detector's
    keypoints lean a little differently in every view (2-4 px on renders whose calibration is exact), so
    the silhouettes judge: the start pose is found and the pose alone fitted to frame `start`'s silhouettes
    (`fit_shape` without the scales) with the cameras as calibrated and as refined, and the refinement
    is kept only where its mean PDE is at most `RefineConfig.pde_gain` times the other's. Writes
    OUT/camera_offsets.json whenever it looks (applied or not), and removes a stale one where it does not.
    `found`: `refinement_keypoints`'s result if already computed.
    """
    from skintrack.camera.refine import OFFSETS_FILE, RefineConfig, refine_principal_points, write_offsets

    path = out_dir / OFFSETS_FILE
    if found is None:
        found = refinement_keypoints(take, config, start)
    if found is None:
        path.unlink(missing_ok=True)
        return take, None
    import time

    t0 = time.perf_counter()
    frames, keypoints, confidence, first = found
    ids = camera_indices(take, config.cameras)
    cameras = [take.cameras[i] for i in ids]
    refinement = refine_principal_points(cameras, keypoints, confidence)
    detections = [None] * len(take.cameras)
    for k, i in enumerate(ids):
        detections[i] = (keypoints[0, k], confidence[0, k])
    detections = tuple(detections)
    sources = take.source_sizes
    scales = [take.cameras[i].width / sources[i][0] for i in ids]
    moved = ", ".join(f"{c.name} ({o[0] / s:+.1f}, {o[1] / s:+.1f})" for c, o, s in zip(cameras, refinement.found_px, scales))
    log.info("calibration: principal points moved by %s px bring the keypoints of frames %s from %.1f to "
             "%.1f px (median, working size)%s", moved, ", ".join(map(str, frames)), refinement.median_before_px,
             refinement.median_after_px, "" if refinement.applied else ": not enough better, kept as calibrated")
    chosen, start_pose, check = take, None, None
    if refinement.applied:
        shifted = take.shifted({c.name: (o[0] / s, o[1] / s)
                                for c, o, s in zip(cameras, refinement.offsets_px, scales)})
        masks = [v.mask for v in first] if config.cues.silhouette.method == "person" else None
        (calibrated_pose, calibrated_pde), (refined_pose, refined_pde) = _silhouettes_judge(
            take, shifted, model, init_path, config, start, ids, masks, detections)
        kept = refined_pde <= RefineConfig().pde_gain * calibrated_pde
        check = {"pde_as_calibrated": round(calibrated_pde, 3), "pde_refined": round(refined_pde, 3), "kept": kept}
        log.info("calibration refinement %s: frame %d's mean PDE with the pose fitted alone %.2f%% as calibrated, "
                 "%.2f%% refined", "kept" if kept else "dropped (the silhouettes disagree)", start, calibrated_pde,
                 refined_pde)
        if kept:
            chosen, start_pose = shifted, refined_pose
        else:
            start_pose = calibrated_pose
            refinement = dataclasses.replace(refinement, offsets_px=np.zeros_like(refinement.offsets_px),
                                             applied=False)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_offsets(path, [c.name for c in cameras], scales, refinement, frames, check)
    log.info("calibration refinement took %.1f s", time.perf_counter() - t0)
    if start_pose is None:
        start_pose = read_start(init_path, chosen, model, frame=start, cue_config=config.cues,
                                solver=config.solver, detections=detections)
    return chosen, start_pose


def _silhouettes_judge(take, shifted, model, init_path, config: TrackConfig, frame: int, ids, masks, detections):
    """((start pose, mean PDE) as calibrated, the same as refined): the PDE of the pose fitted alone to frame
    `frame`'s silhouettes from the start pose each camera set gives (the two fits in threads)."""
    from skintrack.cues.border import BorderMap
    from skintrack.track.floor import FloorOccluder
    from skintrack.track.shape_fit import fit_shape

    if masks is None:
        from skintrack.cues.from_take import cues_at_frame

        _, cues = cues_at_frame(take, frame, dataclasses.replace(config.cues, flow=False), camera_indices=ids)
        masks = [c.mask for c in cues.cameras]
    borders = [BorderMap.from_mask(m) for m in masks]
    solver = solver_for_take(take, config)
    # The meshes once (they do not depend on the cameras), a scene per camera set from them.
    base = Scene.of_cameras(model, [take.cameras[i] for i in ids], np.eye(4), config.render_vertices,
                            config.floor_height)
    import skintrack.track.keypoint_start  # noqa: F401  imported before the threads

    def judged(t):
        pose = read_start(init_path, t, model, frame=frame, cue_config=config.cues, solver=config.solver,
                          detections=detections)
        cameras = tuple(t.cameras[i] for i in ids)
        floor = None if config.floor_height is None else FloorOccluder(cameras, config.floor_height)
        scene = dataclasses.replace(base, cameras=cameras, world_from_model=pose.world_from_model, floor=floor)
        fit = fit_shape(model, scene.cameras, pose.world_from_model, pose.theta, borders,
                        dataclasses.replace(config.shape_fit, rounds=REFINE_JUDGE_ROUNDS, patience=0), solver,
                        mesh=scene.solve_mesh, floor=scene.floor, fit_scales=False)
        return pose, float(np.nanmean(views_pde(scene.views(fit.theta), masks)))

    with in_background(judged, take) as calibrated:
        refined = judged(shifted)
    return calibrated.result(), refined


def run_track(
    take_path: str | Path,
    model_path: str | Path,
    out_dir: str | Path,
    spec_path: str | Path | None = None,
    init_path: str | Path | None = None,
    config: TrackConfig = TrackConfig(),
    start: int = 0,
    stop: int | None = None,
    save_vertices: bool = False,
    exports: tuple[str, ...] = ("bvh", "csv"),
    progress: bool = True,
    truncate: bool = False,
) -> TrackResult:
    """Track a take end to end and write OUT/motion.npz, diagnostics.json, config.json and exports."""
    from skintrack.io_utils import prepare_output_dir
    from skintrack.model.load import load_model, resolve_spec_path
    from skintrack.take.take import open_take

    prepare_output_dir(out_dir)

    take = open_take(take_path, truncate=truncate, max_image_side=config.max_image_side)
    if not take.fps:
        raise InputError('the take has no frame rate (image sequences): add "fps" to its take.json', take.path)
    cameras = camera_indices(take, config.cameras)
    resolved = resolve_sampled(take, config.cues, cameras)
    config = dataclasses.replace(config, cues=resolved.config)
    # The cue extractor's backgrounds (keyed from the sample frames the choice of silhouettes decoded, or
    # decoded now, outside the GIL) are prepared from here on, beside the model's loading and the start;
    # the shape check and the tracking wait for them.
    with in_background(extractor_for_take, take, config.cues, camera_indices=cameras,
                       samples=resolved.samples) as preparing:
        del resolved  # the samples: the extractor's job holds them while it needs them
        # The calibration refinement's keypoints (the person model, outside the GIL) while the model is read.
        with in_background(refinement_keypoints, take, config, start) as detecting:
            model = load_model(model_path, spec_path)
            # Once the inputs have been read (bad ones end the run before anything starts); nothing to do
            # once numba has cached the kernels.
            compiling = compile_ahead()
            RenderMesh.of_model(model, config.render_vertices)  # the solver's mesh decimated (or read) meanwhile
            compiling.wait()
        take, start_pose = refine_calibration(take, model, init_path, config, start, Path(out_dir),
                                              detecting.result())
        if start_pose is None:
            start_pose = read_start(init_path, take, model, frame=start, cue_config=config.cues, solver=config.solver)
        identity = {
            "take": str(Path(take_path).resolve()),
            "model": str(model_path) if str(model_path) == "builtin" else str(Path(model_path).resolve()),
            "spec": "" if spec_path is None else str(resolve_spec_path(spec_path).resolve()),
            "init": start_pose.source,
        }
        out = Path(out_dir)
        extractor = preparing.result()
        try:
            if config.fit_shape != "off":
                with opencv_threads(1):  # as in the tracker: the extractor runs the cameras in threads
                    checked = check_subject_shape(take, model, start_pose, config, start, out, extractor)
                    model, start_pose = checked.model, checked.start_pose
            tracked = len(take.cameras) if not config.cameras else len(config.cameras)
            log.info("tracking %s (%d of its %d cameras, %d frames) with %s (%d DoF)", take.path, tracked,
                     len(take.cameras), take.n_frames, model_path, model.n_dofs)
            result = track(take, model, out_dir, start_pose.world_from_model, start_pose.theta, config, start,
                           stop, identity=identity, progress=progress, extractor=extractor,
                           save_vertices=save_vertices)
        finally:
            extractor.close()
    hint = shape_hint(result.frames.pde, config)
    if hint is not None:
        log.warning("%s", hint)
    if exports:
        from skintrack.export import export_all

        export_all(out, exports, model=model)
    log.info("wrote %s", out / "motion.npz")
    return result


def shape_hint(pde: np.ndarray, config: TrackConfig) -> str | None:
    """The warning for a run whose PDE says the model may not be its subject's, or None.

    Only a run with the shape check off (`TrackConfig.fit_shape` "off") is warned: otherwise the first
    frame was checked, and where the model then disagreed the fit was tried.

    Args:
        pde: (F, C) float64 per-frame, per-camera PDE (percent), NaN where a silhouette is empty.
    """
    pde = np.asarray(pde, dtype=np.float64)
    if config.fit_shape != "off" or not np.any(np.isfinite(pde)):
        return None
    mean = float(np.nanmean(pde))
    if mean <= config.shape_check.hint_pde:
        return None
    return (f"mean PDE {mean:.1f}% is high: the model may not have the subject's shape (try --fit-shape auto, "
            "with the subject in an open pose at the first frame)")


def shape_fit_accepted(before, pose_only, fitted, floor: float = 0.0, gain: float = ShapeCheckConfig().fit_gain) -> bool:
    """Whether a fitted shape is kept: its PDE above `floor` at most `gain` x the model's as loaded.

    Args:
        before, pose_only, fitted: (C,) per-camera PDE (percent) of the fitted frame at the start pose,
            after the fit of the pose alone, and with the fitted shape; NaN where a silhouette is empty.
        floor: the PDE (percent) that even the exact model would keep against these silhouettes
            (`outline_floor_pde`; 0 for keyed ones): the gain is measured above it.
    """
    reference = min(float(np.nanmean(before)), float(np.nanmean(pose_only))) - floor
    return bool(np.nanmean(fitted) - floor <= gain * reference)


def outline_floor_pde(masks, border_points, outline_px: float) -> float:
    """Mean over cameras of the PDE (percent) that an outline uncertain by `outline_px` pixels leaves:
    100 * outline_px * border pixels / silhouette pixels.

    Args:
        masks: C (H, W) observed silhouettes; border_points: (C,) their border pixel counts.
    """
    floors = [100.0 * outline_px * n / max(int(np.count_nonzero(m)), 1) for m, n in zip(masks, border_points)]
    return float(np.mean(floors)) if floors else 0.0


@dataclass(frozen=True, eq=False)
class CheckedStart:
    """The start after the shape step: the model (reshaped where a fitted shape was kept) and the start pose."""

    model: object
    start_pose: StartPose


def check_subject_shape(take, model, start_pose: StartPose, config: TrackConfig, frame: int,
                        out_dir: Path, extractor) -> CheckedStart:
    """The shape step before tracking (`TrackConfig.fit_shape` "auto" or "on") at frame `frame`.

    With `extractor` (a `CueExtractor` for the cameras of `config.cameras`, prepared; the caller closes
    it), takes the frame's cues, and fits the shape ("on"; "auto" where the start pose's PDE exceeds
    `ShapeCheckConfig.check_pde` and its disagreement is wider than `check_band_px`). Writes OUT/shape.json.
    """
    from skintrack.cues.from_take import masks_are_silhouettes

    scene = Scene.of_take(take, model, start_pose.world_from_model, config.cameras, config.render_vertices,
                          config.floor_height)
    idx = list(scene.camera_ids)
    views = scene.views(start_pose.theta)
    cues = None
    for tf in take.frames(frame, frame + 1, masks=masks_are_silhouettes(take, config.cues)):
        masks = None if tf.masks is None else [tf.masks[i] for i in idx]
        cues = extractor.process(tf.index, [tf.images[i] for i in idx], masks)
    if cues is None:
        raise InputError(f"frame {frame} could not be read", take.path)
    counts = views_counts(views, [c.mask for c in cues.cameras])
    before = [round(float(x), 3) for x in pde_from_counts(counts[:, 0], counts[:, 1])]
    border_px = sum(c.border.n_points for c in cues.cameras if c.border is not None)
    band = float(counts[:, 0].sum()) / max(border_px, 1)
    check = config.shape_check
    agrees = not (np.nanmean(before) > check.check_pde and band > check.check_band_px)
    what = (f"PDE {np.nanmean(before):.2f}% at the start pose, {band:.2f} px wide along the outline (fit "
            f"above {check.check_pde:g}% and {check.check_band_px:g} px)")
    if config.fit_shape == "auto" and agrees:
        log.info("shape check at frame %d: %s: the model as loaded", frame, what)
        out_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out_dir / "shape.json", {"frame": frame, "fitted": False, "accepted": False,
                                                   "pde_before": before, "band_px": round(band, 3)})
        return CheckedStart(model, start_pose)
    if config.fit_shape == "auto":
        log.info("shape check at frame %d: %s: fitting the shape", frame, what)
    return CheckedStart(*fit_subject_shape(take, scene, start_pose, config, frame, out_dir, cues, before, band))


def fit_subject_shape(take, scene: Scene, start_pose: StartPose, config: TrackConfig, frame: int,
                      out_dir: Path, cues, before, band_px: float | None = None) -> tuple[object, StartPose]:
    """Fit bone scales and the start pose to frame `frame` (`skintrack.track.shape_fit`): (model, start).

    Args:
        scene: the model as loaded, placed at the start pose, in the cameras of `config.cameras`.
        cues: the frame's `FrameCues` (cameras of `config.cameras`); before: their (C,) PDE at the
            start pose; band_px: the shape check's band width there (recorded in shape.json).

    Writes OUT/shape.json (scales per bone; the frame's PDE at the start pose, after the same fit of
    the pose alone, and after the fit with the scales) and returns the reshaped model and the refined
    StartPose, or the model and start as they were when the fitted shape does not lower the frame's
    PDE by `ShapeCheckConfig.fit_gain` (`shape_fit_accepted`). The fit is deterministic, so a resumed run fits the
    same shape again.
    """
    import time

    from skintrack.track.shape_fit import fit_shape

    t0 = time.perf_counter()
    model, cameras, wfm = scene.model, scene.cameras, scene.world_from_model
    borders = [c.border for c in cues.cameras]
    solver = solver_for_take(take, config)
    # The two fits are independent: the pose alone in a thread beside the fit with the scales (the
    # kernels release the GIL), each as deterministic as one after the other.
    with in_background(fit_shape, model, cameras, wfm, start_pose.theta, borders, config.shape_fit, solver,
                       mesh=scene.solve_mesh, floor=scene.floor, fit_scales=False) as posing:
        fit = fit_shape(model, cameras, wfm, start_pose.theta, borders, config.shape_fit, solver,
                        mesh=scene.solve_mesh, floor=scene.floor)
    pose_only = posing.result()
    # The reshaped model scored with the mesh as loaded (the same triangles, reshaped by the skinning).
    fitted_scene = dataclasses.replace(scene, model=model.reshaped(fit.bone_scales))
    fitted = fitted_scene.model

    def frame_pde(s: Scene, theta):
        return [round(float(x), 3) for x in views_pde(s.views(theta), [c.mask for c in cues.cameras])]

    posed, after = frame_pde(scene, pose_only.theta), frame_pde(fitted_scene, fit.theta)
    floor_pde = 0.0
    if config.cues.silhouette.method == "person":
        floor_pde = outline_floor_pde([c.mask for c in cues.cameras], [c.border.n_points for c in cues.cameras],
                                      config.shape_check.person_outline_px)
    accepted = shape_fit_accepted(before, posed, after, floor_pde, config.shape_check.fit_gain)
    seconds = time.perf_counter() - t0
    log.info("subject shape fitted at frame %d in %.1f s: PDE %.2f%% at the start pose, %.2f%% with the pose "
             "fitted alone, %.2f%% with the shape; height %.3f -> %.3f m; %s", frame, seconds, np.nanmean(before),
             np.nanmean(posed), np.nanmean(after), model.subject_height(), fitted.subject_height(),
             "tracking with the fitted shape" if accepted else
             f"less than {1 - config.shape_check.fit_gain:.0%} below the model as loaded"
             + (f" (above the outline's {floor_pde:.1f}%)" if floor_pde else "") + ", which is kept")
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / "shape.json", {
        "frame": frame,
        "fitted": True,
        "accepted": accepted,
        "seconds": round(seconds, 3),
        "pde_before": before,
        "band_px": None if band_px is None else round(float(band_px), 3),
        "pde_pose_only": posed,
        "pde_after": after,
        "pde_floor": round(floor_pde, 3),
        "height_m": [round(model.subject_height(), 4), round(fitted.subject_height(), 4)],
        "rounds": fit.rounds,
        "iterations": fit.iterations,
        "bone_scales": {name: fit.bone_scales[b].round(5).tolist() for b, name in enumerate(model.bone_names)},
    })
    if not accepted:
        return model, start_pose
    return fitted, StartPose(start_pose.world_from_model, fit.theta, start_pose.source)
