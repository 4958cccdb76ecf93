"""The tracking run's calibration refinement on the shared real take (`skintrack.track.run.refine_calibration`)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from skintrack.camera.refine import OFFSETS_FILE
from skintrack.cues import blazepose
from skintrack.cues.extract import CueConfig
from skintrack.cues.person import detect_keypoints
from skintrack.track.keypoint_start import triangulate_keypoints
from skintrack.track.run import refine_calibration
from skintrack.track.tracker import TrackConfig
from tests.conftest import shared_path


def _person_config(**changes) -> TrackConfig:
    cues = CueConfig()
    cues = dataclasses.replace(cues, silhouette=dataclasses.replace(cues.silhouette, method="person"))
    return TrackConfig(cues=cues, **changes)


def _median_reprojection(take, keypoints, visibility) -> float:
    errors = [triangulate_keypoints(take.cameras, k, v).reprojection_px for k, v in zip(keypoints, visibility)]
    return float(np.nanmedian(np.concatenate(errors)))


@pytest.mark.skipif(not blazepose.available(), reason="ai-edge-litert (the 'person' extra) is not installed")
def test_the_real_take_s_shifted_cameras_are_found_and_agree_after(tmp_path):
    """The shared Pose2Sim take: triangulated from the others, cam01's and cam03's keypoints land 17-18 px off
    (1080 x 1920) consistently over the take. The refinement from frames 0-9 moves those two most, and the
    keypoints of later frames (20-29, not used to refine) then agree better across the views."""
    from skintrack.take.take import open_take

    take = open_take(shared_path("real", "pose2sim_single"), max_image_side=1280)
    refined, detections = refine_calibration(take, _person_config(), 0, tmp_path)
    assert len(detections) == 4 and detections[0][0].shape == (33, 2) and detections[0][1].shape == (33,)
    data = json.loads((tmp_path / OFFSETS_FILE).read_text())
    assert data["applied"] and data["frames"] == list(range(10))
    moved = {n: float(np.hypot(*v)) for n, v in data["offsets_px"].items()}
    assert sorted(moved, key=moved.get)[-2:] in (["cam01", "cam03"], ["cam03", "cam01"]), moved
    assert data["median_reprojection_px"]["after"] < 0.8 * data["median_reprojection_px"]["before"]
    later = detect_keypoints(take, range(4), 20, 30)
    before, after = _median_reprojection(take, *later), _median_reprojection(refined, *later)
    assert after < 0.85 * before, (before, after)
    # Off, or with keyed silhouettes under auto: the cameras as calibrated, and no stale file left.
    assert refine_calibration(take, _person_config(refine_calibration="off"), 0, tmp_path) == (take, None)
    assert not (tmp_path / OFFSETS_FILE).exists()
    assert refine_calibration(take, TrackConfig(), 0, tmp_path) == (take, None)
