"""Camera synchronisation (`skintrack take sync`): random offsets applied to random cameras, found again.

Each take's body keypoints are detected once in every frame of every camera (each camera followed by
its own person tracker, `take_keypoints`); a case then drops the first `o` frames of some cameras
(0-8 each, random cameras, the arrays sliced as a shorter video would give them) and asks
`estimate_offsets` for the offsets from the untouched reading. A case is exact when every camera's
offset is the one the drop implies plus the take's own (0 on renders; the real take's cam03 is 3).

With `--cues silhouettes` the same is done with the silhouettes' epipolar tangents (keyed takes: a
chroma key, plate or masks), over a window of `--window` frames from the start (default the whole take).

Run: python benchmarks/bench_sync.py [--cues keypoints|silhouettes] [--window F] [--cases 20] [--seed 0]
     [--max-offset 8] TAKE [TAKE ...]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skintrack.cues.person import KEYPOINT_NAMES  # noqa: E402
from skintrack.take.sync import (estimate_offsets, estimate_offsets_from_tangents, sync_cues_for_take,  # noqa: E402
                                 take_keypoints, take_tangents)
from skintrack.take.take import open_take  # noqa: E402
from skintrack.track.keypoint_start import KEYPOINT_BONES  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("takes", nargs="+", help="take folders")
    parser.add_argument("--cases", type=int, default=20, help="cases in all, spread over the takes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-offset", type=int, default=8)
    parser.add_argument("--cues", choices=("keypoints", "silhouettes"), default="keypoints")
    parser.add_argument("--window", type=int, default=None, help="frames from the start (default all)")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    limbs = [KEYPOINT_NAMES.index(n) for n in KEYPOINT_BONES]
    data = []
    for path in args.takes:
        take = open_take(path, truncate=True)
        t0 = time.perf_counter()
        n = take.n_frames if args.window is None else min(take.n_frames, args.window + args.max_offset)
        if args.cues == "keypoints":
            kp, vis = take_keypoints(take, 0, n)
            cues = (kp[:, :, limbs], vis[:, :, limbs])
        else:
            cues = (take_tangents(take, 0, n, sync_cues_for_take(take, "silhouettes")[1]).transpose(1, 0, 2, 3, 4),)
        base = offsets_of(take, cues, [0] * len(take.cameras), args.max_offset)
        label = Path(path).name if Path(path).name != "exact" else Path(path).parent.name
        data.append((label, take, cues, np.array([r.offset for r in base])))
        print(f"{label}: {take.n_frames} frames at {take.fps:g} fps, cues in "
              f"{time.perf_counter() - t0:.1f} s ({args.cues}); offsets as found {base_offsets(base)}", flush=True)
    print("| case | take | frames dropped per camera | expected | found | exact |")
    print("|---|---|---|---|---|---|")
    exact = 0
    for case in range(args.cases):
        name, take, cues, base = data[case % len(data)]
        C, n = cues[0].shape[:2]
        drop = np.zeros(C, dtype=np.int64)
        chosen = rng.choice(C, size=int(rng.integers(1, C)), replace=False)
        drop[chosen] = rng.integers(0, args.max_offset + 1, size=len(chosen))
        F = n - int(drop.max()) if args.window is None else min(args.window, n - int(drop.max()))
        cut = tuple(np.stack([x[c, drop[c]:drop[c] + F] for c in range(C)]) for x in cues)
        found = np.array([r.offset for r in offsets_of(take, cut, [0] * C, args.max_offset)])
        # Dropping o frames of a camera makes it start o frames later: the others move by o relative to it.
        expected = base - drop
        expected -= expected.min()
        ok = bool(np.array_equal(found, expected))
        exact += ok
        print(f"| {case + 1} | {name} | {drop.tolist()} | {expected.tolist()} | {found.tolist()} | "
              f"{'yes' if ok else '**no**'} |", flush=True)
    print(f"\n{exact} of {args.cases} cases exact")
    return 0


def offsets_of(take, cues: tuple, current, max_offset: int):
    """`estimate_offsets` on (C, F, K, 2) keypoints and (C, F, K) visibility, or the tangents' estimate on
    (C, F, C, 2, 3) tangents (camera first, so both slice alike)."""
    if len(cues) == 2:
        return estimate_offsets(take.cameras, take.camera_names, current, cues[0], cues[1], max_offset)
    return estimate_offsets_from_tangents(take.cameras, take.camera_names, current, cues[0].transpose(1, 0, 2, 3, 4),
                                          max_offset)


def base_offsets(results) -> str:
    return ", ".join(f"{r.camera} {r.offset}" for r in results)


if __name__ == "__main__":
    sys.exit(main())
