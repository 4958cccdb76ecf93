"""Report images: silhouette comparison (the paper's Fig. 7) and the model drawn over input frames.

All images are (H, W, 3) uint8 BGR (OpenCV's order); pixel coordinates follow skintrack.conventions.
"""

from __future__ import annotations

import base64

import cv2
import numpy as np

#: Colours (BGR) of the silhouette comparison.
OBSERVED_ONLY = (40, 40, 220)  # red: observed, not explained by the model
MODEL_ONLY = (60, 170, 40)  # green: model, not observed
BOTH = (150, 150, 150)  # grey: agreement
NEITHER = (255, 255, 255)
#: Overlay colours (BGR).
OUTLINE = (0, 230, 255)  # yellow
BONE = (255, 0, 255)  # magenta
JOINT = (255, 255, 255)


def silhouette_comparison(observed: np.ndarray, model: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR: observed-only red, model-only green, both grey, neither white.

    Args:
        observed, model: (H, W) bool (or {0, 255}) silhouettes of one camera and frame.
    """
    obs = np.asarray(observed).astype(bool)
    mod = np.asarray(model).astype(bool)
    out = np.empty(obs.shape + (3,), dtype=np.uint8)
    out[...] = NEITHER
    out[obs & ~mod] = OBSERVED_ONLY
    out[mod & ~obs] = MODEL_ONLY
    out[obs & mod] = BOTH
    return out


def draw_overlay(
    image_bgr: np.ndarray,
    model_mask: np.ndarray,
    joints_px: np.ndarray,
    parents: np.ndarray,
    thickness: int = 2,
) -> np.ndarray:
    """The model's outline and skeleton drawn over an input frame (a new image).

    Args:
        image_bgr: (H, W, 3) uint8 BGR input frame.
        model_mask: (H, W) bool model silhouette in this camera.
        joints_px: (B, 2) float64 projected bone heads, pixels (NaN for joints behind the camera).
        parents: (B,) int64 parent bone of each bone, -1 for a root.
        thickness: line width in pixels.
    """
    out = np.ascontiguousarray(image_bgr, dtype=np.uint8).copy()
    contours, _ = cv2.findContours(np.asarray(model_mask).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, OUTLINE, thickness, lineType=cv2.LINE_AA)
    ok = np.all(np.isfinite(joints_px), axis=1)
    pts = np.round(np.where(ok[:, None], joints_px, 0.0) * 16).astype(np.int64)
    for b, p in enumerate(parents):
        if p >= 0 and ok[b] and ok[p]:
            cv2.line(out, tuple(map(int, pts[p])), tuple(map(int, pts[b])), BONE, thickness, cv2.LINE_AA, shift=4)
    for b in np.flatnonzero(ok):
        cv2.circle(out, tuple(map(int, pts[b])), 3 * 16, JOINT, -1, cv2.LINE_AA, shift=4)
    return out


def crop_box(mask: np.ndarray, margin: float = 0.15, min_size: int = 64) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) pixel box around the True pixels of `mask` (H, W), grown by `margin` of its size.

    The whole image when the mask is empty.
    """
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        return 0, 0, w, h
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    grow = int(margin * max(x1 - x0, y1 - y0)) + 1
    half = max(min_size, max(x1 - x0, y1 - y0) + 2 * grow) // 2
    cx, cy = (x0 + x1) // 2, (y0 + y1) // 2
    return max(0, cx - half), max(0, cy - half), min(w, cx + half), min(h, cy + half)


def label(image_bgr: np.ndarray, text: str) -> np.ndarray:
    """A copy of the image with `text` in white on a dark box in its top-left corner, readable on any
    image (the white comparison images too); label the image at the size it is shown."""
    out = np.ascontiguousarray(image_bgr).copy()
    scale = max(0.5, out.shape[1] / 800)
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    pad = max(3, int(4 * scale))
    cv2.rectangle(out, (0, 0), (w + 2 * pad, h + base + 2 * pad), (40, 40, 40), thickness=-1)
    cv2.putText(out, text, (pad, pad + h), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def fit_width(image_bgr: np.ndarray, width: int) -> np.ndarray:
    """The image scaled down (area interpolation) to at most `width` pixels wide."""
    h, w = image_bgr.shape[:2]
    if w <= width:
        return image_bgr
    return cv2.resize(image_bgr, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)


def png_data_uri(image_bgr: np.ndarray) -> str:
    """A ``data:image/png;base64,...`` URI of a BGR image (for an <img> in a self-contained HTML page)."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image_bgr))
    if not ok:
        raise ValueError("PNG encoding failed")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")
