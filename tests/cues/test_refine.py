from __future__ import annotations

import cv2
import numpy as np
import pytest

from skintrack.cues.chroma import estimate_chroma_key
from skintrack.cues.refine import RefineConfig, guided_soft_mask, refine_outline
from skintrack.cues.silhouette import SilhouetteConfig, prepare_background, raw_foreground, silhouette
from skintrack.errors import InputError
from tests.cues.synthetic import iou

#: Smallest IoU of the refined silhouette of the 4:2:0 disc scene (measured 0.996; unrefined 0.96).
REFINED_IOU_MIN = 0.99


def yuv420_nearest(image_bgr: np.ndarray) -> np.ndarray:
    """What a yuv420p decoder gives back: chroma averaged over 2x2 blocks and replicated, luma kept."""
    ycc = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2YCrCb)
    h, w = image_bgr.shape[:2]
    small = cv2.resize(ycc[..., 1:], (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    up = cv2.resize(small, (w, h), interpolation=cv2.INTER_NEAREST)
    return cv2.cvtColor(np.dstack([ycc[..., 0], up]), cv2.COLOR_YCrCb2BGR)


def scene(rng: np.random.Generator, truth: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: skin-coloured `truth` over a blue room, noise sigma 2, 4:2:0 chroma."""
    img = np.empty(truth.shape + (3,), np.float32)
    img[:] = (190.0, 45.0, 25.0)
    img[truth] = (120.0, 150.0, 200.0)
    img += rng.normal(0.0, 2.0, img.shape).astype(np.float32)
    return yuv420_nearest(np.clip(img, 0, 255).astype(np.uint8))


def test_half_resolution_chroma_shifts_outline_refinement_fixes_it(rng):
    """Regression: an outline on an odd column fell inside a mixed 2x2 chroma block and was keyed a pixel
    off; the luminance refinement puts it back on the true column."""
    truth = np.zeros((60, 80), bool)
    truth[10:50, 21:57] = True  # left edge at odd column 21, right edge after even column 56
    image = scene(rng, truth)
    key = estimate_chroma_key([image])
    config = SilhouetteConfig(method="chroma")
    raw = raw_foreground(image, prepare_background([image], config), config)
    assert np.count_nonzero((raw != 0) ^ truth) >= 40  # a column of 40 pixels wrong at least
    refined = refine_outline(image, raw) != 0
    assert np.array_equal(refined, truth)
    assert key.hue_deg > 200.0


def test_refined_disc_silhouette_beats_unrefined(rng):
    truth = np.zeros((200, 240), np.uint8)
    cv2.circle(truth, (121, 99), 60, 255, -1)
    cv2.line(truth, (60, 170), (190, 150), 255, 5)
    truth = truth > 0
    image = scene(rng, truth)
    off = SilhouetteConfig(method="chroma", refine=RefineConfig(enabled=False))
    on = SilhouetteConfig(method="chroma")
    background = prepare_background([image], on)
    plain = iou(silhouette(image, background, off), truth)
    refined = iou(silhouette(image, background, on), truth)
    assert refined >= REFINED_IOU_MIN and refined > plain + 0.01, (plain, refined)


def test_guided_filter_without_contrast_keeps_the_mask():
    """A flat guide: slope 0, the soft mask is the box mean of the mask: straight edges stay, corners round."""
    mask = np.zeros((40, 40), np.uint8)
    mask[10:30, 8:33] = 255
    gray = np.full((40, 40), 80, np.uint8)
    soft = guided_soft_mask(gray, mask, 2, 64.0)
    assert soft[20, 20] == pytest.approx(1.0) and soft[2, 2] == pytest.approx(0.0)
    image = np.dstack([gray] * 3)
    ys, xs = np.nonzero(refine_outline(image, mask) != mask)
    corners = np.array([(10, 8), (10, 32), (29, 8), (29, 32)])
    far = np.min(np.max(np.abs(np.stack([ys, xs], 1)[:, None] - corners[None]), axis=2), axis=1)
    assert len(ys) >= 4 and np.all(far <= 1)


def test_refine_only_changes_the_band_and_validates():
    mask = np.zeros((50, 50), np.uint8)
    mask[5:45, 5:45] = 255
    image = np.zeros((50, 50, 3), np.uint8)
    image[:, :25] = 200  # luminance says: left half
    out = refine_outline(image, mask, RefineConfig(band_px=1))
    changed = (out != mask)
    assert changed.any()
    ys, xs = np.nonzero(changed)
    inner = cv2.erode(mask, np.ones((3, 3), np.uint8)) != 0
    assert not np.any(inner[ys, xs] & (cv2.erode(mask, np.ones((5, 5), np.uint8))[ys, xs] != 0))
    assert np.array_equal(refine_outline(image, np.zeros_like(mask)), np.zeros_like(mask))
    with pytest.raises(InputError):
        refine_outline(image, mask[:10])
    with pytest.raises(InputError):
        RefineConfig(threshold=1.0)
    with pytest.raises(InputError):
        RefineConfig(radius_px=0)
