"""`skintrack take info TAKE` and `skintrack take check TAKE`."""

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


def _info(args: argparse.Namespace) -> int:
    print(describe_take(open_take(args.take, truncate=args.truncate)))
    return 0


def _check(args: argparse.Namespace) -> int:
    result = check_take(args.take, truncate=args.truncate)
    for problem in result.problems:
        print(f"problem: {problem}")
    status = "ok" if result.ok else f"{len(result.problems)} problem(s)"
    print(f"{result.path}: decoded {result.n_decoded} of {result.n_frames} frames; {status}")
    return 0 if result.ok else 2
