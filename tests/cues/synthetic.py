"""Synthetic test images with known answers: a clothed shape in a blue chroma room, textured pairs."""

from __future__ import annotations

import cv2
import numpy as np


def blue_room(rng: np.random.Generator, width: int = 640, height: int = 480) -> np.ndarray:
    """(H, W, 3) float32 BGR blue background, unevenly lit (a left-right and top-bottom gradient)."""
    u = np.linspace(0.0, 1.0, width, dtype=np.float32)[None, :]
    v = np.linspace(0.0, 1.0, height, dtype=np.float32)[:, None]
    light = 0.7 + 0.35 * u - 0.2 * v
    base = np.array([190.0, 45.0, 25.0], dtype=np.float32)
    room = base[None, None, :] * light[..., None]
    room += rng.normal(0.0, 6.0, size=(height, width, 1)).astype(np.float32)
    return room


def subject_mask(width: int = 640, height: int = 480) -> np.ndarray:
    """(H, W) bool: a body (ellipse), two legs, an arm and a separated hand."""
    m = np.zeros((height, width), np.uint8)
    cx = width // 2
    k = width / 320.0
    cv2.ellipse(m, (cx, int(0.35 * height)), (int(0.09 * width), int(0.18 * height)), 0, 0, 360, 255, -1)
    cv2.circle(m, (cx, int(0.12 * height)), int(0.045 * width), 255, -1)
    cv2.line(m, (cx - int(10 * k), int(0.5 * height)), (cx - int(30 * k), int(0.9 * height)), 255, int(14 * k))
    cv2.line(m, (cx + int(10 * k), int(0.5 * height)), (cx + int(25 * k), int(0.9 * height)), 255, int(14 * k))
    cv2.line(m, (cx + int(20 * k), int(0.3 * height)), (cx + int(80 * k), int(0.45 * height)), 255, int(8 * k))
    cv2.circle(m, (cx - int(70 * k), int(0.4 * height)), int(7 * k), 255, -1)
    return m > 0


def chroma_image(rng: np.random.Generator, width: int = 640, height: int = 480, jpeg_quality: int = 90):
    """A subject over the blue room, JPEG-compressed: ((H, W, 3) uint8 BGR, (H, W) bool true mask).

    The subject wears striped red/yellow on top, dark low-saturation denim blue on the legs (the hard
    case: close to the key hue), skin on head and hand and black shoes.
    """
    room = blue_room(rng, width, height)
    mask = subject_mask(width, height)
    img = room.copy()
    yy, xx = np.mgrid[0:height, 0:width]
    stripes = ((xx + yy) // 5) % 2 == 0
    top = yy < int(0.5 * height)
    shirt = np.where(stripes[..., None], np.float32([20, 40, 200]), np.float32([30, 200, 220]))
    denim = np.float32([95, 60, 45]) * (0.8 + 0.4 * rng.random((height, width, 1)).astype(np.float32))
    body = np.where(top[..., None], shirt, denim)
    shoes = yy > int(0.86 * height)
    body[shoes] = (15, 15, 15)
    head = yy < int(0.17 * height)
    body[head] = (120, 150, 200)
    hand = xx < width // 2 - width // 6
    body[hand & mask] = (120, 150, 200)
    img[mask] = body[mask]
    img += rng.normal(0.0, 2.0, img.shape).astype(np.float32)
    img = np.clip(img, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    assert ok
    return cv2.imdecode(buf, cv2.IMREAD_COLOR), mask


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a != 0, b != 0
    return float(np.count_nonzero(a & b) / max(np.count_nonzero(a | b), 1))


def texture(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """(H, W) float32 band-limited random texture in [0, 255]."""
    t = cv2.GaussianBlur(rng.random((height, width)).astype(np.float32), (0, 0), 1.5)
    t = (t - t.min()) / (t.max() - t.min())
    return (40.0 + 180.0 * t).astype(np.float32)


def exact_hue_deg(pixels_bgr: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 BGR -> (...) float64 exact HLS hue in degrees [0, 360) (NaN for greys)."""
    b, g, r = (pixels_bgr[..., k].astype(np.float64) for k in range(3))
    top, low = np.maximum(np.maximum(r, g), b), np.minimum(np.minimum(r, g), b)
    span = np.where(top > low, top - low, np.nan)
    hue = np.where(top == r, (g - b) / span * 60.0,
                   np.where(top == g, 120.0 + (b - r) / span * 60.0, 240.0 + (r - g) / span * 60.0))
    return np.mod(hue, 360.0)


def rgb_cube_slab(blue: np.ndarray) -> np.ndarray:
    """(len(blue) * 256, 256, 3) uint8 BGR: every colour whose blue value is in `blue`, one row per (blue,
    green), red along the row."""
    v = np.arange(256, dtype=np.uint8)
    b, g, r = np.meshgrid(np.asarray(blue).astype(np.uint8), v, v, indexing="ij")
    return np.stack([b, g, r], axis=-1).reshape(-1, 256, 3)
