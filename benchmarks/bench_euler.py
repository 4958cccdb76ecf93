"""Euler-angle conversion timings for the BVH export: python benchmarks/bench_euler.py [--baseline OLD.py]

A long take's worth of rotations, 2000 frames x 104 bones (the full Anny rig), random but smooth in time:
prints the median of 5 timeit runs of `euler_from_matrix` on all of them at once and of `continuous_euler`
called once per bone (as `skintrack.export.bvh` does). `--baseline` times another version of the module
as well (for instance ``git show REV:skintrack/export/euler.py > /tmp/old_euler.py``), on the same data.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def rotations(n_frames: int, n_bones: int, seed: int = 0) -> np.ndarray:
    """(F, B, 3, 3) float64 rotations: per bone a random axis-angle path, smooth in time, several turns."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_frames)[:, None, None]
    start = rng.normal(size=(1, n_bones, 3))
    speed = rng.normal(scale=4.0, size=(1, n_bones, 3))
    rotvec = start + speed * t + 0.3 * np.sin(20.0 * t + rng.uniform(0, 6, (1, n_bones, 3)))
    return Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(n_frames, n_bones, 3, 3)


def median_seconds(fn, repeats: int = 5) -> float:
    return statistics.median(timeit.repeat(fn, number=1, repeat=repeats))


def measure(module, R: np.ndarray, order: str) -> tuple[float, float]:
    """(seconds for euler_from_matrix on all of R, seconds for continuous_euler bone by bone)."""
    t_direct = median_seconds(lambda: module.euler_from_matrix(R, order))
    t_cont = median_seconds(lambda: [module.continuous_euler(R[:, b], order) for b in range(R.shape[1])])
    return t_direct, t_cont


def load_module(path: Path):
    spec = importlib.util.spec_from_file_location("euler_baseline", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, default=None, help="another euler.py to time on the same data")
    parser.add_argument("--frames", type=int, default=2000, help="frames (default 2000)")
    parser.add_argument("--bones", type=int, default=104, help="bones (default 104, the full Anny rig)")
    parser.add_argument("--order", default="ZYX", help="rotation order (default ZYX, the BVH export's)")
    args = parser.parse_args()

    from skintrack.export import euler

    R = rotations(args.frames, args.bones)
    rows = [("skintrack.export.euler", euler)]
    if args.baseline is not None:
        rows.append((str(args.baseline), load_module(args.baseline)))
    print(f"{args.frames} frames x {args.bones} bones, order {args.order}, median of 5 (seconds)")
    for name, module in rows:
        t_direct, t_cont = measure(module, R, args.order)
        print(f"  {name}: euler_from_matrix {t_direct:.4f}  continuous_euler (per bone) {t_cont:.4f}")


if __name__ == "__main__":
    main()
