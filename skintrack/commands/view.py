"""`skintrack view OUT [--save FILE.rrd]`: a tracked take in 3D, as a rerun recording."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "view",
        help="show a tracked take in the rerun viewer (cameras, images, silhouettes, mesh, skeleton, PDE)",
        description="Record a tracker output for the rerun viewer: every camera of the take (pose, "
        "intrinsics, its images and observed silhouettes), the posed mesh and skeleton per frame, each "
        "camera's PDE on the timeline and the frames that look lost or were recovered. Without --save a "
        "viewer is started; needs pip install 'skintrack[view]' (docs/exports.md).",
    )
    p.add_argument("out", help="the tracker's output directory (with motion.npz)")
    p.add_argument("--save", metavar="FILE.rrd", default=None,
                   help="write the recording to this .rrd file instead of starting a viewer (open it later "
                        "with `rerun FILE.rrd`; the way to go on a machine without a display)")
    p.add_argument("--take", default=None, help="the take's directory (default: the one recorded in motion.npz)")
    p.add_argument("--image-width", type=int, default=480, metavar="N",
                   help="width in pixels of the camera images and silhouettes recorded (default 480, at most "
                        "the camera's own; smaller keeps the recording small); 0 records neither")
    p.add_argument("--no-silhouettes", action="store_true",
                   help="do not record the observed silhouettes (extracted with the run's own settings, as "
                        "`skintrack eval` measures them)")
    p.add_argument("--stride", type=int, default=1, metavar="N",
                   help="record the mesh, images and silhouettes of every N-th frame only (default 1: all); "
                        "the skeleton, PDE and lost/recovered marks are recorded for every frame")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import logging

    from skintrack.evaluate.viewer import record_take

    summary = record_take(args.out, save=args.save, take=args.take, image_width=args.image_width,
                          silhouettes=not args.no_silhouettes, stride=args.stride,
                          progress=not args.no_progress)
    where = f"wrote {summary.path}" if summary.path is not None else "sent to the rerun viewer"
    logging.getLogger("skintrack.view").info("%s: %d frames, %d cameras, %d images, %d silhouettes", where,
                                             summary.frames, summary.cameras, summary.images, summary.silhouettes)
    return 0
