"""Automatic initialisation: success rate and time over random placements, printing medians.

For N random placements (position within +-1.2 m x +-0.8 m of the room centre, heading uniform in
[0, 2 pi)) of the built-in subject and of Anny (shared data, skipped when absent), the rest pose is
rendered at the placement (exact silhouettes, paper rig at half size) and `auto_initialise` places the
model again. Success: root position error < 5 cm, rotation error < 10 degrees, MPJPE < 30 mm.
Optionally also one synthetic take (its init.json is the truth).

Run: python benchmarks/bench_autoinit.py [--n 10] [--seed 0] [--take /tmp/takes_ai/walk1 --take-model builtin]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skintrack.model.load import load_model  # noqa: E402
from skintrack.synth.rigs import paper_rig  # noqa: E402
from skintrack.track.autoinit import auto_initialise, auto_initialise_take, upright_placement  # noqa: E402
from skintrack.track.views import render_views  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
UP = np.array([0.0, 0.0, 1.0])


def errors(model, W_true: np.ndarray, W_est: np.ndarray) -> tuple[float, float, float]:
    """(root error m, rotation error deg, MPJPE m) of the rest pose placed by W_est against W_true."""
    J = model.pose(np.zeros(model.n_dofs)).joints
    jt = J @ W_true[:3, :3].T + W_true[:3, 3]
    je = J @ W_est[:3, :3].T + W_est[:3, 3]
    Rd = W_est[:3, :3].T @ W_true[:3, :3]
    angle = float(np.degrees(np.arccos(np.clip((np.trace(Rd) - 1.0) / 2.0, -1.0, 1.0))))
    return float(np.linalg.norm(jt[0] - je[0])), angle, float(np.linalg.norm(jt - je, axis=1).mean())


def success(e: tuple[float, float, float]) -> bool:
    return e[0] < 0.05 and e[1] < 10.0 and e[2] < 0.030


def run_model(name: str, model, n: int, seed: int) -> None:
    cams = paper_rig(0.5)
    rng = np.random.default_rng(seed)
    times, errs = [], []
    for _ in range(n):
        pos = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-0.8, 0.8), 0.0])
        W = upright_placement(model, UP, rng.uniform(0.0, 2.0 * np.pi), pos, 0.0)
        masks = [v.mask() for v in render_views(model, np.zeros(model.n_dofs), W, cams)]
        t = time.perf_counter()
        result = auto_initialise(model, cams, masks)
        times.append(time.perf_counter() - t)
        errs.append(errors(model, W, result.world_from_model))
    ok = sum(success(e) for e in errs)
    e = np.array(errs)
    print(f"{name}: success {ok}/{n} ({100.0 * ok / n:.0f}%), median root {1000 * np.median(e[:, 0]):.1f} mm, "
          f"rotation {np.median(e[:, 1]):.2f} deg, MPJPE {1000 * np.median(e[:, 2]):.1f} mm (worst "
          f"{1000 * e[:, 2].max():.1f} mm); {statistics.median(times):.1f} s per initialisation (median)")


def run_take(path: str, model_name: str) -> None:
    from skintrack.take.take import open_take

    take = open_take(path)
    model = load_model(model_name)
    t = time.perf_counter()
    result = auto_initialise_take(take, model)
    seconds = time.perf_counter() - t
    e = errors(model, take.init.world_from_model, result.world_from_model)
    print(f"take {path}: root {1000 * e[0]:.1f} mm, rotation {e[1]:.2f} deg, MPJPE {1000 * e[2]:.1f} mm, "
          f"PDE {result.mean_pde:.1f}%, {seconds:.1f} s (with cue extraction); success {success(e)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10, help="random placements per model (default: 10)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the placements (default: 0)")
    ap.add_argument("--take", default=None, help="also place the subject of this take (init.json is the truth)")
    ap.add_argument("--take-model", default="builtin", help="the take's model (default: builtin)")
    args = ap.parse_args()
    run_model("builtin", load_model("builtin"), args.n, args.seed)
    anny = SHARED / "models" / "anny_neutral.glb"
    if anny.exists():
        run_model("anny_neutral", load_model(anny), args.n, args.seed)
    else:
        print(f"anny_neutral: skipped ({anny} is missing)")
    if args.take:
        run_take(args.take, args.take_model)


if __name__ == "__main__":
    main()
