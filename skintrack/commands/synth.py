"""`skintrack synth`: render a synthetic multi-view take with ground truth from a model and a BVH clip."""

from __future__ import annotations

import argparse
import logging


log = logging.getLogger(__name__)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "synth",
        help="render a synthetic take (EasyMocap layout + init.json + ground truth) driven by BVH motion capture",
        description="Retarget a BVH clip onto a body model, film it with virtual cameras in a chroma room and "
        "write a take that `skintrack track` reads, with its ground truth.",
    )
    p.add_argument("--model", required=True, help="subject model: a .glb/.gltf file, or 'builtin'")
    p.add_argument("--motion", required=True, help="BVH motion capture clip (CMU naming, or give --map)")
    p.add_argument("-o", "--output", required=True, help="take folder to write")
    p.add_argument("--gt", default=None, help="ground-truth .npz to write (default: <TAKE>/gt.npz)")
    p.add_argument("--rig", default="paper", help="cameras: 'paper' (the paper's 4 cameras) or 'ring:N' (default: paper)")
    p.add_argument("--spec", metavar="SPEC.yaml", default=None,
                   help="DoF spec the motion is retargeted onto: a YAML file or a packaged name (anny_59dof, "
                        "anny_48dof, anny_46dof, builtin_46dof; default: the model's, as `skintrack track` loads it)")
    p.add_argument("--seconds", type=float, default=None, help="seconds of the clip to use (default: to its end)")
    p.add_argument("--start", type=float, default=0.0, help="clip time in seconds of the first clip frame (default: 0)")
    p.add_argument("--fps", type=float, default=21.0, help="take frame rate (default: 21, the paper's)")
    p.add_argument("--noise", type=float, default=2.0, help="Gaussian sensor noise sigma on 0-255 (default: 2)")
    p.add_argument("--blur", type=int, default=1, help="sub-frames averaged per frame for motion blur (default: 1 = none)")
    p.add_argument("--codec", choices=("h264", "png"), default="h264", help="videos/<cam>.mp4 (h264) or images/<cam>/ (png)")
    p.add_argument("--background", choices=("chroma", "textured"), default="chroma", help="blue chroma room or a textured room")
    p.add_argument("--seed", type=int, default=0, help="seed of textures, colours and noise (default: 0)")
    p.add_argument("--masks", action="store_true", help="also write mask/<cam>/<frame:06d>.png (true silhouettes)")
    p.add_argument("--rest-frames", type=int, default=10, help="frames in the rest pose at the start (default: 10)")
    p.add_argument("--blend-frames", type=int, default=15, help="frames blending from the rest pose into the clip (default: 15)")
    p.add_argument("--map", dest="mapping", default=None, help="YAML joint mapping 'bvh_joint: model_bone' for non-CMU BVH names")
    p.add_argument("--image-scale", type=float, default=1.0, help="image size factor of the rig (default: 1; e.g. 0.5 for quick takes)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from skintrack.io_utils import prepare_output_dir
    from skintrack.synth.take_writer import SynthConfig, synthesize

    prepare_output_dir(args.output, "take folder to write")
    config = SynthConfig(
        model=args.model,
        motion=args.motion,
        output=args.output,
        gt=args.gt,
        rig=args.rig,
        spec=args.spec,
        seconds=args.seconds,
        start=args.start,
        fps=args.fps,
        noise=args.noise,
        blur=args.blur,
        codec=args.codec,
        background=args.background,
        seed=args.seed,
        masks=args.masks,
        rest_frames=args.rest_frames,
        blend_frames=args.blend_frames,
        mapping=args.mapping,
        image_scale=args.image_scale,
    )
    result = synthesize(config)
    log.info(
        "wrote %s: %d frames x %d cameras; ground truth %s; IK joint error median %.1f mm, max %.1f mm",
        result.take, result.n_frames, len(result.cameras), result.gt, *result.ik_joint_error_mm,
    )
    return 0
