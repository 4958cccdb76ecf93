"""`skintrack eval OUT [--gt GT.npz]`: metrics table, OUT/metrics.json and OUT/report.html."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "eval",
        help="evaluate a capture: PDE table, joint errors, metrics.json and report.html",
        description="Print the paper's Table 1 (frames, mean and st. dev. of the PDE per camera) and, with "
        "--gt, MPJPE / PA-MPJPE / hinge angle errors; write OUT/metrics.json and a self-contained OUT/report.html.",
    )
    p.add_argument("out", help="the tracker's output directory (with motion.npz)")
    p.add_argument("--gt", default=None, help="ground-truth .npz (bone_names, bone_heads_world [, theta, dof_names])")
    p.add_argument("--take", default=None, help="the take's directory (default: the one recorded in motion.npz)")
    p.add_argument("--bones-of", metavar="SPEC", default=None,
                   help="score the joints against --gt over the bones this DoF spec tracks only (a YAML file or a "
                        "packaged name, e.g. anny_46dof), so that runs of different rigs (track --rig) are scored "
                        "over the same joints; default: every bone the run and the ground truth share")
    p.add_argument("--stride", type=int, default=1, help="re-measure the PDE on every N-th frame (default 1: all)")
    p.add_argument("--no-measure", action="store_true",
                   help="use the PDE stored in motion.npz instead of re-measuring it on the take (no images)")
    p.add_argument("--video", action="store_true",
                   help="also write OUT/overlay_<camera>.mp4: model outline and skeleton over the input")
    p.add_argument("--keypoints", action="store_true",
                   help="also compare the tracked joints with body keypoints detected in every camera and "
                        "triangulated (a check without ground truth; needs pip install 'skintrack[person]')")
    p.add_argument("--held-out", metavar="CAM", default=None,
                   help="check that camera CAM was left out of the tracking (track --cameras) and print its "
                        "score: the model's silhouette against silhouettes the tracker never saw. Every "
                        "camera the run did not use is reported as held out anyway")
    p.add_argument("--held-out-as-calibrated", action="store_true",
                   help="score held-out cameras with their calibration as it is. By default, where the run "
                        "looked at its cameras' principal points (track --refine-calibration), a held-out camera's "
                        "is refined against the tracked cameras from its body keypoints in the frames the run "
                        "used, kept where the tracked model fits its silhouette of the run's first frame better "
                        "(its other frames' silhouettes stay unseen)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar over the re-measured frames")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from skintrack.evaluate.report import run_eval, table_text

    bones = None
    if args.bones_of is not None:
        from skintrack.errors import InputError
        from skintrack.model.load import resolve_spec_path
        from skintrack.model.spec import read_spec

        if args.gt is None:
            raise InputError("--bones-of chooses the bones scored against the ground truth: give --gt")
        bones = read_spec(resolve_spec_path(args.bones_of)).tracked_bones
    ev = run_eval(args.out, gt=args.gt, bones=bones, take=args.take, stride=args.stride, measure=not args.no_measure,
                  video=args.video, keypoints=args.keypoints, progress=not args.no_progress,
                  refine_held=not args.held_out_as_calibrated)
    print(table_text(ev))
    if args.held_out is not None:
        from skintrack.errors import InputError

        if args.held_out not in ev.camera_names:
            raise InputError(f"the take has no camera {args.held_out} ({', '.join(ev.camera_names)})")
        if args.held_out not in ev.held_out:
            raise InputError(f"camera {args.held_out} was used by the tracking (track --cameras names the "
                             "cameras to use; leave this one out)", ev.motion.path.parent / "config.json")
        row = next(s for s in ev.summaries if s.name == f"{args.held_out} held out")
        print(f"held-out camera {args.held_out}: IoU {row.mean_iou:.3f}, PDE {row.mean:.2f}% over {row.frames} frames")
    return 0
