"""`skintrack bench --motions DIR --model MODEL -o OUT`: the paper's Table 1 on synthetic takes."""

from __future__ import annotations

import argparse
from pathlib import Path

from skintrack.commands.track import add_tracking_options, tracking_config


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "bench",
        help="benchmark the tracker on synthetic takes of BVH clips (the paper's Table 1, ablations)",
        description="Render a synthetic take of every BVH clip in DIR with the paper's 4-camera rig (cached in "
                    "OUT/takes), track it (OUT/runs, resumable), score it against the ground truth and write "
                    "OUT/bench.json and OUT/bench.md: PDE, MPJPE, lost frames, speed, iterations per frame, "
                    "per motion and variant, and the issue's targets met or not.",
    )
    p.add_argument("--motions", required=True, metavar="DIR", help="folder of BVH clips (e.g. shared/data/motions)")
    p.add_argument("--model", required=True, help="tracked subject: .glb/.gltf or 'builtin'")
    p.add_argument("-o", "--out", required=True, metavar="OUT", help="output folder (takes, runs, bench.json/md)")
    p.add_argument("--quick", action="store_true",
                   help="short run: walk + cartwheel, 2 s each (other variants 1 s)")
    p.add_argument("--seconds", type=float, default=None,
                   help="clip duration for every motion (default: the motion table's, or 2 with --quick)")
    p.add_argument("--mismatched-model", default=None, metavar="OTHER.glb",
                   help="subject the mismatched-model takes are rendered from (tracked with --model); "
                        "needed for the mismatched variant of --ablations")
    p.add_argument("--ablations", action="store_true",
                   help="also track silhouettes only, flow only, 3 and 2 cameras, mismatched model (as it is, and with "
                        "its shape fitted at the first frame)")
    p.add_argument("--robustness", action="store_true",
                   help="also track takes with motion blur (4 sub-frames) and strong noise (sigma 8)")
    p.add_argument("--beyond", action="store_true",
                   help="also track with each addition to the paper switched off: the paper's start pose "
                        "theta(t-1) instead of the constant-velocity prediction, no lost-frame recovery")
    p.add_argument("--only", default="", metavar="NAME[,NAME]",
                   help="comma-separated motion names (BVH file stems) or motion types to run")
    p.add_argument("--variants", default="", metavar="NAME[,NAME]",
                   help="comma-separated variant names to run instead of the groups above (default, "
                        "silhouettes_only, flow_only, cameras_3, cameras_2, mismatched, mismatched_fit, blur, "
                        "noise, previous_pose, no_recovery)")
    p.add_argument("--image-scale", type=float, default=1.0,
                   help="image size factor of the rig (default 1 = 1034 x 778; < 1 for quick checks)")
    p.add_argument("--rest-frames", type=int, default=5,
                   help="rest-pose frames at the start of each take, not scored (default %(default)s)")
    p.add_argument("--blend-frames", type=int, default=15,
                   help="frames blending into the clip, not scored (default %(default)s)")
    p.add_argument("--independent", default=None, metavar="CSV",
                   help="also track the takes a manifest lists (columns take,model[,gt,name], paths relative to "
                        "it; e.g. benchmarks/independent_takes.csv for ../shared/data/takes) and report them in "
                        "a section of their own")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (the log lines stay)")
    add_tracking_options(p)
    p.set_defaults(func=_bench)


def _bench(args: argparse.Namespace) -> int:
    from skintrack.bench.config import BenchConfig
    from skintrack.bench.runner import run_bench
    from skintrack.bench.table import BENCH_MD, check_targets

    from skintrack.io_utils import prepare_output_dir

    prepare_output_dir(args.out)
    config = BenchConfig(
        motions=Path(args.motions), model=args.model, out=Path(args.out), quick=args.quick, seconds=args.seconds,
        mismatched_model=args.mismatched_model, ablations=args.ablations, robustness=args.robustness,
        beyond=args.beyond, only=tuple(n.strip() for n in args.only.split(",") if n.strip()),
        variants=tuple(n.strip() for n in args.variants.split(",") if n.strip()), track=tracking_config(args),
        image_scale=args.image_scale, rest_frames=args.rest_frames, blend_frames=args.blend_frames,
        progress=not args.no_progress, independent=None if args.independent is None else Path(args.independent),
    )
    result = run_bench(config)
    for t in check_targets(result):
        print(f"{t.status:>12}: {t.target} ({t.figure})")
    for r in result.rows("independent"):
        print(f" independent: {r.motion}: PDE {r.pde_mean:.2f}%, MPJPE {r.mpjpe_mean_mm:.1f} mm, {r.lost_frames} lost "
              f"frames, {r.fps_end_to_end:.2f} frames/s")
    print(f"{len(result.results)} runs in {result.seconds_total / 60:.1f} min; tables in {Path(args.out) / BENCH_MD}")
    return 0
