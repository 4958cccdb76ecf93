"""Throughput of the image cues at 1034x778 (the paper's rig), printing medians.

Silhouettes (chroma key + clean-up) and KLT flow per camera-frame, single-threaded per call and through
`CueExtractor` with 2 worker threads over 4 cameras. Uses the shared sample take when present, else
synthetic frames. Run: python benchmarks/bench_cues.py
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skintrack.cues.border import BorderMap  # noqa: E402
from skintrack.cues.extract import CueConfig, CueExtractor  # noqa: E402
from skintrack.cues.flow import KltTracker  # noqa: E402
from skintrack.cues.silhouette import SilhouetteConfig, prepare_background, silhouette  # noqa: E402

TAKE = Path(__file__).resolve().parents[2] / "shared" / "data" / "takes" / "walk_131_01"


def load_frames(n: int) -> list[list[np.ndarray]]:
    """n frames x 4 cameras of (778, 1034, 3) uint8 BGR."""
    if TAKE.exists():
        caps = [cv2.VideoCapture(str(TAKE / "videos" / f"{c:02d}.mp4")) for c in range(1, 5)]
        for cap in caps:
            for _ in range(30):
                cap.read()
        return [[cap.read()[1] for cap in caps] for _ in range(n)]
    rng = np.random.default_rng(0)
    base = np.zeros((778, 1034, 3), np.uint8)
    base[:] = (190, 45, 25)
    frames = []
    for k in range(n):
        f = np.clip(base + rng.normal(0, 4, base.shape), 0, 255).astype(np.uint8)
        cv2.ellipse(f, (500 + 2 * k, 400), (60, 180), 0, 0, 360, (30, 180, 220), -1)
        frames.append([f.copy() for _ in range(4)])
    return frames


def per_call_ms(fn, items) -> float:
    times = []
    for item in items:
        t = time.perf_counter()
        fn(item)
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main() -> None:
    frames = load_frames(30)
    cfg = SilhouetteConfig(method="chroma")
    backgrounds = [prepare_background([f[c] for f in frames[::3]], cfg) for c in range(4)]
    cam0 = [f[0] for f in frames]
    sil_ms = per_call_ms(lambda im: silhouette(im, backgrounds[0], cfg), cam0)
    masks = [silhouette(im, backgrounds[0], cfg) for im in cam0]
    border_ms = per_call_ms(lambda m: BorderMap.from_mask(m, lookup_margin_px=CueConfig().lookup_margin_px), masks)
    tracker = KltTracker()
    grays = [cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) for im in cam0]
    tracker.step(grays[0], masks[0])
    flow_ms = per_call_ms(lambda i: tracker.step(grays[i], masks[i]), range(1, len(grays)))
    print(f"silhouette  median {sil_ms:6.2f} ms / camera-frame  ({1e3 / sil_ms:6.1f} /s, one thread)")
    print(f"border      median {border_ms:6.2f} ms / camera-frame  ({1e3 / border_ms:6.1f} /s, one thread)")
    print(f"klt flow    median {flow_ms:6.2f} ms / camera-frame  ({1e3 / flow_ms:6.1f} /s, one thread)")
    for name, config in [
        ("silhouettes only", CueConfig(silhouette=cfg, flow=False, n_workers=2)),
        ("all cues", CueConfig(silhouette=cfg, n_workers=2)),
    ]:
        rates = []
        for _ in range(3):
            with CueExtractor(config, 4, backgrounds) as extractor:
                t = time.perf_counter()
                for i, f in enumerate(frames):
                    extractor.process(i, f)
                rates.append(4 * len(frames) / (time.perf_counter() - t))
        print(f"extractor, 2 threads, {name:16s}: median {statistics.median(rates):6.1f} camera-frames/s")


if __name__ == "__main__":
    main()
