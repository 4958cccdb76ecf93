"""`skintrack demo`: synthesise, track and evaluate a short take of the built-in subject."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="film, track and evaluate the built-in subject (no input files needed)",
        description="Film a procedural motion of the built-in subject with the paper's 4-camera rig, track it "
                    "from its init.json, and compare with the ground truth. Prints PDE, joint error and speed; "
                    "writes everything under OUT (the take, motion.npz, BVH, CSV, metrics.json, report.html).",
    )
    p.add_argument("-o", "--out", default="skintrack_demo", help="demo folder (default %(default)s)")
    p.add_argument("--seconds", type=float, default=3.0, help="length of the motion in seconds (default %(default)s)")
    p.add_argument("--image-scale", type=float, default=0.75,
                   help="image size relative to the paper's 1034x778 cameras; H.264 needs both sizes even (default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    from skintrack.demo import run_demo
    from skintrack.errors import InputError

    if not args.seconds > 0 or not args.image_scale > 0:
        raise InputError("--seconds and --image-scale must be > 0")
    from skintrack.io_utils import prepare_output_dir

    prepare_output_dir(args.out, "demo folder")
    r = run_demo(args.out, args.seconds, args.image_scale, progress=not args.no_progress)
    print(f"skintrack demo: {r.frames} frames tracked")
    print(f"  mean PDE {r.pde_mean:.2f}%   MPJPE {r.mpjpe_mm:.1f} mm   lost frames {r.lost_frames}")
    print(f"  {r.speed_line()}; whole demo {r.seconds_total:.0f} s")
    print(f"  outputs in {r.out_dir}/ (take/, track/motion.npz, track/motion.bvh, track/report.html)")
    return 0
