"""BlazePose person silhouettes and keypoints without mediapipe: geometry, and the models against
mediapipe's own output on the shared real take."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from skintrack.cues import blazepose
from skintrack.cues.person import PersonConfig, PersonSegmenter
from skintrack.errors import InputError
from tests.conftest import shared_path

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "blazepose_mediapipe_frame0.npz"


def test_ssd_anchors_match_the_detectors_output_count():
    anchors = blazepose.ssd_anchors()
    assert anchors.shape == (blazepose.DET_NUM_BOXES, 2)
    assert anchors.min() > 0.0 and anchors.max() < 1.0
    np.testing.assert_allclose(anchors[0], [0.5 / 28, 0.5 / 28])  # stride 8 on 224 px: 28 cells


def test_roi_crop_mapping_round_trips(rng):
    roi = blazepose.Roi(500.0, 900.0, 800.0, 0.4)
    A = blazepose.roi_to_crop_matrix(roi, 256)
    crop = np.array([[0.0, 0.0], [256.0, 256.0], [128.0, 128.0]])
    image = blazepose.crop_to_image(A, crop)
    np.testing.assert_allclose(image[2], [500.0, 900.0], atol=1e-9)  # the crop's centre is the ROI's
    np.testing.assert_allclose(np.linalg.norm(image[1] - image[0]), 800.0 * math.sqrt(2), rtol=1e-12)
    back = image @ A[:, :2].T + A[:, 2]
    np.testing.assert_allclose(back, crop, atol=1e-9)


def test_roi_from_alignment_points_is_upright_for_an_upright_body():
    # Hip centre at (100, 200), the scale/rotation point straight above it (image v up is -v).
    roi = blazepose.roi_from_keypoints(np.array([[0.0, 0.0]] * 33 + [[100.0, 200.0], [100.0, 100.0]] + [[0, 0]] * 4))
    assert roi.rotation == pytest.approx(0.0, abs=1e-12)
    assert roi.size == pytest.approx(2 * 100 * blazepose.ROI_SCALE)
    leaning = blazepose.roi_from_keypoints(np.array([[0.0, 0.0]] * 33 + [[100.0, 200.0], [200.0, 200.0]] + [[0, 0]] * 4))
    assert leaning.rotation == pytest.approx(math.pi / 2)
    with pytest.raises(InputError, match="39 landmarks"):
        blazepose.roi_from_keypoints(np.zeros((33, 2)))


def test_one_euro_filter_passes_the_first_value_and_follows_a_step():
    f = blazepose.OneEuroFilter(min_cutoff=0.01, beta=10.0)
    np.testing.assert_array_equal(f(np.array([1.0, 2.0]), 1 / 30), [1.0, 2.0])
    for _ in range(60):
        out = f(np.array([11.0, 2.0]), 1 / 30, value_scale=0.1)
    np.testing.assert_allclose(out, [11.0, 2.0], atol=0.05)


def test_person_config_bounds():
    with pytest.raises(InputError, match="threshold"):
        PersonConfig(threshold=1.0)


def _first_frames():
    import av

    folder = shared_path("real", "pose2sim_single", "videos")
    images = []
    for c in range(1, 5):
        with av.open(str(folder / f"cam0{c}.mp4")) as container:
            images.append(next(container.decode(video=0)).to_ndarray(format="bgr24"))
    return images


@pytest.mark.skipif(not blazepose.available(), reason="ai-edge-litert (the 'person' extra) is not installed")
def test_keypoints_and_masks_match_mediapipe_on_the_real_take():
    """The shared real take's frame 0 in all 4 cameras: the keypoints within a few pixels of
    mediapipe's own, the masks nearly the same.

    Mean keypoint distance per camera when this was written: 0.7, 1.7, 1.2, 1.7 px (OpenCV 5.1, PyAV 18,
    ai-edge-litert 2.4) and 0.5, 4.3, 0.7, 1.0 px (OpenCV 4.8, PyAV 12, ai-edge-litert 2.0: cam02 is
    VP9, which that FFmpeg decodes a little differently, and the model moves about 1.6 px for a 1 px
    change of its crop). Feeding RGB for BGR gives 8.6-12.4 px, the image moved by 4 px 3.6-7.9 px:
    hence each camera below 6 px and their mean below 3 px."""
    import cv2

    images = _first_frames()
    reference = np.load(REFERENCE)
    models = blazepose.load()
    means = []
    for c, image in enumerate(images):
        view = PersonSegmenter(models=models)(image)
        assert view.found and view.score > 0.9
        want = reference["keypoints"][c]
        seen = want[:, 2] > 0.5
        distance = np.linalg.norm(view.keypoints_px - want[:, :2], axis=1)
        means.append(float(np.mean(distance[seen])))
        assert means[-1] < 6.0, (c, np.round(distance, 1))
        small = cv2.resize((view.mask > 0).astype(np.uint8), reference[f"mask_cam0{c + 1}"].shape[::-1],
                           interpolation=cv2.INTER_AREA).astype(bool)
        ref = reference[f"mask_cam0{c + 1}"]
        iou = np.count_nonzero(small & ref) / np.count_nonzero(small | ref)
        assert iou > 0.95, (c, iou)
    assert np.mean(means) < 3.0, means


@pytest.mark.skipif(not blazepose.available(), reason="ai-edge-litert (the 'person' extra) is not installed")
def test_an_empty_image_has_no_person_and_a_clear_result():
    segmenter = PersonSegmenter()
    view = segmenter(np.full((480, 640, 3), 127, np.uint8))
    assert not view.found and view.mask.shape == (480, 640) and not view.mask.any()
    assert np.isnan(view.keypoints_px).all() and not view.visibility.any()


def test_a_missing_runtime_names_the_extra(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_litert(name, *args, **kwargs):
        if name.startswith("ai_edge_litert"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_litert)
    assert not blazepose.available()
    with pytest.raises(InputError, match=r"skintrack\[person\]"):
        blazepose.load()


def test_auto_silhouettes_choose_chroma_in_a_chroma_room_and_person_elsewhere(rng, monkeypatch):
    from skintrack.cues import from_take
    from skintrack.cues.extract import CueConfig
    from tests.cues.synthetic import chroma_image

    room = [[chroma_image(rng)[0] for _ in range(2)] for _ in range(2)]
    fits, why = from_take.chroma_fits(room, CueConfig())
    assert fits and "frames every view" in why
    office = [[rng.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(2)]] + room[1:]
    fits, why = from_take.chroma_fits(office, CueConfig())
    assert not fits and ("camera 1" in why or "too little" in why)

    views = {"now": office}
    sampled = []

    class FakeTake:
        path, has_masks, cameras = Path("t"), False, (None, None)

        def sample_images(self, frames, idx=None):  # the first frame, for the quick look
            return [[views["now"][c][0]] for c in (idx if idx is not None else range(2))]

    def samples(take, n, idx=None):
        sampled.append(idx)
        return views["now"] if idx is None else [views["now"][c] for c in idx]

    monkeypatch.setattr(from_take, "sample_take_images", samples)
    resolved = from_take.resolve_silhouettes(FakeTake(), CueConfig())
    assert resolved.silhouette.method == ("person" if blazepose.available() else "chroma")
    assert sampled == []  # the first camera's first frame alone said no: nothing sampled over the take
    views["now"] = room
    resolved = from_take.resolve_sampled(FakeTake(), CueConfig())
    assert resolved.config.silhouette.method == "chroma"
    assert sampled == [[0, 1]]  # every camera's samples at once, handed on for the backgrounds
    assert resolved.samples == room
    FakeTake.has_masks = True
    assert from_take.resolve_silhouettes(FakeTake(), CueConfig()).silhouette.method == "take"


@pytest.mark.skipif(not blazepose.available(), reason="ai-edge-litert (the 'person' extra) is not installed")
def test_keypoint_start_pose_on_the_real_take():
    """Frame 0 of the shared real take: a mid-stride man, no init.json; the generic model fitted to his
    triangulated keypoints stands upright on the treadmill (z = 0), close to them."""
    from skintrack.model.load import load_model
    from skintrack.take.take import open_take
    from skintrack.track.keypoint_start import keypoint_start_of_take

    take = open_take(shared_path("real", "pose2sim_single"))
    model = load_model(shared_path("models", "anny_neutral.glb"))
    start = keypoint_start_of_take(take, model)
    assert len(start.names) == 12 and start.mean_error_m < 0.04, start.joint_error_m
    assert np.nanmax(start.reprojection_px) < 20.0
    ankles = start.joints_world[[start.names.index("left_ankle"), start.names.index("right_ankle")]]
    assert 0.0 < ankles[:, 2].min() < 0.15 and ankles[:, 2].max() < 0.4  # mid-stride on the treadmill (z = 0)
    shoulders = start.joints_world[start.names.index("left_shoulder"), 2]
    assert 1.2 < shoulders < 1.7


def test_the_guide_places_an_upright_square_and_tells_the_subject_from_another_person():
    from skintrack.cues.person import PersonGuide, roi_from_joints, wandered

    joints = np.array([[100.0, 300.0], [140.0, 300.0], [120.0, 100.0], [60.0, 200.0], [180.0, 200.0]])
    roi = roi_from_joints(joints, hips=(0, 1), head=2)
    assert roi.rotation == pytest.approx(0.0, abs=1e-9) and (roi.cu, roi.cv) == (120.0, 300.0)
    assert roi.size == pytest.approx(2 * 1.1 * 200.0 * blazepose.ROI_SCALE)
    assert roi_from_joints(np.full((5, 2), np.nan), (0, 1), 2) is None
    assert not wandered(roi, roi) and wandered(roi._replace(cu=roi.cu + 0.3 * roi.size), roi)
    assert wandered(roi._replace(size=2 * roi.size), roi)
    keypoints = np.full((33, 2), np.nan)
    keypoints[11:17] = np.array([[100, 150], [140, 150], [90, 200], [150, 200], [85, 240], [155, 240]])
    guide = PersonGuide(roi, keypoints)
    landmarks = np.zeros((33, 5))
    landmarks[:, :2], landmarks[:, 3] = np.nan_to_num(keypoints) + 3.0, 0.9
    assert guide.agrees(landmarks)
    landmarks[:, 0] += 0.2 * roi.size  # someone standing beside the subject
    assert not guide.agrees(landmarks)
    landmarks[:, 3] = 0.1  # nothing seen well enough to tell
    assert guide.agrees(landmarks)
