"""A second person walks through the views: does the person-silhouette track stay on its subject?

A copy of a take (default: the shared walk_131_01, with its ground truth) gets a distractor composited
into some of its cameras: a real man cut out of the shared real take (frames of cam02, his person
mask from `skintrack.cues.person`), scaled to the subject's size in that view and walking across it
from one side to the other during the clip, in front of the subject where their paths cross. Both the
clean and the composited take are then tracked with `--silhouettes-from person` and scored against
the ground truth (MPJPE, lost frames), which the distractor does not change.

Run: python benchmarks/bench_distractor.py [--take TAKE --gt GT.npz] [--cameras 01,02] [-o OUT]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skintrack.cues.person import PersonSegmenter  # noqa: E402
from skintrack.take.take import open_take  # noqa: E402
from skintrack.take.video import VideoWriter  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def sprites(n: int) -> list[np.ndarray]:
    """n (h, w, 4) uint8 BGRA cut-outs of the real take's man walking (cam02, his person mask)."""
    take = open_take(SHARED / "real" / "pose2sim_single")
    person = PersonSegmenter()
    out = []
    for frame in take.frames(0, min(n, take.n_frames), masks=False):
        image = frame.images[1]
        mask = person(image).mask
        x, y, w, h = cv2.boundingRect(mask)
        out.append(np.dstack([image[y:y + h, x:x + w], mask[y:y + h, x:x + w]]))
    return out


def composite(take_dir: Path, out_dir: Path, cameras: list[str], start: int, frames: int) -> None:
    """Copy `take_dir` to `out_dir` with the distractor walking across `cameras` in frames [start, start + frames)."""
    shutil.copytree(take_dir, out_dir)
    take = open_take(take_dir)
    cut = sprites(100)
    for c, cam in enumerate(take.cameras):
        if cam.name not in cameras:
            continue
        height = int(0.45 * cam.height)  # about the subject's height in these views
        with VideoWriter(out_dir / "videos" / f"{cam.name}.mp4", take.fps, crf=18) as writer:
            for frame in take.frames(0, take.n_frames, masks=False):
                image = frame.images[c].copy()
                k = frame.index - start
                if 0 <= k < frames:
                    sprite = cut[k % len(cut)]
                    scale = height / sprite.shape[0]
                    sprite = cv2.resize(sprite, (max(1, int(sprite.shape[1] * scale)), height),
                                        interpolation=cv2.INTER_AREA)
                    x0 = int(-sprite.shape[1] + (cam.width + sprite.shape[1]) * k / max(frames - 1, 1))
                    y0 = int(0.62 * cam.height) - height // 2
                    _paste(image, sprite, x0, y0)
                writer.write(image)


def _paste(image: np.ndarray, sprite: np.ndarray, x0: int, y0: int) -> None:
    h, w = sprite.shape[:2]
    H, W = image.shape[:2]
    xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + w, W), min(y0 + h, H)
    if xa >= xb or ya >= yb:
        return
    part = sprite[ya - y0:yb - y0, xa - x0:xb - x0]
    alpha = (part[..., 3:4] > 127).astype(np.float32)
    image[ya:yb, xa:xb] = (alpha * part[..., :3] + (1 - alpha) * image[ya:yb, xa:xb]).astype(np.uint8)


def track_and_score(take: Path, model: Path, gt: Path, out: Path) -> str:
    subprocess.run([sys.executable, "-m", "skintrack.cli", "-q", "track", str(take), "--model", str(model), "-o",
                    str(out), "--silhouettes-from", "person", "--no-progress"], check=True)
    result = subprocess.run([sys.executable, "-m", "skintrack.cli", "-q", "eval", str(out), "--gt", str(gt)],
                            check=True, capture_output=True, text=True)
    return result.stdout


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--take", type=Path, default=SHARED / "takes" / "walk_131_01")
    p.add_argument("--gt", type=Path, default=SHARED / "takes" / "walk_131_01_gt.npz")
    p.add_argument("--model", type=Path, default=SHARED / "models" / "anny_neutral.glb")
    p.add_argument("--cameras", default="01,02", help="cameras the distractor walks through")
    p.add_argument("--start", type=int, default=30, help="first frame with the distractor")
    p.add_argument("--frames", type=int, default=60, help="frames it takes to cross a view")
    p.add_argument("-o", "--out", type=Path, default=Path("out/distractor"))
    args = p.parse_args()
    if args.out.exists():
        shutil.rmtree(args.out)
    args.out.mkdir(parents=True)
    composite(args.take, args.out / "take_distractor", args.cameras.split(","), args.start, args.frames)
    for name, take in (("clean", args.take), ("distractor", args.out / "take_distractor")):
        print(f"## {name}\n{track_and_score(take, args.model, args.gt, args.out / ('track_' + name))}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
