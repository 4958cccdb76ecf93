"""Export and evaluation timings on the Anny model (shared data): python benchmarks/bench_export_eval.py

Prints medians over a few repeats: BVH, glb, CSV and TRC export of a 130-frame motion, and the
per-frame cost of re-measuring PDE on the shared sample take (4 cameras, 1034x778).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SHARED = ROOT.parent / "shared" / "data"


def median_time(fn, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    from skintrack.evaluate.capture import measure_silhouettes
    from skintrack.export import FORMATS, export_motion
    from skintrack.export.motion import read_motion
    from skintrack.io_utils import save_npz_atomic
    from skintrack.model.load import load_model
    from skintrack.take.take import open_take

    glb = SHARED / "models" / "anny_neutral.glb"
    take_dir = SHARED / "takes" / "walk_131_01"
    model = load_model(glb)
    take = open_take(take_dir)
    wfm = take.init.world_from_model
    F = 130
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, F)[:, None]
    theta = np.clip(0.4 * np.sin(2 * np.pi * (rng.uniform(0.5, 2, model.n_dofs) * t + rng.uniform(0, 1, model.n_dofs))),
                    model.lower, model.upper)
    theta[:, :6] = 0.0
    with tempfile.TemporaryDirectory() as d:
        out = Path(d)
        heads = model.bone_transforms(theta)[0][..., :3, 3] @ wfm[:3, :3].T + wfm[:3, 3]
        save_npz_atomic(out / "motion.npz", bone_names=np.array(model.bone_names), bone_heads_world=heads,
                        theta=theta, dof_names=np.array(model.dof_names), fps=np.float64(21.0),
                        pde=np.full((F, 4), np.nan), world_from_model=wfm, model=np.array(str(glb)),
                        spec=np.array(""), take=np.array(str(take_dir)))
        motion = read_motion(out)
        for fmt in ("bvh", "glb", "csv", "trc"):
            s = median_time(lambda: export_motion(out, fmt, motion=motion, model=model))
            size = (out / FORMATS[fmt]).stat().st_size
            print(f"export {fmt}: {F} frames {1000 * s:.0f} ms (median of 3), {size / 1e6:.2f} MB")
        n = 12
        short = out / "short"
        short.mkdir()
        save_npz_atomic(short / "motion.npz", bone_names=np.array(model.bone_names), bone_heads_world=heads[:n],
                        theta=theta[:n], dof_names=np.array(model.dof_names), fps=np.float64(21.0),
                        pde=np.full((n, 4), np.nan), world_from_model=wfm, model=np.array(str(glb)),
                        spec=np.array(""), take=np.array(str(take_dir)))
        m = read_motion(short)
        measure_silhouettes(m, model, take, stride=n)  # warm-up (numba, decoders)
        base = median_time(lambda: measure_silhouettes(m, model, take, stride=n))
        full = median_time(lambda: measure_silhouettes(m, model, take, stride=1))
        print(f"eval PDE re-measure of {n} frames: {full:.1f} s; with 1 frame measured: {base:.1f} s "
              f"(decoding + background models); so about {1000 * (full - base) / (n - 1):.0f} ms per measured "
              "frame (4 cameras: pose, rasterise, observed silhouette)")


if __name__ == "__main__":
    main()
