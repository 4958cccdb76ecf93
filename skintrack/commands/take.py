"""`skintrack take info|check|sync TAKE`."""

from __future__ import annotations

import argparse

from skintrack.take.report import check_take, describe_take
from skintrack.take.take import open_take


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("take", help="inspect a multi-view take", description="Inspect a multi-view take.")
    sub = parser.add_subparsers(title="take commands", metavar="SUBCOMMAND", required=True)

    info = sub.add_parser("info", help="summarise a take: cameras, resolution, fps, frames, focal lengths, positions",
                          description="Summarise a take without decoding it.")
    info.add_argument("take", metavar="TAKE", help="take folder (take.json, EasyMocap layout or Pose2Sim project)")
    info.add_argument("--truncate", action="store_true",
                      help="accept cameras with different frame counts, using the common length")
    info.set_defaults(func=_info)

    check = sub.add_parser("check", help="decode every frame and report problems (exit 0 if fine, 2 if not)",
                           description="Decode every frame of every camera and report problems.")
    check.add_argument("take", metavar="TAKE", help="take folder (take.json, EasyMocap layout or Pose2Sim project)")
    check.add_argument("--truncate", action="store_true",
                       help="accept cameras with different frame counts, using the common length")
    check.set_defaults(func=_check)

    sync = sub.add_parser(
        "sync", help="find each camera's frame offset from the images (unsynchronised cameras)",
        description="Estimate each camera's integer frame offset (take.json's frame_offset) from the images "
                    "and the calibration: every pair of cameras is scored over candidate shifts by how well its "
                    "views agree epipolarly (body keypoints, or the silhouettes' epipolar tangents on keyed "
                    "takes), and the offsets that satisfy all pairs are kept. Offsets are relative to the "
                    "camera that started last (all >= 0).")
    sync.add_argument("take", metavar="TAKE", help="take folder (take.json, EasyMocap layout or Pose2Sim project)")
    sync.add_argument("--max-offset", type=int, default=8, metavar="N",
                      help="largest offset change tried either way, in frames (default %(default)s)")
    sync.add_argument("--window", type=int, default=None, metavar="FRAMES",
                      help="frames looked at from the start (default: the whole take, at most 240)")
    sync.add_argument("--cues", choices=("auto", "keypoints", "silhouettes"), default="auto",
                      help="what the views are compared on: body keypoints (the person model, pip install "
                           "'skintrack[person]'), the silhouettes' epipolar tangents (chroma key, plate or masks, "
                           "outlines clear of the image's edge), or auto: tangents where the take's silhouettes "
                           "are keyed, keypoints where they come from the person model (default %(default)s)")
    sync.add_argument("--write", action="store_true",
                      help="write the offsets into the take's take.json (created for an EasyMocap or Pose2Sim folder)")
    sync.add_argument("--json", action="store_true",
                      help='print {"<camera>": offset, ...} and nothing else on standard output')
    sync.set_defaults(func=_sync)


def _info(args: argparse.Namespace) -> int:
    print(describe_take(open_take(args.take, truncate=args.truncate)))
    return 0


def _sync(args: argparse.Namespace) -> int:
    import json

    from skintrack.take.sync import synchronise, write_offsets

    take = open_take(args.take, truncate=True)
    results = synchronise(take, max_offset=args.max_offset, window=args.window, cues=args.cues)
    offsets = {r.camera: r.offset for r in results}
    if args.json:
        print(json.dumps(offsets))
    else:
        print(f"{'camera':<12}{'offset':>7}{'change':>8}{'fractional':>12}{'runner-up':>11}{'ratio':>8}"
              f"{'contrast':>10}  confident")
        for r in results:
            print(f"{r.camera:<12}{r.offset:>7d}{r.shift:>+8d}{r.fractional:>12.2f}{r.runner_up:>+11d}{r.ratio:>8.2f}"
                  f"{r.contrast:>10.2f}  {'yes' if r.confident else 'no'}")
    if args.write:
        path = write_offsets(take, offsets)
        if not args.json:
            print(f"wrote {path}")
    return 0


def _check(args: argparse.Namespace) -> int:
    result = check_take(args.take, truncate=args.truncate)
    for problem in result.problems:
        print(f"problem: {problem}")
    status = "ok" if result.ok else f"{len(result.problems)} problem(s)"
    print(f"{result.path}: decoded {result.n_decoded} of {result.n_frames} frames; {status}")
    return 0 if result.ok else 2
