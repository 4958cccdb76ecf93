"""Chroma-key silhouettes against a synthetic take's true masks: PDE and IoU per camera, and their speed.

The take must have ground-truth masks (`skintrack synth ... --masks` writes mask/<cam>/). The silhouettes
are computed with method "chroma" (with "auto" a take with masks would use its own masks) through
`skintrack.cues.from_take.extractor_for_take`, on `--frames` frames spread over the take. PDE is
|computed XOR true| / |true| in per cent, the tracker's metric with the true mask as the model.

Run: python benchmarks/bench_silhouettes.py TAKE [--frames 8] [--dump DIR]
`--dump DIR` writes per camera the colour-coded error image of the middle sampled frame (white: both,
red: missed subject, green: extra foreground) and an enlarged crop around the subject.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skintrack.cues.extract import CueConfig  # noqa: E402
from skintrack.cues.from_take import extractor_for_take  # noqa: E402
from skintrack.cues.silhouette import SilhouetteConfig, silhouette  # noqa: E402
from skintrack.take.take import open_take  # noqa: E402


def error_image(computed: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR: white where both agree on the subject, red missed, green extra."""
    out = np.zeros(computed.shape + (3,), np.uint8)
    out[computed & truth] = (255, 255, 255)
    out[truth & ~computed] = (0, 0, 255)
    out[computed & ~truth] = (0, 255, 0)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("take", type=Path, help="take folder with mask/<cam>/ ground truth")
    parser.add_argument("--frames", type=int, default=8, help="frames sampled over the take (default: 8)")
    parser.add_argument("--dump", type=Path, default=None, help="folder for error images of the middle frame")
    args = parser.parse_args(argv)
    take = open_take(args.take)
    if not take.has_masks:
        parser.error(f"{args.take} has no mask/<cam>/ ground truth")
    config = CueConfig(silhouette=SilhouetteConfig(method="chroma"), flow=False)
    t0 = time.perf_counter()
    extractor = extractor_for_take(take, config)
    prepare_s = time.perf_counter() - t0
    backgrounds = extractor.backgrounds
    extractor.close()
    n = take.n_frames
    wanted = sorted(set(np.linspace(min(30, n - 1), n - 1, args.frames).round().astype(int).tolist()))
    middle = wanted[len(wanted) // 2]
    n_cams = len(take.cameras)
    pde = [[] for _ in range(n_cams)]
    iou = [[] for _ in range(n_cams)]
    times = []
    for frame in take.frames(wanted[0], wanted[-1] + 1):
        if frame.index not in wanted:
            continue
        for c, (image, truth) in enumerate(zip(frame.images, frame.masks)):
            t = time.perf_counter()
            mask = silhouette(image, backgrounds[c], config.silhouette) != 0
            times.append(time.perf_counter() - t)
            xor = np.count_nonzero(mask ^ truth)
            pde[c].append(100.0 * xor / max(np.count_nonzero(truth), 1))
            iou[c].append(np.count_nonzero(mask & truth) / max(np.count_nonzero(mask | truth), 1))
            if args.dump is not None and frame.index == middle:
                args.dump.mkdir(parents=True, exist_ok=True)
                err = error_image(mask, truth)
                name = take.cameras[c].name
                cv2.imwrite(str(args.dump / f"err_{name}_{frame.index:06d}.png"), err)
                x, y, w, h = cv2.boundingRect(truth.astype(np.uint8))
                crop = err[max(y - 8, 0) : y + h + 8, max(x - 8, 0) : x + w + 8]
                cv2.imwrite(
                    str(args.dump / f"crop_{name}_{frame.index:06d}.png"),
                    cv2.resize(crop, None, fx=3, fy=3, interpolation=cv2.INTER_NEAREST),
                )
                cv2.imwrite(str(args.dump / f"image_{name}_{frame.index:06d}.png"), image)
    print(f"take {args.take}: frames {wanted}, backgrounds prepared in {prepare_s:.1f} s")
    for c in range(n_cams):
        print(
            f"camera {take.cameras[c].name}: PDE median {statistics.median(pde[c]):5.2f} % "
            f"(max {max(pde[c]):5.2f}), IoU median {statistics.median(iou[c]):.4f} (min {min(iou[c]):.4f})"
        )
    all_pde = [p for ps in pde for p in ps]
    all_iou = [v for vs in iou for v in vs]
    print(f"all cameras: PDE median {statistics.median(all_pde):5.2f} %, IoU median {statistics.median(all_iou):.4f}")
    ms = 1e3 * statistics.median(times)
    print(f"silhouette median {ms:6.2f} ms / camera-frame ({1e3 / ms:6.1f} /s, one thread)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
