"""Tiny synthetic takes for tests: flat frames whose grey level encodes camera and frame index."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from skintrack.camera import Camera
from skintrack.take import VideoWriter, write_easymocap_calibration

WIDTH, HEIGHT = 64, 48
FPS = 25.0


def level(camera: int, frame: int) -> int:
    """Grey level of camera `camera`'s file frame `frame`: 12 levels apart, distinguishable after H.264."""
    return 10 + 12 * frame + 3 * camera


def frame_image(camera: int, frame: int) -> np.ndarray:
    img = np.full((HEIGHT, WIDTH, 3), level(camera, frame), np.uint8)
    img[:, : WIDTH // 4, 0] = 200  # a coloured band to check the channel order (BGR)
    return img


def decoded_frame(img: np.ndarray, camera: int = 0) -> int:
    """File frame index read back from camera `camera`'s decoded image."""
    return int(round((float(np.median(img[:, WIDTH // 2 :, 1])) - 10 - 3 * camera) / 12))


def cameras(n: int, width: int = WIDTH, height: int = HEIGHT) -> tuple[Camera, ...]:
    out = []
    for i in range(n):
        angle = 2 * np.pi * i / n
        centre = np.array([3 * np.cos(angle), 3 * np.sin(angle), 1.5])
        # Look at the origin: camera z towards it, x horizontal.
        z = -centre / np.linalg.norm(centre)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = -R @ centre
        K = np.array([[60.0, 0, (width - 1) / 2], [0, 60.0, (height - 1) / 2], [0, 0, 1]])
        out.append(Camera(f"{i + 1:02d}", width, height, K, np.zeros(5), M))
    return tuple(out)


def make_take(
    root: Path,
    n_cameras: int = 2,
    n_frames: int | list[int] = 8,
    images: bool = False,
    keyframe_interval: int = 3,
    masks: bool = False,
    preset: str = "ultrafast",
) -> tuple[Camera, ...]:
    """Write an EasyMocap-layout take in `root`: calibration, videos (or image folders), optional masks.
    The x264 `preset` "ultrafast" writes no B-frames, "medium" does."""
    counts = [n_frames] * n_cameras if isinstance(n_frames, int) else list(n_frames)
    cams = cameras(n_cameras)
    write_easymocap_calibration(root, cams)
    for c, (cam, count) in enumerate(zip(cams, counts)):
        target = root / "images" / cam.name if images else root / "videos" / f"{cam.name}.mp4"
        with VideoWriter(target, FPS, codec="png" if images else "h264", crf=10, preset=preset,
                         keyframe_interval=keyframe_interval) as w:
            for f in range(count):
                w.write(frame_image(c, f))
        if masks:
            with VideoWriter(root / "mask" / cam.name, FPS, codec="png") as w:
                for f in range(count):
                    m = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
                    m[: f + 1] = 255  # mask f has f + 1 rows set
                    w.write(m)
    return cams
