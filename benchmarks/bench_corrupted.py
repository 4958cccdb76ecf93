"""Robust losses against a corrupted silhouette cue: a second person's shadow in one camera.

A copy of a synthetic take (with gt.npz) is made in which one camera's video shows a dark, soft-edged
person-shaped blob (body and head, 0.9 x the subject's projected height) standing beside the subject
and overlapping its outline, following it through the take. The chroma key takes the blob for
foreground, so that camera's silhouette has a large spurious part attached to the subject. The clean
and the corrupted take are then tracked with each robust loss (l2, huber, cauchy), and MPJPE against
gt.npz is printed for every run, with the PDE of the untouched cameras.

Run: python benchmarks/bench_corrupted.py TAKE --model MODEL.glb [--frames 100] [--camera 01] [--out DIR]
     [--losses l2,huber,cauchy]
e.g. skintrack synth --model anny_neutral.glb --motion cmu_131_01_walk.bvh --seconds 8 -o /tmp/takes/walk8
     python benchmarks/bench_corrupted.py /tmp/takes/walk8 --model ../shared/data/models/anny_neutral.glb
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skintrack.cues.extract import CueConfig  # noqa: E402
from skintrack.cues.silhouette import SilhouetteConfig  # noqa: E402
from skintrack.evaluate.joints import joint_errors  # noqa: E402
from skintrack.take.take import open_take  # noqa: E402
from skintrack.take.video import VideoWriter  # noqa: E402
from skintrack.track.run import run_track  # noqa: E402
from skintrack.track.tracker import TrackConfig  # noqa: E402

SHADOW_BGR = (58, 52, 48)


def draw_shadow(image: np.ndarray, camera, heads_world: np.ndarray, bone_names: list[str]) -> np.ndarray:
    """The frame with a person-shaped dark blob beside the subject (overlapping its outline).

    heads_world: (B, 3) float64 true bone heads at this frame, world frame.
    """
    uv = camera.project(heads_world)
    root = uv[bone_names.index("root")]
    head = uv[bone_names.index("head")]
    feet = [uv[i] for i, n in enumerate(bone_names) if n.startswith("toe")]
    bottom = max(f[1] for f in feet) if feet else root[1] + (root[1] - head[1])
    height = max(bottom - head[1], 20.0) * 1.1
    width = 0.28 * height
    cx = float(root[0] + 0.22 * height)  # beside the subject, its left part over the subject's outline
    top = bottom - 0.9 * height
    layer = np.zeros(image.shape[:2], np.float32)
    body_c = (int(round(cx)), int(round(top + 0.55 * 0.9 * height)))
    cv2.ellipse(layer, body_c, (int(width / 2), int(0.42 * 0.9 * height)), 0, 0, 360, 1.0, -1)
    head_r = int(0.07 * height)
    cv2.circle(layer, (int(round(cx)), int(round(top + head_r))), head_r, 1.0, -1)
    layer = cv2.GaussianBlur(layer, (0, 0), 2.0)[..., None]
    out = image.astype(np.float32) * (1.0 - layer) + np.array(SHADOW_BGR, np.float32) * layer
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def corrupt_take(src: Path, dst: Path, camera_name: str) -> Path:
    """Copy `src` to `dst` with `camera_name`'s video carrying the shadow; other videos are linked."""
    take = open_take(src)
    if camera_name not in take.camera_names:
        sys.exit(f"bench_corrupted: error: {src}: no camera {camera_name!r} (has {', '.join(take.camera_names)})")
    gt = np.load(src / "gt.npz")
    bone_names = [str(b) for b in gt["bone_names"]]
    done = dst / "videos" / f"{camera_name}.mp4"
    if done.exists() and done.stat().st_mtime > (src / "videos" / f"{camera_name}.mp4").stat().st_mtime:
        return dst  # made by an earlier run from the same source
    if dst.exists():
        shutil.rmtree(dst)
    (dst / "videos").mkdir(parents=True)
    for name in ("intri.yml", "extri.yml", "init.json", "gt.npz", "take.json"):
        if (src / name).exists():
            shutil.copy2(src / name, dst / name)
    c = take.camera_names.index(camera_name)
    for name in take.camera_names:
        if name != camera_name:
            (dst / "videos" / f"{name}.mp4").symlink_to((src / "videos" / f"{name}.mp4").resolve())
    with VideoWriter(dst / "videos" / f"{camera_name}.mp4", take.fps) as writer:
        for tf in take.frames(masks=False):
            writer.write(draw_shadow(tf.images[c], take.cameras[c], gt["bone_heads_world"][tf.index], bone_names))
    return dst


def score(take_dir: Path, out: Path, skip_camera: str) -> dict:
    """MPJPE (mm) of a finished run against gt.npz, and the mean PDE of the cameras but `skip_camera`."""
    m = np.load(out / "motion.npz")
    g = np.load(take_dir / "gt.npz")
    f = m["frame_indices"]
    errors = joint_errors(tuple(str(b) for b in m["bone_names"]), m["bone_heads_world"],
                          tuple(str(b) for b in g["bone_names"]), g["bone_heads_world"][f])
    err = errors.per_frame * 1e3
    cams = [str(c) for c in m["camera_names"]]
    keep = [k for k, c in enumerate(cams) if c != skip_camera]
    d = json.loads((out / "diagnostics.json").read_text())
    return {"mpjpe_mm": float(err.mean()), "p95_mm": float(np.percentile(err, 95)), "max_mm": float(err.max()),
            "pde_other_cameras": float(np.nanmean(m["pde"][:, keep])), "recovered": d["frames_recovered"],
            "lost_frames": len(errors.lost_frames)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("take", type=Path, help="synthetic take folder with gt.npz")
    ap.add_argument("--model", required=True, help="the take's model (.glb or builtin)")
    ap.add_argument("--frames", type=int, default=100, help="frames to track from frame 0 (default 100)")
    ap.add_argument("--camera", default="01", help="the camera that sees the shadow (default 01)")
    ap.add_argument("--losses", default="l2,huber,cauchy,huber+consistent",
                    help="robust losses to compare; '+consistent' adds multi-view consistent silhouettes")
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_corrupted"), help="work folder")
    args = ap.parse_args()
    if not (args.take / "gt.npz").exists():
        sys.exit(f"bench_corrupted: error: {args.take}: no gt.npz (a synthetic take is needed)")
    corrupted = corrupt_take(args.take, args.out / "take_corrupted", args.camera)
    frame = min(60, args.frames - 1)
    tf = next(open_take(corrupted).frames(frame, frame + 1, masks=False))
    cv2.imwrite(str(args.out / f"corrupted_{args.camera}_frame{frame}.png"),
                tf.images[open_take(corrupted).camera_names.index(args.camera)])
    base = TrackConfig(cues=dataclasses.replace(CueConfig(), silhouette=dataclasses.replace(
        SilhouetteConfig(), method="chroma")))
    rows = []
    for kind, take_dir in (("clean", args.take), ("shadow", corrupted)):
        for name in args.losses.split(","):
            loss, _, extra = name.partition("+")
            cfg = dataclasses.replace(base, solver=dataclasses.replace(base.solver, robust_loss=loss),
                                      consistent_silhouettes=extra == "consistent")
            out = args.out / "runs" / f"{kind}_{name}"
            if out.exists():
                shutil.rmtree(out)
            t = time.perf_counter()
            run_track(take_dir, args.model, out, config=cfg, stop=args.frames, exports=(), progress=False)
            r = score(take_dir, out, args.camera)
            r.update(take=kind, loss=name, seconds=time.perf_counter() - t)
            rows.append(r)
            print(f"{kind:7s} {name:17s} MPJPE {r['mpjpe_mm']:6.1f} mm  p95 {r['p95_mm']:6.1f}  max {r['max_mm']:6.1f}  "
                  f"PDE other cameras {r['pde_other_cameras']:5.2f} %  recovered {r['recovered']}  "
                  f"lost {r['lost_frames']}  ({r['seconds']:.0f} s)", flush=True)
    (args.out / "results.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
