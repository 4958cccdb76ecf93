"""Camera synchronisation (`skintrack take sync`): random offsets applied to random cameras, found again.

Each take's body keypoints are detected once in every frame of every camera (each camera followed by
its own person tracker, `take_keypoints`); a case then drops the first `o` frames of some cameras
(0-8 each, random cameras, the arrays sliced as a shorter video would give them) and asks
`estimate_offsets` for the offsets from the untouched reading. A case is exact when every camera's
offset is the one the drop implies plus the take's own (0 on renders; the real take's cam03 is 3).

Run: python benchmarks/bench_sync.py [--cases 20] [--seed 0] [--max-offset 8] TAKE [TAKE ...]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skintrack.cues.person import KEYPOINT_NAMES  # noqa: E402
from skintrack.take.sync import estimate_offsets, take_keypoints  # noqa: E402
from skintrack.take.take import open_take  # noqa: E402
from skintrack.track.keypoint_start import KEYPOINT_BONES  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("takes", nargs="+", help="take folders")
    parser.add_argument("--cases", type=int, default=20, help="cases in all, spread over the takes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-offset", type=int, default=8)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    limbs = [KEYPOINT_NAMES.index(n) for n in KEYPOINT_BONES]
    data = []
    for path in args.takes:
        take = open_take(path, truncate=True)
        t0 = time.perf_counter()
        kp, vis = take_keypoints(take, 0, take.n_frames)
        base = estimate_offsets(take.cameras, take.camera_names, [0] * len(take.cameras), kp[:, :, limbs],
                                vis[:, :, limbs], args.max_offset)
        label = Path(path).name if Path(path).name != "exact" else Path(path).parent.name
        data.append((label, take, kp[:, :, limbs], vis[:, :, limbs], np.array([r.offset for r in base])))
        print(f"{label}: {take.n_frames} frames at {take.fps:g} fps, keypoints in "
              f"{time.perf_counter() - t0:.1f} s; offsets as found {base_offsets(base)}", flush=True)
    print("| case | take | frames dropped per camera | expected | found | exact |")
    print("|---|---|---|---|---|---|")
    exact = 0
    for case in range(args.cases):
        name, take, kp, vis, base = data[case % len(data)]
        C = kp.shape[0]
        drop = np.zeros(C, dtype=np.int64)
        chosen = rng.choice(C, size=int(rng.integers(1, C)), replace=False)
        drop[chosen] = rng.integers(0, args.max_offset + 1, size=len(chosen))
        F = kp.shape[1] - int(drop.max())
        k = np.stack([kp[c, drop[c]:drop[c] + F] for c in range(C)])
        v = np.stack([vis[c, drop[c]:drop[c] + F] for c in range(C)])
        found = np.array([r.offset for r in estimate_offsets(take.cameras, take.camera_names, [0] * C, k, v,
                                                              args.max_offset)])
        # Dropping o frames of a camera makes it start o frames later: the others move by o relative to it.
        expected = base - drop
        expected -= expected.min()
        ok = bool(np.array_equal(found, expected))
        exact += ok
        print(f"| {case + 1} | {name} | {drop.tolist()} | {expected.tolist()} | {found.tolist()} | "
              f"{'yes' if ok else '**no**'} |", flush=True)
    print(f"\n{exact} of {args.cases} cases exact")
    return 0


def base_offsets(results) -> str:
    return ", ".join(f"{r.camera} {r.offset}" for r in results)


if __name__ == "__main__":
    sys.exit(main())
