"""The paper's Table 1 on synthetic takes of the shared clips, with ablations and robustness variants.

Run: python benchmarks/run_paper_table.py [--out DIR] [--quick] [any other `skintrack bench` option]
Full run: every clip of ../shared/data/motions, Anny neutral tracked, Anny female-short as the
mismatched subject, --ablations --robustness --beyond (an hour or more on 2 cores). --quick: walk + cartwheel,
2 s each, the default variant only (add --ablations for the ablations at 1 s each).
Prints OUT/bench.md at the end. Takes and runs are cached in OUT: rerunning continues where it stopped.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "out" / "paper_table"),
                        help="output folder (default out/paper_table, git-ignored)")
    parser.add_argument("--quick", action="store_true", help="the short run (walk + cartwheel, 2 s, default variant)")
    parser.add_argument("--motions", default=str(SHARED / "motions"), help="BVH folder (default ../shared/data/motions)")
    parser.add_argument("--model", default=str(SHARED / "models" / "anny_neutral.glb"), help="tracked subject")
    parser.add_argument("--mismatched-model", default=str(SHARED / "models" / "anny_female_short.glb"),
                        help="subject of the mismatched-model takes")
    args, passthrough = parser.parse_known_args()
    from skintrack.cli import main as skintrack_main

    argv = ["bench", "--motions", args.motions, "--model", args.model, "--mismatched-model", args.mismatched_model,
            "-o", args.out]
    argv += ["--quick"] if args.quick else ["--ablations", "--robustness", "--beyond"]
    code = skintrack_main(argv + passthrough)
    md = Path(args.out) / "bench.md"
    if code == 0 and md.exists():
        print(md.read_text(encoding="utf-8"))
    return code


if __name__ == "__main__":
    sys.exit(main())
