"""`skintrack cues TAKE --frame N -o DIR`: draw one frame's silhouettes, borders and flow as PNGs."""

from __future__ import annotations

import argparse
import logging
from dataclasses import replace

from skintrack.cues.chroma import ChromaConfig
from skintrack.cues.extract import CueConfig
from skintrack.cues.silhouette import METHODS, SilhouetteConfig

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "cues",
        help="draw one frame's image cues (silhouettes, borders, KLT flow) as PNGs",
        description="Compute the silhouettes, silhouette borders with normals and the KLT flow from the "
        "previous frame for one frame of a take, and write them drawn over the frame as PNGs "
        "(mask_<cam>.png, border_<cam>.png, flow_<cam>.png).",
    )
    p.add_argument("take", help="take folder (take.json, EasyMocap layout or Pose2Sim project)")
    p.add_argument("--frame", type=int, required=True, help="take frame index (flow is from frame - 1)")
    p.add_argument("-o", "--output", required=True, help="output folder for the PNGs (created)")
    p.add_argument("--method", choices=METHODS, default="auto",
                   help="silhouettes from the chroma key, a clean plate (temporal median), the take's masks, "
                   "a learned person segmentation (person; pip install 'skintrack[person]'), or auto (the "
                   "take's masks when present, else the chroma key where its colour frames every view, "
                   "else person); default auto")
    p.add_argument("--key-hue", type=float, default=None,
                   help="chroma key hue in degrees (default: estimated from the image borders)")
    p.add_argument("--hue-tolerance", type=float, default=ChromaConfig().hue_tolerance_deg,
                   help="largest hue distance of a background pixel from the key, degrees")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from skintrack.cues.overlay import write_cue_pictures

    chroma = ChromaConfig(key_hue_deg=args.key_hue, hue_tolerance_deg=args.hue_tolerance)
    config = replace(CueConfig(), silhouette=SilhouetteConfig(method=args.method, chroma=chroma))
    from skintrack.io_utils import prepare_output_dir

    prepare_output_dir(args.output)
    written = write_cue_pictures(args.take, args.frame, args.output, config)
    log.info("wrote %d pictures to %s", len(written), args.output)
    return 0
