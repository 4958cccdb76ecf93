"""Camera synchronisation from keypoints: known offsets are found, a synchronised take gives zeros."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from skintrack.cues import blazepose
from skintrack.errors import InputError
from skintrack.take.sync import estimate_offsets
from tests.conftest import shared_path
from tests.track.test_keypoint_start import _ring_cameras


def _moving_joints(rng, frames: int = 60, joints: int = 12) -> np.ndarray:
    """(F, K, 3) joints of a subject walking and swinging its limbs, metres."""
    t = np.arange(frames)[:, None] / 30.0
    base = rng.uniform(-0.3, 0.3, (1, joints, 3)) + np.array([0.0, 0.0, 1.0])
    swing = 0.25 * np.stack([np.sin(2.1 * t + rng.uniform(0, 6, joints)), np.cos(1.7 * t + rng.uniform(0, 6, joints)),
                             np.broadcast_to(0.3 * np.sin(2.9 * t), (frames, joints))], axis=-1)
    return base + swing + np.concatenate([0.4 * t, 0 * t, 0 * t], axis=1)[:, None, :]


def _observed(cams, joints, early, rng, noise_px=1.0):
    """Keypoints (C, F, K, 2) as each camera's file holds them: camera c started early[c] frames before
    the others, so its file frame i shows instant i - early[c]."""
    S = max(early)
    F = joints.shape[0] - S
    kp = np.stack([np.stack([c.project(joints[i - e + S]) for i in range(F)]) for c, e in zip(cams, early)])
    return kp + rng.normal(0, noise_px, kp.shape), np.full(kp.shape[:3], 0.9)


@pytest.mark.parametrize("early", [(0, 0, 0, 0), (0, 3, 0, 0), (2, 0, 5, 0), (0, 0, 0, 7), (1, 1, 1, 0)])
def test_known_offsets_are_found(rng, early):
    """A camera that started e frames early needs frame_offset e (relative to the one that started last)."""
    cams = _ring_cameras()
    kp, vis = _observed(cams, _moving_joints(rng, frames=70), early, rng)
    found = estimate_offsets(cams, [c.name for c in cams], [0, 0, 0, 0], kp, vis, max_offset=8)
    assert [r.offset for r in found] == list(np.asarray(early) - min(early))
    assert all(abs(r.fractional - r.shift) < 0.5 and r.confident for r in found)
    assert all(r.ratio > 1.0 for r in found)


def test_the_takes_own_offsets_are_the_starting_point(rng):
    """Files read with offsets (2, 0, 0, 0) that already undo camera 1's early start: nothing changes."""
    cams = _ring_cameras()
    kp, vis = _observed(cams, _moving_joints(rng, frames=70), (0, 0, 0, 0), rng)
    found = estimate_offsets(cams, [c.name for c in cams], [2, 0, 0, 0], kp, vis, max_offset=8)
    assert [r.offset for r in found] == [2, 0, 0, 0] and [r.shift for r in found] == [0, 0, 0, 0]


def test_a_still_subject_is_not_confident(rng):
    cams = _ring_cameras()
    joints = np.repeat(_moving_joints(rng, frames=1), 40, axis=0)
    kp, vis = _observed(cams, joints, (0, 0, 0, 0), rng)
    found = estimate_offsets(cams, [c.name for c in cams], [0, 0, 0, 0], kp, vis, max_offset=5)
    assert [r.offset for r in found] == [0, 0, 0, 0] and not any(r.confident for r in found)


def test_too_few_cameras_or_frames():
    cams = _ring_cameras(1)
    with pytest.raises(InputError, match="at least 2 cameras"):
        estimate_offsets(cams, ["a"], [0], np.zeros((1, 40, 12, 2)), np.ones((1, 40, 12)), 4)
    with pytest.raises(InputError, match="too short"):
        estimate_offsets(_ring_cameras(), list("abcd"), [0] * 4, np.zeros((4, 12, 12, 2)), np.ones((4, 12, 12)), 4)


def _linked_take(tmp_path, offsets=None):
    """The shared real take as a Pose2Sim folder of links (and a take.json with `offsets`, if given)."""
    root = shared_path("real", "pose2sim_single")
    take = tmp_path / "take"
    take.mkdir()
    os.symlink(root / "videos", take / "videos")
    os.symlink(root / "calibration", take / "calibration")
    if offsets is not None:
        cameras = {f"cam0{c + 1}": {"video": f"videos/cam0{c + 1}.mp4", "frame_offset": o}
                   for c, o in enumerate(offsets)}
        (take / "take.json").write_text(json.dumps({"format": "skintrack-take", "version": 1,
                                                    "calibration": "calibration/Calib.qca.txt",
                                                    "cameras": cameras}))
    return take


@pytest.mark.skipif(not blazepose.available(), reason="ai-edge-litert (the 'person' extra) is not installed")
def test_the_real_take_synchronises_whatever_offsets_it_is_read_with(tmp_path, capsys):
    """The shared real take: cam03 is about 3 frames late (its README). Read with cam02 4 frames late
    (take.json), the offsets found are the same; --write puts them in take.json, --json prints them."""
    from skintrack.cli import main
    from skintrack.take.take import open_take

    take = _linked_take(tmp_path, offsets=[0, 4, 0, 0])
    assert main(["take", "sync", str(take), "--max-offset", "6", "--json", "--write"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert found["cam01"] == found["cam02"] == found["cam04"] == 0 and 2 <= found["cam03"] <= 4, found
    written = json.loads((take / "take.json").read_text())
    assert {n: c["frame_offset"] for n, c in written["cameras"].items()} == found
    assert open_take(take, truncate=True).n_frames == 100 - found["cam03"]


def test_write_offsets_creates_a_take_json_for_a_pose2sim_folder(tmp_path):
    from skintrack.take.sync import write_offsets
    from skintrack.take.take import open_take

    take = open_take(_linked_take(tmp_path))
    path = write_offsets(take, {"cam01": 0, "cam02": 0, "cam03": 3, "cam04": 0})
    reopened = open_take(path.parent, truncate=True)
    assert [f.frame_offset for f in reopened.layout.cameras] == [0, 0, 3, 0] and reopened.n_frames == 97
    assert reopened.camera_names == take.camera_names
    with pytest.raises(InputError, match="every camera"):
        write_offsets(take, {"cam01": 0})


def test_the_tracking_runs_watch_warns_once_about_a_late_camera(rng, caplog):
    import logging
    from types import SimpleNamespace

    from skintrack.cues.person import KEYPOINT_NAMES
    from skintrack.take.sync import SyncWatch
    from skintrack.track.keypoint_start import KEYPOINT_BONES

    cams = _ring_cameras()
    kp, vis = _observed(cams, _moving_joints(rng, frames=60), (0, 0, 3, 0), rng)
    limbs = [KEYPOINT_NAMES.index(n) for n in KEYPOINT_BONES]
    watch = SyncWatch("TAKE", [c.name for c in cams], cams, window=40)
    with caplog.at_level(logging.WARNING):
        for f in range(kp.shape[1]):
            people = []
            for c in range(4):
                full_kp, full_vis = np.full((33, 2), np.nan), np.zeros(33)
                full_kp[limbs], full_vis[limbs] = kp[c, f], vis[c, f]
                people.append(SimpleNamespace(person=SimpleNamespace(keypoints_px=full_kp, visibility=full_vis)))
            watch.add(SimpleNamespace(cameras=people))
    assert [r.offset for r in watch.result] == [0, 0, 3, 0]
    assert caplog.text.count("look out of sync") == 1 and "skintrack take sync TAKE --write" in caplog.text


def _hull_masks(cams, joints, early):
    """Silhouettes (C, F) of the moving joints' convex hull, as each camera's file holds them (as
    `_observed`): the hull's outline in a view is the convex hull of the joints' projections."""
    import cv2

    S = max(early)
    F = joints.shape[0] - S
    masks = []
    for cam, e in zip(cams, early):
        row = []
        for i in range(F):
            uv = cam.project(joints[i - e + S])
            mask = np.zeros((cam.height, cam.width), np.uint8)
            cv2.fillConvexPoly(mask, cv2.convexHull(np.round(uv).astype(np.int32)), 255)
            row.append(mask)
        masks.append(row)
    return masks


@pytest.mark.parametrize("early", [(0, 0, 0, 0), (0, 3, 0, 0), (2, 0, 5, 0), (1, 1, 1, 0)])
def test_known_offsets_are_found_from_silhouettes(rng, early):
    from skintrack.take.sync import estimate_offsets_from_tangents, silhouette_tangents

    cams = _ring_cameras()
    masks = _hull_masks(cams, _moving_joints(rng, frames=60), early)
    tangents = np.stack([silhouette_tangents(cams, [m[f] for m in masks]) for f in range(len(masks[0]))])
    assert np.isfinite(tangents[:, 0, 1]).all()  # the ring's epipoles lie outside the hull
    result = estimate_offsets_from_tangents(cams, [c.name for c in cams], [0] * 4, tangents, max_offset=4)
    assert [r.offset for r in result] == list(early)
    assert all(r.confident for r in result)


def test_silhouette_tangents_touch_the_other_views_outline(rng):
    """At one instant each tangent point lies on the epipolar line of the other camera's (within the
    masks' rasterisation), and a silhouette cut by the image's edge gives none."""
    from skintrack.take.sync import _essential, silhouette_tangents

    cams = _ring_cameras()
    masks = [m[0] for m in _hull_masks(cams, _moving_joints(rng, frames=1), (0, 0, 0, 0))]
    t = silhouette_tangents(cams, masks)
    for a, b in [(0, 1), (0, 2), (1, 3)]:
        lines = t[a, b] @ _essential(cams[a], cams[b]).T
        d = np.abs(t[b, a] @ lines.T) / np.hypot(lines[:, 0], lines[:, 1]) * 900.0
        assert min(d[0, 0] + d[1, 1], d[0, 1] + d[1, 0]) < 4.0  # px, two points
    cut = masks[0].copy()
    cut[-1, :] = 255
    assert np.isnan(silhouette_tangents(cams, [cut] + masks[1:])[0]).all()


def test_the_watch_warns_about_a_late_camera_from_keyed_silhouettes(rng, caplog):
    import logging
    from types import SimpleNamespace

    from skintrack.take.sync import SyncWatch

    cams = _ring_cameras()
    masks = _hull_masks(cams, _moving_joints(rng, frames=60), (0, 0, 0, 3))
    watch = SyncWatch("TAKE", [c.name for c in cams], cams, window=40, cues="silhouettes")
    with caplog.at_level(logging.WARNING):
        for f in range(len(masks[0])):
            watch.add(SimpleNamespace(cameras=[SimpleNamespace(mask=m[f], person=None) for m in masks]))
    assert [r.offset for r in watch.result] == [0, 0, 0, 3]
    assert caplog.text.count("look out of sync") == 1 and "3 +3.0" in caplog.text


def test_a_keyed_take_synchronises_from_its_silhouettes_without_the_person_model(tmp_path, capsys, monkeypatch):
    """The shared walk (chroma room) read with camera 02 3 frames early and 04 one frame early
    (take.json): `take sync` finds the offsets that undo it from the silhouettes alone (auto), with
    the person model unavailable."""
    from skintrack.cli import main

    walk = shared_path("takes", "walk_131_01")
    monkeypatch.setattr(blazepose, "available", lambda: False)
    cams = {n: {"video": str(walk / "videos" / f"{n}.mp4"), "frame_offset": o}
            for n, o in {"01": 0, "02": 3, "03": 0, "04": 1}.items()}
    (tmp_path / "take.json").write_text(json.dumps({"format": "skintrack-take", "version": 1,
                                                    "calibration": str(walk), "cameras": cams}))
    assert main(["take", "sync", str(tmp_path), "--max-offset", "4", "--window", "60", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"01": 0, "02": 0, "03": 0, "04": 0}
