"""Command-line interface: thin. It parses, then calls one function per command.

Each command group lives in `skintrack.commands.<name>` and exposes
``register(subparsers) -> None``, adding its parser(s) with ``set_defaults(func=...)``; ``func(args)``
returns the process exit code. Bad input raises `skintrack.errors.InputError`, printed here as one
line, exit code 2, no traceback.
"""

from __future__ import annotations

import os

# skintrack's matrices are small (46 DoF); a multi-threaded BLAS only fights the per-camera threads
# for the cores (measured 14x slower IK on 2 busy cores). Set before numpy loads; the user's setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402

from skintrack import __version__  # noqa: E402
from skintrack.errors import InputError  # noqa: E402

#: Command modules under skintrack.commands, in the order `--help` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "demo",
    "model",
    "take",
    "cues",
    "track",
    "eval", "export", "view",
    "synth",
    "batch",
    "bench",
)


class _VersionAction(argparse.Action):
    """`--version`: skintrack's version and the installed dependencies', looked up only when asked for
    (reading the packages' metadata takes about 90 ms, which every other command would pay)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from skintrack.versions import versions_line

        print(f"skintrack {__version__} ({versions_line()})")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="skintrack",
        description="Marker-less motion capture of a skinned body model from calibrated multi-view video.",
    )
    parser.add_argument(
        "--version", action=_VersionAction,
        help="print skintrack's version and those of Python and the installed dependencies, then exit",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    parser.add_argument("-q", "--quiet", action="store_true", help="log warnings and errors only")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"skintrack.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    from tqdm.contrib.logging import logging_redirect_tqdm

    try:
        with logging_redirect_tqdm():  # log lines printed above a progress bar, not through it
            return int(args.func(args) or 0)
    except InputError as e:
        print(f"skintrack: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("skintrack: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (`skintrack take info T | head`): not an error of ours.
        # Point stdout at /dev/null so that the interpreter's final flush does not raise again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as e:
        # The file system refused (a disk full, permissions changed during the run): one line, as for
        # bad input; the outputs are written atomically, so nothing already written is half-written.
        where = f"{e.filename}: " if e.filename else ""
        print(f"skintrack: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
