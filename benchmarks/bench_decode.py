"""Decoding throughput of a take: camera-frames per second through `Take.frames`.

    python benchmarks/bench_decode.py [TAKE] [--repeats N] [--frames N]

Default take: ../shared/data/takes/walk_131_01 (4 x 1034x778 H.264). Prints the median over repeats for
parallel decoding (one thread per camera + FFmpeg threads) and for decoding all cameras in one thread.
Target: >= 100 camera-frames/s on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from skintrack.take import open_take  # noqa: E402

DEFAULT_TAKE = Path(__file__).resolve().parents[2] / "shared" / "data" / "takes" / "walk_131_01"


def measure(take, n_frames: int, parallel: bool) -> float:
    t0 = time.perf_counter()
    count = 0
    for frame in take.frames(0, n_frames, parallel=parallel):
        count += len(frame.images)
    return count / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("take", nargs="?", default=str(DEFAULT_TAKE), help="take folder")
    parser.add_argument("--repeats", type=int, default=3, help="runs per mode (median reported)")
    parser.add_argument("--frames", type=int, default=None, help="frames per run (default: all)")
    args = parser.parse_args()
    take = open_take(args.take)
    n = take.n_frames if args.frames is None else min(args.frames, take.n_frames)
    w, h = take.image_sizes[0]
    print(f"take {take.path}: {len(take.cameras)} cameras {w}x{h}, {n} frames, {os.cpu_count()} CPUs")
    for parallel in (True, False):
        rates = [measure(take, n, parallel) for _ in range(args.repeats)]
        mode = "parallel (thread per camera)" if parallel else "sequential (one thread)"
        print(f"{mode:30s} median {statistics.median(rates):7.1f} camera-frames/s "
              f"(runs: {', '.join(f'{r:.1f}' for r in rates)})")


if __name__ == "__main__":
    main()
