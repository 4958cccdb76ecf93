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


def measure(take, n_frames: int, parallel: bool) -> tuple[float, float]:
    """(camera-frames per wall-clock second, camera-frames per CPU second of this process)."""
    t0, c0 = time.perf_counter(), time.process_time()
    count = 0
    for frame in take.frames(0, n_frames, parallel=parallel):
        count += len(frame.images)
    return count / (time.perf_counter() - t0), count / (time.process_time() - c0)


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
    print(f"load average {os.getloadavg()[0]:.1f}: wall-clock rates are shared with other processes; the CPU "
          "rate x 2 is what 2 otherwise idle cores would reach")
    for parallel in (True, False):
        runs = [measure(take, n, parallel) for _ in range(args.repeats)]
        wall = [r[0] for r in runs]
        cpu = statistics.median(r[1] for r in runs)
        mode = "parallel (thread per camera)" if parallel else "sequential (one thread)"
        print(f"{mode:30s} median {statistics.median(wall):7.1f} camera-frames/s wall "
              f"(runs: {', '.join(f'{r:.1f}' for r in wall)}); {cpu:.1f} per CPU-second, "
              f"x2 cores = {2 * cpu:.1f}")


if __name__ == "__main__":
    main()
