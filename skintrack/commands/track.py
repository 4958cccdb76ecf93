"""`skintrack track TAKE --model MODEL -o OUT`: estimate the subject's motion in a take."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from skintrack.cues.extract import CueConfig
from skintrack.cues.silhouette import SilhouetteConfig
from skintrack.track.matching import FlowMatchConfig, SilhouetteMatchConfig
from skintrack.track.recovery import RecoveryConfig
from skintrack.track.second_pass import SecondPassConfig
from skintrack.track.shape_fit import ShapeCheckConfig
from skintrack.track.solver import SolverConfig
from skintrack.track.tracker import FIT_SHAPE_MODES, REFINE_CALIBRATION_MODES, TrackConfig


def add_tracking_options(p: argparse.ArgumentParser) -> None:
    """Options of the tracker shared by `track`, `demo` and `bench`."""
    d_solver, d_track = SolverConfig(), TrackConfig()
    g = p.add_argument_group("tracking")
    g.add_argument("--cameras", default="", metavar="NAMES",
                   help="comma-separated camera names to use (default: all cameras of the take)")
    g.add_argument("--silhouettes-from", choices=("auto", "chroma", "plate", "take", "person"), default="auto",
                   help="observed silhouettes: chroma key (blue/green room), plate (background subtraction "
                        "against the temporal median), take (the take's mask/ folder), person (a learned "
                        "person segmentation for ordinary rooms; pip install 'skintrack[person]'), or auto: "
                        "the take's masks when it has them, else the chroma key where its colour frames "
                        "every view, else person (default %(default)s)")
    g.add_argument("--no-flow", action="store_true", help="do not use optical-flow correspondences")
    g.add_argument("--no-silhouettes", action="store_true", help="do not use silhouette correspondences")
    g.add_argument("--flow-weight", type=float, default=d_solver.flow_weight,
                   help=f"weight of flow against silhouette residuals (on squared residuals; default "
                        f"{d_solver.flow_weight:g}, measured best; the paper used 10 for its correspondence counts)")
    g.add_argument("--flow-match", choices=("surface", "vertex"), default=FlowMatchConfig().mode,
                   help="attach a track to the exact surface point under it, or to the nearest visible vertex "
                        "(the paper) (default %(default)s)")
    g.add_argument("--robust", choices=("l2", "huber", "cauchy"), default=d_solver.robust_loss,
                   help="robust loss on each correspondence (default %(default)s)")
    g.add_argument("--robust-scale", type=float, default=d_solver.robust_scale_px, metavar="PX",
                   help="scale of the robust loss in pixels (default %(default)s)")
    g.add_argument("--point-to-point", action="store_true",
                   help="silhouette residuals to the matched border point, as the paper (default: along the "
                        "observed border normal, point-to-line, which lets contours slide and converges faster)")
    g.add_argument("--prediction", choices=("previous", "constant_velocity"), default=d_track.prediction,
                   help="start pose of each frame: the previous estimate (the paper) or a constant-velocity "
                        "prediction (default %(default)s)")
    g.add_argument("--floor", type=float, default=None, metavar="Z",
                   help="height of the studio floor along world +Z in metres: the floor hides the parts of the "
                        "model below it (use where the subject's feet sink into a rendered floor; default: no floor)")
    g.add_argument("--consistent-silhouettes", action="store_true",
                   help="keep of each camera's silhouette only what the visual hull of all cameras confirms "
                        "(drops a shadow, reflection or badly keyed patch that one camera alone sees; about 40 ms "
                        "a frame, in the cue thread)")
    g.add_argument("--no-recovery", action="store_true",
                   help="do not detect lost frames (PDE spike, correspondence collapse) and re-search them")
    g.add_argument("--no-second-pass", action="store_true",
                   help="do not track backwards over the frames that still look lost after the last frame (by "
                        "default each such stretch is tracked back from the next well-tracked frame and keeps "
                        "the poses that fit the images better; see docs/tracking.md)")
    g.add_argument("--wide-recovery", action="store_true",
                   help="a wider, slower re-search of lost frames: each upper arm and thigh also pointed along 14 "
                        "directions, and a second search from the first one's winner (for acrobatics: cartwheels, "
                        "hand stands; about twice the time per lost frame)")
    g.add_argument("--fit-shape", nargs="?", choices=FIT_SHAPE_MODES, const="on", default=d_track.fit_shape,
                   metavar="auto|on|off",
                   help="fit the subject's shape (per-bone scales of the model's skeleton and skin, left and right "
                        "tied) and pose to the first frame's silhouettes before tracking, for a model that does "
                        "not match its subject exactly (a generic body, an old scan). auto (the default): only "
                        "where the model at the start pose disagrees with that frame's silhouettes by more than "
                        f"{ShapeCheckConfig().check_pde:g} %% PDE and {ShapeCheckConfig().check_band_px:g} px along its outline; on (or "
                        "--fit-shape alone): always; off: never. The first frame should show the subject in an "
                        "A- or T-pose. The fitted shape is kept only where it lowers that frame's "
                        "PDE by a third against the model as loaded. Writes OUT/shape.json; the exports use the "
                        "fitted bone lengths")
    g.add_argument("--refine-calibration", choices=REFINE_CALIBRATION_MODES, default=d_track.refine_calibration,
                   metavar="auto|on|off",
                   help="move each camera's principal point so that the body keypoints of the first frames "
                        f"({d_track.refine_frames} of them, every {d_track.refine_step} frames) "
                        "agree across the views, for a calibration a few pixels off its videos (a cropped or "
                        "re-encoded video, a camera nudged after calibrating). auto (the default): with person "
                        "silhouettes; on: always (the person model, pip install 'skintrack[person]'); off: never. "
                        "Kept only where it lowers the keypoints' reprojection error by 15 %% and the first "
                        "frame's silhouettes fit better with it (the pose alone fitted both ways); writes "
                        "OUT/camera_offsets.json, which eval, view and the overlays apply")
    g.add_argument("--refine-start", type=int, default=d_track.first_frame_rounds, metavar="ROUNDS",
                   help="silhouette rounds refining the start placement at the first frame (default %(default)s: "
                        "take init.json as exact)")
    g.add_argument("--rounds", type=int, default=d_solver.outer_iterations,
                   help="correspondence rounds per frame (default %(default)s)")
    g.add_argument("--static-matches", action="store_true",
                   help="hold each round's silhouette matches through its LM (as the paper) instead of matching "
                        "the round's model contour again at every pose the LM tries (the default, which gets as "
                        "close in fewer rounds); with --rounds 5 it is the tracker before the change")
    g.add_argument("--rematches", type=int, default=d_solver.rematches, metavar="N",
                   help="with --static-matches: after each round's LM, N more matchings of the same model "
                        "contour, re-projected at the new pose, each followed by LM (no new render); default "
                        "%(default)s")
    g.add_argument("--iterations", type=int, default=d_solver.inner_iterations,
                   help="LM iterations per round (default %(default)s)")
    g.add_argument("--raster-scale", type=float, default=d_solver.raster_scale,
                   help="resolution of the model rendering for silhouette matching, relative to the images "
                        "(default %(default)s)")
    g.add_argument("--working-size", type=int, default=d_track.max_image_side, metavar="PX",
                   help="track images whose larger side exceeds PX pixels resized to PX (cues, silhouettes "
                        "and the solve; 0: full resolution; default %(default)s)")
    g.add_argument("--render-vertices", type=int, default=d_track.render_vertices, metavar="N",
                   help="vertices of the decimated mesh rendered in each round for the silhouette matches "
                        "(decimated once and cached; 0: the model's full mesh; default %(default)s). The PDE "
                        "and the flow always use the full mesh")


def tracking_config(args: argparse.Namespace) -> TrackConfig:
    """The TrackConfig the options describe."""
    solver = dataclasses.replace(
        SolverConfig(),
        flow_weight=args.flow_weight,
        robust_loss=args.robust,
        robust_scale_px=args.robust_scale,
        outer_iterations=args.rounds,
        rematches=args.rematches,
        dynamic_matches=not args.static_matches,
        inner_iterations=args.iterations,
        raster_scale=args.raster_scale,
        silhouette=dataclasses.replace(SilhouetteMatchConfig(), point_to_line=not args.point_to_point),
    )
    return TrackConfig(
        solver=solver,
        cues=dataclasses.replace(CueConfig(), silhouette=dataclasses.replace(SilhouetteConfig(),
                                                                             method=args.silhouettes_from)),
        flow_match=FlowMatchConfig(mode=args.flow_match),
        use_flow=not args.no_flow,
        use_silhouettes=not args.no_silhouettes,
        prediction=args.prediction,
        recovery=not args.no_recovery,
        second_pass=SecondPassConfig(enabled=not args.no_second_pass),
        recovery_search=RecoveryConfig(directions=True, passes=2) if args.wide_recovery else RecoveryConfig(),
        consistent_silhouettes=args.consistent_silhouettes,
        first_frame_rounds=args.refine_start,
        fit_shape=args.fit_shape,
        refine_calibration=args.refine_calibration,
        floor_height=args.floor,
        render_vertices=args.render_vertices or None,
        max_image_side=args.working_size or None,
        cameras=tuple(c for c in args.cameras.split(",") if c),
    )


#: `skintrack track`'s description (its --help), also the parser `skintrack batch` checks manifests with.
DESCRIPTION = ("Track the skinned model through a take: flow and silhouette correspondences minimised by "
               "bounded Levenberg-Marquardt, frame by frame. Writes OUT/motion.npz, diagnostics.json, "
               "config.json, motion.bvh and joints.csv. Interrupted runs continue where they stopped "
               "when rerun with the same arguments.")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("track", help="estimate the subject's motion in a multi-view take",
                              description=DESCRIPTION)
    add_track_arguments(p)
    p.set_defaults(func=_track)


def add_track_arguments(p: argparse.ArgumentParser) -> None:
    """Every argument of `skintrack track` (the take, the model, OUT and the tracking options)."""
    p.add_argument("take", metavar="TAKE", help="take folder (take.json, EasyMocap layout or Pose2Sim project)")
    p.add_argument("--model", required=True, help="skinned glTF model (.glb/.gltf) of the subject, or 'builtin'")
    p.add_argument("--rig", metavar="SPEC.yaml", default=None,
                   help="DoF spec YAML, or a packaged one by name: anny_59dof (the default for a .glb: the paper's "
                        "limbs with each foot's turn about its shank, and the whole trunk and neck, 59 DoF), "
                        "anny_48dof (the paper's 46 DoF and the feet's turn), anny_46dof (the paper's 46 DoF); "
                        "docs/tracking.md")
    p.add_argument("--init", metavar="FILE", default=None,
                   help="start placement: init.json (rest pose), a pose .npz (theta, world_from_model), or 'auto' "
                        "(find the rest-pose subject from frame START's silhouettes); default: the take's "
                        "init.json, else auto")
    p.add_argument("-o", "--out", required=True, metavar="OUT", help="output folder")
    p.add_argument("--start", type=int, default=0, help="first frame to track (default 0)")
    p.add_argument("--stop", type=int, default=None, help="frame to stop before (default: the take's end)")
    p.add_argument("--save-vertices", action="store_true", help="add posed vertices (F, V, 3) to motion.npz")
    p.add_argument("--no-export", action="store_true", help="do not write motion.bvh and joints.csv")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--truncate", action="store_true",
                   help="track the frames all cameras have when their counts differ (after their frame offsets)")
    add_tracking_options(p)


def track_from_args(args: argparse.Namespace):
    """Run the tracking `skintrack track`'s parsed arguments describe; returns its `TrackResult`."""
    from skintrack.track.run import run_track

    return run_track(
        args.take, args.model, args.out, spec_path=args.rig, init_path=args.init, config=tracking_config(args),
        start=args.start, stop=args.stop, save_vertices=args.save_vertices,
        exports=() if args.no_export else ("bvh", "csv"), progress=not args.no_progress, truncate=args.truncate,
    )


def _track(args: argparse.Namespace) -> int:
    from skintrack.track.checkpoint import frames_per_second

    result = track_from_args(args)
    ck = result.frames
    fps = frames_per_second(ck.seconds)
    print(f"tracked {len(ck)} frames at {fps:.2f} frames/s; mean PDE {np.nanmean(ck.pde):.2f}%; "
          f"outputs in {result.out_dir}")
    return 0
