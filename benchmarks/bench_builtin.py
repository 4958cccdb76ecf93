"""Time to build the built-in procedural subject (uncached), by stage, printing medians.

The first call in a process also pays numba's start-up (loading the compiled field kernel from its
cache, or compiling it once); it is reported separately. Run: python benchmarks/bench_builtin.py
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skintrack.model import _builtin_mesh as mesh  # noqa: E402
from skintrack.model import _builtin_shape as shape  # noqa: E402
from skintrack.model import builtin  # noqa: E402


def median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    t = time.perf_counter()
    packed = shape.pack_primitives(shape.body_primitives())
    shape.field_at(packed, np.zeros((1, 3)))
    print(f"numba start-up (first field call): {time.perf_counter() - t:.2f} s")

    for resolution in (builtin.DEFAULT_RESOLUTION, 0.03):
        rig = builtin._build.__wrapped__(1.70, resolution)
        s = median_seconds(lambda: builtin._build.__wrapped__(1.70, resolution), 3)
        print(f"build_builtin_rig(1.70, {resolution}): median {s:.2f} s, {rig.n_vertices} vertices, "
              f"{rig.triangles.shape[0]} triangles")

    cell = builtin.DEFAULT_RESOLUTION
    prims = shape.body_primitives()
    lo = np.min([p.bounds()[0] for p in prims], axis=0) - 3 * cell - 0.03
    hi = np.max([p.bounds()[1] for p in prims], axis=0) + 3 * cell + 0.03
    n = np.ceil((hi - lo) / cell).astype(int) + 1
    grid = np.stack(np.meshgrid(*[lo[i] + cell * np.arange(n[i]) for i in range(3)], indexing="ij"), -1).reshape(-1, 3)
    values = shape.field_at(packed, grid).reshape(tuple(n))
    field_s = median_seconds(lambda: shape.field_at(packed, grid), 3)
    print(f"  field on {grid.shape[0]} grid points: median {field_s:.3f} s")
    fixed = mesh.disambiguate(values)
    print(f"  disambiguate: median {median_seconds(lambda: mesh.disambiguate(values), 3):.3f} s")
    print(f"  surface nets: median {median_seconds(lambda: mesh.surface_nets(fixed, lo, cell), 3):.3f} s")
    v, t = mesh.surface_nets(fixed, lo, cell)
    smooth = lambda: mesh.smooth_on_surface(v, t, lambda p: shape.field_at(packed, p), 0.1 * cell)  # noqa: E731
    print(f"  smoothing + projection ({v.shape[0]} vertices): median {median_seconds(smooth, 3):.3f} s")


if __name__ == "__main__":
    main()
