"""`skintrack model info MODEL [--rig SPEC.yaml]`."""

from __future__ import annotations

import argparse

from skintrack.model.load import load_model
from skintrack.model.summary import describe_model


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("model", help="inspect a skinned body model", description="Inspect a skinned body model.")
    sub = parser.add_subparsers(title="model commands", metavar="SUBCOMMAND", required=True)
    info = sub.add_parser(
        "info",
        help="tracked bones and DoF, mesh size, subject height, merged bones",
        description="Load a model, reduce it to the DoF spec's tracked bones and summarise it.",
    )
    info.add_argument("model", metavar="MODEL", help="skinned glTF model (.glb/.gltf), or 'builtin'")
    info.add_argument(
        "--rig",
        metavar="SPEC.yaml",
        default=None,
        help="DoF spec YAML (default: the packaged anny_59dof.yaml, or builtin_46dof.yaml for 'builtin')",
    )
    info.set_defaults(func=_info)


def _info(args: argparse.Namespace) -> int:
    print(describe_model(load_model(args.model, args.rig), source=str(args.model)))
    return 0
