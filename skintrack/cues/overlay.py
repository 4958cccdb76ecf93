"""Pictures of the cues for looking at: mask, border with normals and flow drawn over the frame."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np

from skintrack.cues.border import BorderMap
from skintrack.cues.extract import CameraCues, CueConfig
from skintrack.cues.flow import FlowTracks
from skintrack.io_utils import atomic_path

log = logging.getLogger(__name__)


def draw_mask(image_bgr: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: the frame darkened outside the silhouette, its outline in white."""
    out = (image_bgr.astype(np.uint16) * 2 // 5).astype(np.uint8)
    inside = mask != 0
    out[inside] = image_bgr[inside]
    contours, _ = cv2.findContours(np.where(inside, 255, 0).astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, (255, 255, 255), 1)
    return out


def draw_border(image_bgr: np.ndarray, border: BorderMap, normal_length_px: float = 8.0, every: int = 6) -> np.ndarray:
    """(H, W, 3) uint8: border pixels in yellow and every `every`-th outward normal in green."""
    out = image_bgr.copy()
    for p, n in zip(border.points[::every], border.normals[::every]):
        a = (int(round(p[0])), int(round(p[1])))
        b = (int(round(p[0] + normal_length_px * n[0])), int(round(p[1] + normal_length_px * n[1])))
        cv2.line(out, a, b, (0, 255, 0), 1, cv2.LINE_AA)
    if border.n_points:
        out[border.points[:, 1].astype(np.intp), border.points[:, 0].astype(np.intp)] = (0, 255, 255)
    return out


def draw_flow(image_bgr: np.ndarray, flow: FlowTracks | None, scale: float = 4.0) -> np.ndarray:
    """(H, W, 3) uint8: accepted tracks as arrows (motion x `scale`) in cyan, rejected starts in red."""
    out = image_bgr.copy()
    if flow is None:
        return out
    for s, e, ok in zip(flow.start, flow.end, flow.ok):
        a = (int(round(s[0])), int(round(s[1])))
        if ok:
            b = (int(round(s[0] + scale * (e[0] - s[0]))), int(round(s[1] + scale * (e[1] - s[1]))))
            cv2.arrowedLine(out, a, b, (255, 255, 0), 1, cv2.LINE_AA, tipLength=0.3)
            cv2.circle(out, a, 1, (255, 255, 0), -1)
        else:
            cv2.circle(out, a, 2, (0, 0, 255), 1)
    return out


def _write_png(path: Path, image: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), image):
            raise OSError(f"could not write {path}")


def write_camera_pictures(out_dir: Path, name: str, image_bgr: np.ndarray, cues: CameraCues) -> list[Path]:
    """Write mask_<name>.png, border_<name>.png and flow_<name>.png; returns their paths."""
    paths = [out_dir / f"mask_{name}.png", out_dir / f"border_{name}.png", out_dir / f"flow_{name}.png"]
    _write_png(paths[0], draw_mask(image_bgr, cues.mask))
    _write_png(paths[1], draw_border(image_bgr, cues.border))
    _write_png(paths[2], draw_flow(image_bgr, cues.flow))
    return paths


def write_cue_pictures(take_path: str | Path, frame: int, out_dir: str | Path, config: CueConfig = CueConfig()) -> list[Path]:
    """Open the take, compute the cues of `frame` (flow from frame - 1) and write the pictures.

    Returns the written paths (three PNGs per camera, named after the camera).
    """
    from skintrack.cues.from_take import cues_at_frame, resolve_silhouettes
    from skintrack.take.take import open_take

    take = open_take(take_path)
    take_frame, cues = cues_at_frame(take, frame, resolve_silhouettes(take, config))
    out = Path(out_dir)
    written: list[Path] = []
    for camera, image, cam_cues in zip(take.cameras, take_frame.images, cues.cameras):
        written += write_camera_pictures(out, camera.name, image, cam_cues)
        n_ok = 0 if cam_cues.flow is None else int(cam_cues.flow.ok.sum())
        log.info(
            "camera %s: silhouette %.2f%% of the image, %d border pixels, %d flow tracks",
            camera.name, 100.0 * np.count_nonzero(cam_cues.mask) / cam_cues.mask.size, cam_cues.border.n_points, n_ok,
        )
    return written
