"""Peak memory of `skintrack track` against the take's length.

A take is stretched by playing it forwards, backwards, forwards, ... (no jump where it turns) to the
lengths asked for, written as an EasyMocap folder beside the original's calibration and init.json; each
is tracked by `skintrack track` in its own process, whose peak resident set size is read from the
kernel when it ends (`os.wait4`). Memory that grows with the take shows as a peak that grows with the
length.

Run: python benchmarks/bench_memory.py TAKE --model MODEL [--frames 130,390] [--out DIR] [--keep]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skintrack.take import VideoWriter  # noqa: E402
from skintrack.take.take import open_take  # noqa: E402


def ping_pong(n_source: int, n_frames: int) -> list[int]:
    """Source frame indices 0, 1, ..., n-1, n-2, ..., 0, 1, ... for `n_frames` frames."""
    period = 2 * (n_source - 1)
    return [k if k < n_source else period - k for k in (i % period for i in range(n_frames))]


def stretched_take(source: Path, out: Path, n_frames: int) -> Path:
    """`source` (an EasyMocap folder) played back and forth to `n_frames` frames, written to `out`."""
    take = open_take(source)
    out.mkdir(parents=True, exist_ok=True)
    for name in ("intri.yml", "extri.yml", "init.json"):
        if (source / name).exists():
            shutil.copy(source / name, out / name)
    order = ping_pong(take.n_frames, n_frames)
    for c, cam in enumerate(take.camera_names):
        frames = [f.images[c] for f in take.frames(0, take.n_frames, masks=False)]
        with VideoWriter(out / "videos" / f"{cam}.mp4", take.fps, crf=18, preset="ultrafast") as w:
            for i in order:
                w.write(frames[i])
        del frames
    return out


def tracked_peak(take: Path, model: str, out: Path) -> tuple[float, float, int]:
    """(peak RSS MB, wall seconds, exit code) of `skintrack track TAKE --model MODEL -o OUT`."""
    cmd = [sys.executable, "-m", "skintrack.cli", "-q", "track", str(take), "--model", model, "-o", str(out),
           "--no-progress"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return usage.ru_maxrss / 1024.0, time.perf_counter() - t0, proc.returncode


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("take", type=Path, help="an EasyMocap take folder (with init.json)")
    parser.add_argument("--model", required=True, help="the subject's glTF model")
    parser.add_argument("--frames", default="", help="comma-separated lengths (default: 1 and 3 times the take)")
    parser.add_argument("--out", type=Path, default=Path("bench-memory"), help="work folder (default %(default)s)")
    parser.add_argument("--keep", action="store_true", help="keep the stretched takes")
    args = parser.parse_args()
    n = open_take(args.take).n_frames
    lengths = [int(x) for x in args.frames.split(",") if x.strip()] or [n, 3 * n]
    print("| frames | peak RSS | wall | frames/s | exit |")
    print("|---|---|---|---|---|")
    rows = []
    for length in lengths:
        take = args.out / f"take_{length}"
        if not (take / "videos").exists():
            t0 = time.perf_counter()
            stretched_take(args.take, take, length)
            print(f"  (wrote {take} in {time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
        peak, wall, code = tracked_peak(take, args.model, args.out / f"run_{length}")
        rows.append((length, peak))
        print(f"| {length} | {peak:.0f} MB | {wall:.0f} s | {length / wall:.2f} | {code} |", flush=True)
        if not args.keep:
            shutil.rmtree(take, ignore_errors=True)
    if len(rows) > 1:
        base = rows[0][1]
        print("\n" + ", ".join(f"{length} frames: {peak / base:.3f} x the peak at {rows[0][0]}" for length, peak in rows[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
