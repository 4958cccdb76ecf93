"""`skintrack export OUT --format bvh|glb|csv|trc|c3d [-o FILE] [--markers bones|pose2sim]`: the tracked motion
for other tools."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    from skintrack.export import FORMATS
    from skintrack.export.axes import UP_AXES
    from skintrack.export.euler import ORDERS
    from skintrack.export.markers import MARKER_SETS

    p = subparsers.add_parser(
        "export",
        help="export a tracked motion as BVH, glTF (.glb), CSV, TRC or C3D",
        description="Write the tracked motion of OUT/motion.npz for animation or biomechanics tools "
        "(units and axes: docs/exports.md).",
    )
    p.add_argument("out", help="the tracker's output directory (with motion.npz)")
    p.add_argument("--format", "-f", required=True, choices=tuple(FORMATS), help="output format")
    p.add_argument("-o", "--output", default=None,
                   help="file to write (default: OUT/" + ", OUT/".join(FORMATS.values()) + " by format)")
    p.add_argument("--cm", action="store_true", help="BVH in centimetres instead of metres")
    p.add_argument("--order", default="ZYX", choices=ORDERS, help="BVH rotation channel order (default ZYX)")
    p.add_argument("--units", default="mm", choices=("mm", "m"),
                   help="TRC units: mm (default) or m, as Pose2Sim's own TRC files have them")
    p.add_argument("--markers", default=None, choices=MARKER_SETS,
                   help="TRC marker names (trc only): bones (default) names each joint centre after its bone "
                   "(upperleg01.L, ...); pose2sim names hips, knees, ankles, shoulders, elbows, wrists and the "
                   "neck base as Pose2Sim's and its OpenSim markers do (LHip, RKnee, Neck, ...), other bones "
                   "keep their names (table: docs/exports.md)")
    p.add_argument("--up", default="z", choices=UP_AXES,
                   help="the take's world up axis, turned to +Y in BVH/glTF/TRC (default z, skintrack's takes)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import logging

    from skintrack.export import export_motion

    path = export_motion(args.out, args.format, args.output, scale=100.0 if args.cm else 1.0, order=args.order,
                         up=args.up, units=args.units, markers=args.markers)
    logging.getLogger("skintrack.export").info("wrote %s", path)
    return 0
