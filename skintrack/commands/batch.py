"""`skintrack batch MANIFEST -o OUT [--workers N | --scheduler ADDRESS]`: many takes on a Dask cluster."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "batch",
        help="track and evaluate many takes on a Dask cluster (this machine's or a running one)",
        description="Track and evaluate every take of a manifest (CSV: take,model plus optional name, gt and any "
                    "skintrack track option as a column) or of a folder of takes (with --model), one Dask task per "
                    "take, each into OUT/<name>/. Takes an earlier batch finished with the same arguments are "
                    "skipped; a failed take is reported and the others go on; a take whose worker dies is retried "
                    "and resumes from its checkpoint. Writes OUT/catalogue.csv and OUT/index.html. "
                    "Needs pip install 'skintrack[batch]' (docs/batch.md).",
    )
    p.add_argument("manifest", metavar="MANIFEST", help="manifest CSV, or a folder whose sub-folders are takes")
    p.add_argument("-o", "--out", required=True, metavar="OUT", help="batch output folder")
    p.add_argument("--model", default=None,
                   help="model for the takes of a folder, and for manifest rows without a 'model' cell")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=2, metavar="N",
                       help="worker processes of the local Dask cluster started on this machine (default %(default)s: "
                            "one take per process at a time)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="use a running Dask cluster instead, e.g. tcp://host:8786 (its workers must see the takes, "
                            "models and OUT at the same paths)")
    p.add_argument("--no-eval", action="store_true",
                   help="do not evaluate each take after tracking (no report.html; the catalogue gives the tracker's "
                        "own PDE, no IoU)")
    p.add_argument("--eval-stride", type=int, default=1, metavar="N",
                   help="evaluate every N-th frame (skintrack eval --stride; default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import logging

    from skintrack.batch.cluster import run_batch
    from skintrack.batch.job import EvalOptions
    from skintrack.batch.manifest import read_jobs
    from skintrack.errors import InputError

    if args.eval_stride < 1:
        raise InputError(f"--eval-stride must be at least 1, got {args.eval_stride}")
    jobs = read_jobs(args.manifest, args.model)
    result = run_batch(jobs, args.out, workers=args.workers, scheduler=args.scheduler,
                       options=EvalOptions(enabled=not args.no_eval, stride=args.eval_stride),
                       progress=not args.no_progress)
    counts = {s: sum(o.status == s for o in result.outcomes) for s in ("done", "skipped", "failed")}
    print(f"{len(result.outcomes)} takes in {result.seconds:.1f} s: {counts['done']} done, {counts['skipped']} "
          f"skipped, {counts['failed']} failed; catalogue {result.catalogue}")
    for o in result.failed:
        logging.getLogger("skintrack.batch").error("take %s failed: %s", o.name, o.error)
    return 1 if result.failed else 0
