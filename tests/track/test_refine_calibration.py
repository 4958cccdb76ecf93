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
    (1080 x 1920) consistently over the take. The refinement from frames 0, 2, ..., 8 moves those two most, and the
    keypoints of later frames (20-29, not used to refine) then agree better across the views."""
    from skintrack.take.take import open_take

    from skintrack.model.load import load_model

    take = open_take(shared_path("real", "pose2sim_single"), max_image_side=1280)
    model = load_model(shared_path("models", "anny_neutral.glb"))
    refined, start_pose = refine_calibration(take, model, None, _person_config(), 0, tmp_path)
    assert start_pose is not None and start_pose.theta.shape == (model.n_dofs,)
    data = json.loads((tmp_path / OFFSETS_FILE).read_text())
    assert data["applied"] and data["frames"] == [0, 2, 4, 6, 8]
    # The first frame's silhouettes agree: the pose fitted alone fits them better with the refined cameras.
    check = data["silhouette_check"]
    assert check["kept"] and check["pde_refined"] < 0.95 * check["pde_as_calibrated"], check
    moved = {n: float(np.hypot(*v)) for n, v in data["offsets_px"].items()}
    assert sorted(moved, key=moved.get)[-2:] in (["cam01", "cam03"], ["cam03", "cam01"]), moved
    assert data["median_reprojection_px"]["after"] < 0.8 * data["median_reprojection_px"]["before"]
    later = detect_keypoints(take, range(4), 20, 30)
    before, after = _median_reprojection(take, *later), _median_reprojection(refined, *later)
    assert after < 0.85 * before, (before, after)
    # Off, or with keyed silhouettes under auto: the cameras as calibrated, and no stale file left.
    assert refine_calibration(take, model, None, _person_config(refine_calibration="off"), 0, tmp_path) == (take, None)
    assert not (tmp_path / OFFSETS_FILE).exists()
    assert refine_calibration(take, model, None, TrackConfig(), 0, tmp_path) == (take, None)


@pytest.mark.skipif(not blazepose.available(), reason="ai-edge-litert (the 'person' extra) is not installed")
def test_an_exact_calibration_is_kept_where_the_keypoints_lean(tmp_path):
    """The shared walk is a render: its calibration is exact, but the detector's keypoints lean 3 px apart in
    two of its views, which the keypoints alone would take for offsets. The first frame's silhouettes
    disagree (the pose fitted alone: PDE 4.1 % as calibrated, 9.9 % moved), and the calibration stays."""
    from skintrack.model.load import load_model
    from skintrack.take.take import open_take

    take = open_take(shared_path("takes", "walk_131_01"), max_image_side=1280)
    model = load_model(shared_path("models", "anny_neutral.glb"))
    chosen, start_pose = refine_calibration(take, model, None, _person_config(), 0, tmp_path)
    data = json.loads((tmp_path / OFFSETS_FILE).read_text())
    assert chosen is take and start_pose is not None
    assert not data["applied"] and all(v == [0.0, 0.0] for v in data["offsets_px"].values())
    assert data["silhouette_check"] is not None and not data["silhouette_check"]["kept"]
    assert max(float(np.hypot(*v)) for v in data["found_px"].values()) > 2.0  # what the keypoints alone asked for


@pytest.mark.skipif(not blazepose.available(), reason="ai-edge-litert (the 'person' extra) is not installed")
def test_a_resumed_real_take_equals_the_uninterrupted_run(tmp_path):
    """Person silhouettes follow the man from frame to frame (the landmark model's square, smoothed): the
    checkpoint keeps that state beside the KLT tracks, so a run stopped and resumed gives the same motion
    (it differed by up to 1.7 rad from the first resumed frame on before)."""
    from skintrack.export.motion import read_motion
    from skintrack.track.checkpoint import load_checkpoint
    from skintrack.track.run import run_track

    take, model = shared_path("real", "pose2sim_single"), shared_path("models", "anny_neutral.glb")
    run_track(take, model, tmp_path / "whole", stop=14, progress=False)
    run_track(take, model, tmp_path / "resumed", stop=7, progress=False)
    ck = load_checkpoint(tmp_path / "resumed", _fingerprint_of(tmp_path / "resumed"))
    assert ck.person_states is not None and ck.person_states.shape[0] == 4 and np.all(ck.person_states[:, 0] == 1)
    run_track(take, model, tmp_path / "resumed", stop=14, progress=False)
    whole, resumed = read_motion(tmp_path / "whole"), read_motion(tmp_path / "resumed")
    assert resumed.theta.shape == whole.theta.shape == (14, whole.theta.shape[1])
    assert np.abs(resumed.theta - whole.theta).max() <= 1e-9


def _fingerprint_of(out_dir) -> str:
    import numpy as _np

    with _np.load(out_dir / "checkpoint.npz") as z:
        return str(z["fingerprint"])
