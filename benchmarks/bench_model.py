"""Posing and Jacobian timings of the skinned body model.

    python benchmarks/bench_model.py [MODEL.glb] [--repeats N] [--vertices N]

Default model: ../shared/data/models/anny_neutral.glb (14,898 vertices, 46 DoF). Prints medians over
repeats (random poses inside the limits) of:
  * pose: all vertices and bone frames at one pose            target <= 2 ms
  * vertices_and_jacobian: N = 2,000 vertices x 46 DoF        target <= 5 ms
  * joints_and_jacobian: 22 joints x 46 DoF
  * batched pose of 100 frames (per frame)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing

from skintrack.model.load import load_model  # noqa: E402

DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "shared" / "data" / "models" / "anny_neutral.glb"


def median_ms(fn, thetas) -> float:
    fn(thetas[0])  # warm-up (numba compilation / cache load)
    times = []
    for th in thetas:
        t0 = time.perf_counter()
        fn(th)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", nargs="?", default=str(DEFAULT_MODEL), help="skinned glTF model (default: Anny neutral)")
    parser.add_argument("--repeats", type=int, default=200, help="timed calls per measurement (default 200)")
    parser.add_argument("--vertices", type=int, default=2000, help="vertices in the Jacobian call (default 2000)")
    args = parser.parse_args(argv)

    model = load_model(args.model)
    rng = np.random.default_rng(0)
    thetas = rng.uniform(model.lower, model.upper, size=(args.repeats, model.n_dofs)) * 0.3
    ids = rng.choice(model.n_vertices, min(args.vertices, model.n_vertices), replace=False)
    print(f"model: {args.model}: {model.n_vertices} vertices, {model.n_bones} bones, {model.n_dofs} DoF")
    print(f"pose (all vertices):                 {median_ms(model.pose, thetas):7.3f} ms   (target <= 2 ms)")
    t = median_ms(lambda th: model.vertices_and_jacobian(th, ids), thetas)
    print(f"vertices_and_jacobian ({len(ids)} x {model.n_dofs}):   {t:7.3f} ms   (target <= 5 ms)")
    print(f"joints_and_jacobian:                 {median_ms(model.joints_and_jacobian, thetas):7.3f} ms")
    batch = thetas[:100]
    t = median_ms(lambda _: model.pose(batch), thetas[: max(args.repeats // 20, 3)])
    print(f"pose, batch of {len(batch)} frames (per frame): {t / len(batch):7.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
