from __future__ import annotations

import cv2
import numpy as np
import pytest

from skintrack.cues.background import PlateConfig, median_plate, plate_foreground
from skintrack.cues.chroma import (
    ChromaConfig,
    ChromaKey,
    chroma_foreground,
    estimate_chroma_key,
)
from skintrack.cues.cleanup import CleanupConfig, clean_mask, fill_small_holes, keep_components, nonzero_pixels
from skintrack.cues.hls import to_hls
from skintrack.cues.silhouette import SilhouetteConfig, prepare_background, silhouette
from skintrack.errors import InputError
from tests.conftest import shared_path
from tests.cues.synthetic import blue_room, chroma_image, exact_hue_deg, iou, rgb_cube_slab

#: Smallest IoU of a chroma-keyed silhouette with the true mask on the 640x480 synthetic JPEGs: the
#: subject has ~32k pixels and ~3k outline pixels, and JPEG 4:2:0 chroma bleed shifts about a third of
#: the outline by a pixel (measured 0.970-0.971). The issue's 0.97 target is for the synthetic take.
CHROMA_IOU_MIN = 0.965
#: Largest relative difference between our mask area and the sample takes' ground-truth area
#: (median over frames; H.264 and multisampled edges make a few tenths of a pixel of the outline uncertain).
AREA_REL_MEDIAN_MAX = 0.03


def test_estimated_key_is_blue_and_separates_denim(rng):
    image, _ = chroma_image(rng)
    key = estimate_chroma_key([image])
    assert 215.0 < key.hue_deg < 250.0
    assert key.saturation_min > 100.0


def test_chroma_silhouette_iou(rng):
    ious = []
    for _ in range(3):
        image, truth = chroma_image(rng)
        background = prepare_background([image], SilhouetteConfig(method="chroma"))
        mask = silhouette(image, background, SilhouetteConfig(method="chroma"))
        ious.append(iou(mask, truth))
    assert min(ious) >= CHROMA_IOU_MIN, ious


def test_raw_chroma_without_cleanup_is_worse(rng):
    """The clean-up does something: raw keying of a noisy JPEG leaves speckles and holes."""
    image, truth = chroma_image(rng)
    key = estimate_chroma_key([image])
    raw = chroma_foreground(image, key)
    cleaned = clean_mask(raw)
    assert iou(cleaned, truth) > iou(raw, truth)


@pytest.mark.parametrize("key_hue_deg", [5.0, 355.0, 120.0, 240.0])
def test_every_hue_inside_the_window_is_background(key_hue_deg):
    """At the window's edge, in degrees: a colour whose exact hue is inside is keyed and one outside is
    not. The S and L ranges are wide open so that only the hue decides."""
    tolerance = 20.0
    key = ChromaKey(hue_deg=key_hue_deg, hue_tolerance_deg=tolerance, saturation_min=1,
                    lightness_min=1, lightness_max=254)
    pixels = rgb_cube_slab(np.arange(0, 256, 5)).reshape(-1, 3)
    hls = to_hls(pixels[:, None, :])[:, 0, :]
    pixels = pixels[(hls[:, 2] >= 1) & (hls[:, 1] >= 1) & (hls[:, 1] <= 254)]
    hue = exact_hue_deg(pixels)
    distance = np.abs((hue - key_hue_deg + 180.0) % 360.0 - 180.0)
    foreground = chroma_foreground(pixels[:, None, :], key)[:, 0] > 0
    inside = distance <= tolerance
    outside = distance > tolerance
    near = outside & (distance < tolerance + 3.0)
    assert inside.sum() > 1000 and outside.sum() > 1000 and near.sum() > 100
    assert not foreground[inside].any(), np.sort(distance[inside & foreground])[-5:]
    assert foreground[outside].all(), np.sort(distance[outside & ~foreground])[:5]  # exact: no widening


def test_given_key_hue_and_wrap_around():
    """A key at 5 degrees wraps around 0/360: reds on both sides of 0 are background, green is not."""
    key = ChromaKey(hue_deg=5.0, hue_tolerance_deg=20.0, saturation_min=100, lightness_min=20, lightness_max=230)
    red = np.full((4, 4, 3), (20, 20, 200), np.uint8)  # 0 degrees
    orange_red = np.full((4, 4, 3), (20, 50, 200), np.uint8)  # 10 degrees
    magenta_red = np.full((4, 4, 3), (50, 20, 200), np.uint8)  # 350 degrees
    purple = np.full((4, 4, 3), (160, 20, 200), np.uint8)  # 313 degrees, 52 outside
    green = np.full((4, 4, 3), (20, 200, 20), np.uint8)
    for inside in (red, orange_red, magenta_red):
        assert abs((exact_hue_deg(inside[0, :1])[0] - 5.0 + 180.0) % 360.0 - 180.0) <= 15.0
        assert not chroma_foreground(inside, key).any()
    assert chroma_foreground(purple, key).all()
    assert chroma_foreground(green, key).all()


def test_a_window_as_wide_as_the_circle_is_decided_exactly_at_its_gap():
    """+-179 degrees about 90: the exact test leaves the 2-degree gap about 270 degrees out."""
    key = ChromaKey(hue_deg=90.0, hue_tolerance_deg=179.0, saturation_min=1, lightness_min=1, lightness_max=254)
    pixels = rgb_cube_slab(np.arange(0, 256, 17)).reshape(-1, 3)
    hls = to_hls(pixels[:, None, :])[:, 0, :]
    pixels = pixels[(hls[:, 2] >= 1) & (hls[:, 1] >= 1) & (hls[:, 1] <= 254)]
    distance = np.abs((exact_hue_deg(pixels) - 90.0 + 180.0) % 360.0 - 180.0)
    foreground = chroma_foreground(pixels[:, None, :], key)[:, 0] > 0
    assert not foreground[distance <= 179.0].any() and foreground[distance > 179.0].all()
    assert (distance > 179.0).sum() > 0


def test_estimation_fails_cleanly_on_grey_image():
    grey = np.full((50, 60, 3), 128, np.uint8)
    with pytest.raises(InputError, match="no saturated colour"):
        estimate_chroma_key([grey])
    with pytest.raises(InputError):
        estimate_chroma_key([np.zeros((5, 5), np.uint8)])
    with pytest.raises(InputError):
        ChromaConfig(hue_tolerance_deg=0.0)


def test_plate_subtraction(rng):
    room = blue_room(rng)
    plate = np.clip(room + rng.normal(0, 2, room.shape), 0, 255).astype(np.uint8)
    image, truth = chroma_image(rng)
    cfg = SilhouetteConfig(method="plate")
    background = prepare_background([], cfg, plate_bgr=plate)
    mask = silhouette(image, background, cfg)
    assert iou(mask, truth) >= 0.9


def test_median_plate_removes_moving_subject(rng):
    room = np.clip(blue_room(rng), 0, 255).astype(np.uint8)
    frames = []
    for k in range(7):
        f = room.copy()
        cv2.rectangle(f, (20 + 40 * k, 50), (50 + 40 * k, 150), (0, 0, 255), -1)
        frames.append(f)
    plate = median_plate(frames)
    assert np.array_equal(plate, room)
    fg = plate_foreground(frames[3], plate, PlateConfig())
    assert fg[100, 150 + 5] == 255 and fg[100, 10] == 0
    with pytest.raises(InputError):
        median_plate([])
    with pytest.raises(InputError, match="needs a clean plate"):
        prepare_background(frames[:2], SilhouetteConfig(method="plate"))


def test_static_matte_keeps_subject_over_dark_region(rng):
    """A dark unkeyed strip along the image top is static: dropped, unless the subject covers it."""
    base = np.clip(blue_room(rng), 0, 255).astype(np.uint8)
    base[:12, 60:200] = (3, 3, 3)
    frames = []
    for k in range(6):
        f = base.copy()
        cv2.rectangle(f, (30 + 45 * k, 0), (60 + 45 * k, 120), (30, 200, 220), -1)
        frames.append(f)
    cfg = SilhouetteConfig(method="chroma")
    background = prepare_background(frames, cfg)
    assert background.matte is not None
    mask = silhouette(frames[2], background, cfg)
    truth = np.zeros(mask.shape, bool)
    truth[0:121, 120:151] = True
    assert iou(mask, truth) > 0.95
    no_matte = silhouette(frames[2], prepare_background(frames[:1], cfg), cfg)
    assert no_matte[5, 70] == 255 and mask[5, 70] == 0


def test_cleanup_components_and_holes():
    m = np.zeros((100, 100), np.uint8)
    m[10:60, 10:60] = 255
    m[30:33, 30:33] = 0  # small hole: filled
    m[80:82, 80:82] = 255  # speck: dropped
    m[70:90, 10:30] = 255  # second blob: kept (big enough)
    out = clean_mask(m, CleanupConfig(open_radius_px=0, close_radius_px=0, min_area_fraction=0.01, hole_area_fraction=0.002))
    assert out[31, 31] == 255 and out[81, 81] == 0 and out[80, 20] == 255
    one = keep_components(m, CleanupConfig(max_components=1))
    assert one[80, 20] == 0 and one[20, 20] == 255
    ring = np.zeros((50, 50), np.uint8)
    cv2.circle(ring, (25, 25), 20, 255, 3)
    assert fill_small_holes(ring, 10)[25, 25] == 0
    assert fill_small_holes(ring, 2000)[25, 25] == 255


def test_take_masks_used_as_given(rng):
    image, truth = chroma_image(rng)
    cfg = SilhouetteConfig(method="take")
    background = prepare_background([], cfg)
    assert np.array_equal(silhouette(image, background, cfg, truth) > 0, truth)
    with pytest.raises(InputError):
        silhouette(image, background, cfg, None)


def test_sample_take_mask_area_matches_ground_truth():
    take = shared_path("takes", "walk_131_01")
    area = np.load(shared_path("takes", "walk_131_01_gt.npz"))["mask_area"]
    rels = []
    for c in (0, 3):
        cap = cv2.VideoCapture(str(take / "videos" / f"{c + 1:02d}.mp4"))
        frames = []
        for i in range(70):
            ok, image = cap.read()
            assert ok
            if i % 10 == 9:
                frames.append((i, image))
        cap.release()
        cfg = SilhouetteConfig(method="chroma")
        background = prepare_background([f for _, f in frames], cfg)
        for i, image in frames:
            mask = silhouette(image, background, cfg)
            rels.append(np.count_nonzero(mask) / mask.size / area[i, c] - 1.0)
    assert abs(np.median(rels)) <= AREA_REL_MEDIAN_MAX, rels
    assert np.max(np.abs(rels)) <= 2 * AREA_REL_MEDIAN_MAX, rels


def test_mask_box_and_grown_box_clip_to_the_image():
    from skintrack.cues.cleanup import grown_box, mask_box

    mask = np.zeros((40, 60), bool)
    mask[5:12, 50:58] = True
    box = mask_box(mask)
    assert box == (50, 5, 8, 7)
    assert grown_box(box, 3, mask.shape) == (47, 2, 60, 15)  # clipped on the right only
    assert grown_box(box, 10, mask.shape) == (40, 0, 60, 22)  # and at the top
    assert grown_box(box, 0, (40, 60, 3)) == (50, 5, 58, 12)  # an image's (H, W, 3) shape
    assert mask_box(np.zeros((4, 4), np.uint8))[2:] == (0, 0)


def test_nonzero_pixels_are_numpys_in_its_order(rng):
    mask = np.zeros((61, 83), np.uint8)
    mask.flat[rng.integers(0, mask.size, 400)] = rng.integers(1, 256, 400).astype(np.uint8)
    for m in (mask, mask[5:50, 7:70], np.zeros((4, 5), np.uint8), np.full((3, 2), 255, np.uint8)):
        rows, cols = nonzero_pixels(m)
        want = np.nonzero(m)
        assert np.array_equal(rows, want[0]) and np.array_equal(cols, want[1])
        assert rows.dtype == np.int64 and cols.dtype == np.int64
