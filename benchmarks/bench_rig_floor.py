"""How closely a DoF spec can follow a take's true motion: python benchmarks/bench_rig_floor.py TAKE [TAKE ...]
    --model MODEL.glb [--rig SPEC ...]

No image is involved. Each frame's pose of the reduced rig is fitted directly to the ground-truth joints
(`TAKE_gt.npz` beside the take folder: `bone_heads_world` of the full 104-bone rig; the take's init.json places
the model), by bounded least squares on the joint positions, from the last frame's fit and from the rest pose,
keeping the better. The scored joints are the heads of the bones the paper's 46-DoF spec tracks (the same 22
for every spec compared, so the figures compare). What remains is the rig's own error: no tracker can do better
than it on that take with that spec. Prints, per take and spec, the mean joint error over all frames and over
the clip's frames (from `--clip-start`, 25 in the shared takes: 10 rest and 15 blend frames), and the joints
with the largest errors there.

    python benchmarks/bench_rig_floor.py ../shared/data/takes/walk_131_01 --model ../shared/data/models/anny_neutral.glb \
        --rig anny_46dof anny_48dof anny_59dof
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def fit_frames(model, joints_model: np.ndarray, bones: list[str]) -> np.ndarray:
    """(F, J) float64 joint errors (metres) of the best pose per frame.

    Args:
        model: the `BodyModel` (rig reduced by its spec).
        joints_model: (F, J, 3) float64 the true joints `bones` in the model frame, metres.
        bones: the J bone names scored (each a bone of the reduced rig).
    """
    from scipy.optimize import least_squares

    rows = [model.bone_names.index(b) for b in bones]
    lo, hi = model.lower, model.upper
    inside = lambda x: np.clip(x, lo + 1e-9, hi - 1e-9)  # a strict interior start, as "trf" needs
    last = np.zeros(model.n_dofs)
    errors = []
    for target in joints_model:
        def residuals(x, target=target):
            return (model.joints_and_jacobian(x)[0][rows] - target).reshape(-1)

        def jacobian(x):
            return model.joints_and_jacobian(x)[1][rows].reshape(-1, model.n_dofs)

        fits = [least_squares(residuals, inside(start), jac=jacobian, bounds=(lo, hi), method="trf", max_nfev=300)
                for start in (last, np.zeros(model.n_dofs))]
        best = min(fits, key=lambda r: r.cost)
        last = best.x
        errors.append(np.linalg.norm(residuals(best.x).reshape(-1, 3), axis=1))
    return np.asarray(errors)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("takes", nargs="+", type=Path, help="take folders with init.json and TAKE_gt.npz beside them")
    p.add_argument("--model", required=True, help="the subject's glTF model")
    p.add_argument("--rig", nargs="+", default=["anny_46dof", "anny_48dof"],
                   help="DoF specs to compare (paths or packaged names; default: anny_46dof anny_48dof)")
    p.add_argument("--clip-start", type=int, default=25, help="first frame of the clip (after rest and blend)")
    p.add_argument("--worst", type=int, default=5, help="joints listed per spec")
    args = p.parse_args(argv)

    from skintrack.model.load import load_model
    from skintrack.take.init import read_init

    scored = list(load_model(args.model, "anny_46dof").bone_names)
    for take in args.takes:
        gt = np.load(take.parent / f"{take.name}_gt.npz")
        names = [str(n) for n in gt["bone_names"]]
        bones = [b for b in scored if b in names]
        world = gt["bone_heads_world"][:, [names.index(b) for b in bones]].astype(np.float64)
        model_from_world = np.linalg.inv(read_init(take / "init.json").world_from_model)
        joints = world @ model_from_world[:3, :3].T + model_from_world[:3, 3]
        for spec in args.rig:
            e = fit_frames(load_model(args.model, spec), joints, bones) * 1000.0
            clip = e[args.clip_start:]
            worst = np.argsort(-clip.mean(0))[: args.worst]
            print(f"{take.name}  {spec}: {e.mean():.2f} mm all {len(e)} frames, {clip.mean():.2f} mm the clip's; "
                  "worst " + ", ".join(f"{bones[j]} {clip[:, j].mean():.1f}" for j in worst))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
