"""End to end on the built-in subject: film a procedural motion, track it, check it against the truth.

Also: resuming an interrupted run continues where it stopped and changes no finished frame.
"""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest

from skintrack.synth.procedural import stepping_motion
from skintrack.synth.take_writer import SynthConfig, render_take
from skintrack.track.checkpoint import CHECKPOINT_NAME, finished_frames
from skintrack.track.run import run_track, shape_fit_accepted, shape_hint
from skintrack.track.shape_fit import ShapeCheckConfig

CHECK = ShapeCheckConfig()


@pytest.fixture(scope="module")
def small_take(tmp_path_factory, builtin_model):
    out = tmp_path_factory.mktemp("take")
    theta = stepping_motion(builtin_model, seconds=0.6, fps=21.0, rest_frames=3, blend_frames=4)
    cfg = SynthConfig(model="builtin", motion="procedural", output=str(out), image_scale=0.5, codec="png",
                      rest_frames=3, blend_frames=4, texture_size=512)
    result = render_take(builtin_model, theta, cfg, progress=False)
    return result


def _mpjpe_mm(out_dir, gt_path) -> np.ndarray:
    m = np.load(out_dir / "motion.npz")
    g = np.load(gt_path)
    return np.linalg.norm(m["bone_heads_world"] - g["bone_heads_world"][: len(m["theta"])], axis=2).mean(1) * 1000


def test_tracks_procedural_motion(small_take, tmp_path):
    result = run_track(small_take.take, "builtin", tmp_path / "out", progress=False)
    err = _mpjpe_mm(tmp_path / "out", small_take.gt)
    assert len(err) == small_take.n_frames
    assert err.mean() < 25.0 and err.max() < 50.0, err
    assert np.nanmean(result.frames.pde) < 12.0
    for name in ("motion.npz", "diagnostics.json", "config.json", "motion.bvh", "joints.csv"):
        assert (tmp_path / "out" / name).is_file()
    motion = np.load(tmp_path / "out" / "motion.npz")
    assert motion["theta"].shape == (small_take.n_frames, 46)
    assert motion["pde"].shape == (small_take.n_frames, 4)


def test_resume_continues_after_the_last_finished_frame(small_take, tmp_path):
    out = tmp_path / "out"
    first = run_track(small_take.take, "builtin", out, stop=5, progress=False, exports=())
    assert (out / CHECKPOINT_NAME).exists() and len(first.frames) == 5
    full = run_track(small_take.take, "builtin", out, stop=8, progress=False, exports=())
    assert len(full.frames) == 8
    np.testing.assert_array_equal(full.frames.theta[:5], first.frames.theta)
    # Each frame's missed parts are kept through the resume (the second pass's loss test reads them).
    assert full.frames.missed.shape == full.frames.pde.shape and np.all(np.isfinite(full.frames.missed))
    np.testing.assert_array_equal(full.frames.missed[:5], first.frames.missed)
    # Same frames, other arguments: refused rather than mixed in.
    from skintrack.errors import InputError
    from skintrack.track.tracker import TrackConfig

    with pytest.raises(InputError, match=r"other arguments.*\(changed: config\)"):
        run_track(small_take.take, "builtin", out, stop=8, config=TrackConfig(prediction="previous"),
                  progress=False, exports=())
    # The shape check's thresholds change a run's result: saved in config.json, part of the fingerprint.
    assert json.loads((out / "config.json").read_text())["config"]["shape_check"]["fit_gain"] == CHECK.fit_gain
    with pytest.raises(InputError, match=r"\(changed: config\)"):
        run_track(small_take.take, "builtin", out, stop=8, config=TrackConfig(shape_check=ShapeCheckConfig(fit_gain=0.5)),
                  progress=False, exports=())
    # Another version of skintrack would not go on with this run's frames either.
    import skintrack.track.tracker as tracker_module

    assert json.loads((out / "config.json").read_text())["config"]["prediction"] != "previous"  # not clobbered
    original = tracker_module.__version__
    tracker_module.__version__ = original + ".other"
    try:
        with pytest.raises(InputError, match=r"\(changed: skintrack_version\)"):
            run_track(small_take.take, "builtin", out, stop=8, progress=False, exports=())
    finally:
        tracker_module.__version__ = original


def test_camera_subset(small_take, tmp_path):
    from skintrack.track.tracker import TrackConfig

    result = run_track(small_take.take, "builtin", tmp_path / "out", stop=4, config=TrackConfig(cameras=("02", "04")),
                       progress=False, exports=())
    motion = np.load(tmp_path / "out" / "motion.npz")
    assert list(motion["camera_names"]) == ["02", "04"] and motion["pde"].shape == (4, 2)
    assert _mpjpe_mm(tmp_path / "out", small_take.gt).max() < 50.0
    assert len(result.frames) == 4


def test_the_background_samples_are_decoded_once_a_run(small_take, tmp_path, monkeypatch):
    """The choice of silhouettes ("auto": is the chroma key fit?) decodes the take's background samples, and
    the cue extractor keys its backgrounds from those: one spread of samples a run, for the run's cameras
    (the first frame's quick look apart)."""
    from skintrack.take.take import Take
    from skintrack.track.tracker import TrackConfig

    spreads = []
    original = Take.sample_images

    def counted(self, frames, camera_indices=None, on_problem=None):
        frames = list(frames)
        if len(frames) > 1:
            spreads.append((tuple(frames), None if camera_indices is None else tuple(camera_indices)))
        return original(self, frames, camera_indices, on_problem)

    monkeypatch.setattr(Take, "sample_images", counted)
    run_track(small_take.take, "builtin", tmp_path / "out", stop=3, config=TrackConfig(cameras=("02", "04")),
              progress=False, exports=())
    assert len(spreads) == 1 and spreads[0][1] == (1, 3), spreads
    assert json.loads((tmp_path / "out" / "config.json").read_text())["config"]["cues"]["silhouette"]["method"] \
        == "chroma"


def test_fit_shape_keeps_the_subjects_own_model_unless_it_helps(small_take, tmp_path):
    from skintrack.track.tracker import TrackConfig

    out = tmp_path / "out"
    run_track(small_take.take, "builtin", out, stop=4, config=TrackConfig(fit_shape="on"), progress=False, exports=())
    shape = json.loads((out / "shape.json").read_text())
    assert shape["frame"] == 0 and len(shape["bone_scales"]) == 22
    reference = min(np.mean(shape["pde_before"]), np.mean(shape["pde_pose_only"]))
    assert shape["accepted"] == (np.mean(shape["pde_after"]) <= CHECK.fit_gain * reference)
    scales = np.load(out / "motion.npz")["bone_scales"]
    assert np.array_equal(scales, np.ones((22, 3))) != shape["accepted"]
    assert _mpjpe_mm(out, small_take.gt).max() < 50.0
    # The default shape check: the subject's own model agrees with the first frame, nothing is fitted.
    default = tmp_path / "default"
    run_track(small_take.take, "builtin", default, stop=2, progress=False, exports=())
    check = json.loads((default / "shape.json").read_text())
    assert not check["fitted"] and np.mean(check["pde_before"]) <= CHECK.check_pde
    assert np.array_equal(np.load(default / "motion.npz")["bone_scales"], np.ones((22, 3)))


def test_fit_shape_tracks_another_subject_better(tmp_path, builtin_model, caplog):
    """A take of a taller, longer-legged subject, tracked with the built-in model, with and without the fit."""
    from skintrack.export import load_motion_model
    from skintrack.export.motion import read_motion
    from skintrack.track.tracker import TrackConfig

    m = builtin_model
    scales = np.full((m.n_bones, 3), 1.06)
    for b, name in enumerate(m.bone_names):
        if name.startswith(("upperleg", "lowerleg")):
            scales[b, 1] *= 1.05  # along the bone
    subject = m.reshaped(scales)
    theta = stepping_motion(subject, seconds=0.3, fps=21.0, rest_frames=3, blend_frames=3)
    cfg = SynthConfig(model="builtin", motion="procedural", output=str(tmp_path / "take"), image_scale=0.5,
                      codec="png", rest_frames=3, blend_frames=3, texture_size=512)
    take = render_take(subject, theta, cfg, progress=False)
    plain, fitted = tmp_path / "plain", tmp_path / "fitted"
    with caplog.at_level(logging.WARNING, logger="skintrack.track.run"):
        plain_run = run_track(take.take, "builtin", plain, stop=6, config=TrackConfig(fit_shape="off"),
                              progress=False, exports=())
    hinted = "may not have the subject's shape" in caplog.text
    assert hinted == (np.nanmean(plain_run.frames.pde) > CHECK.hint_pde)
    assert not (plain / "shape.json").exists()
    # The default shape check finds the model off at the first frame and fits it.
    run_track(take.take, "builtin", fitted, stop=6, progress=False, exports=("bvh",))
    shape = json.loads((fitted / "shape.json").read_text())
    assert shape["fitted"] and shape["accepted"] and np.mean(shape["pde_before"]) > CHECK.check_pde
    assert shape["band_px"] > CHECK.check_band_px
    err_plain, err_fit = _mpjpe_mm(plain, take.gt), _mpjpe_mm(fitted, take.gt)
    assert err_fit.mean() < 0.5 * err_plain.mean() and err_fit.mean() < 15.0, (err_plain, err_fit)
    motion = read_motion(fitted)
    assert motion.bone_scales is not None
    model_fit = load_motion_model(motion)
    assert abs(model_fit.subject_height() - subject.subject_height()) < 0.015  # the start was 10+ cm off
    assert m.subject_height() < subject.subject_height() - 0.1
    legs = [b for b, name in enumerate(m.bone_names) if name.startswith(("upperleg", "lowerleg"))]
    assert np.all(motion.bone_scales[legs, 1] > 1.03)  # longer along the bone
    # What the exports and the report load is the fitted model: its joints are the motion's.
    model = model_fit
    joints = model.pose(motion.theta).joints @ motion.world_from_model[:3, :3].T + motion.world_from_model[:3, 3]
    assert np.allclose(joints, motion.bone_heads_world, atol=1e-9)
    assert (fitted / "motion.bvh").is_file()


def test_shape_hint_only_for_a_high_pde_without_the_fit():
    from skintrack.track.tracker import TrackConfig

    low = np.full((5, 4), CHECK.hint_pde - 0.5)
    high = np.full((5, 4), CHECK.hint_pde + 0.5)
    high[0] = np.nan  # empty silhouettes do not count
    off = TrackConfig(fit_shape="off")
    assert shape_hint(low, off) is None
    assert "--fit-shape auto" in shape_hint(high, off)
    # With the shape check on, the first frame was judged (and the fit tried where the model disagreed).
    assert shape_hint(high, TrackConfig()) is None and shape_hint(high, TrackConfig(fit_shape="on")) is None
    assert shape_hint(np.full((2, 4), np.nan), off) is None


def test_keyed_silhouettes_get_their_own_border_offset(small_take):
    import dataclasses

    from skintrack.cues.extract import CueConfig
    from skintrack.cues.silhouette import SilhouetteConfig
    from skintrack.take.take import open_take
    from skintrack.cues.from_take import masks_are_silhouettes
    from skintrack.track.tracker import TrackConfig, solver_for_take

    def with_method(method):
        return TrackConfig(cues=dataclasses.replace(CueConfig(), silhouette=dataclasses.replace(SilhouetteConfig(),
                                                                                               method=method)))

    take = open_take(small_take.take)
    assert not take.has_masks  # "auto" keys this take
    masks, keyed = with_method("take"), with_method("chroma")
    assert masks_are_silhouettes(take, masks.cues) and not masks_are_silhouettes(take, keyed.cues)
    assert not masks_are_silhouettes(take, TrackConfig().cues)
    assert solver_for_take(take, masks).silhouette.border_offset_px == 0.5
    assert solver_for_take(take, keyed).silhouette.border_offset_px == keyed.keyed_border_offset_px == 0.0
    same = dataclasses.replace(keyed, keyed_border_offset_px=None)
    assert solver_for_take(take, same) is same.solver


def test_tracks_a_spin_through_a_half_turn(tmp_path, builtin_model):
    """The subject turns about the vertical through 180 degrees and on to 348: the root's exp-map
    coordinates must not run into their box limits (+-200 degrees a component), nor its constant-velocity
    prediction jump by a turn where the tracked pose is re-expressed at the half turn."""
    from skintrack.track.tracker import TrackConfig

    m = builtin_model
    (root_dofs,) = m.free_rotations
    root = m.dofs[root_dofs[0]].bone
    A = np.stack([m.dofs[j].axis for j in root_dofs], axis=1)  # omega (root rest frame) = A theta
    P = m.rig.model_from_bone_rest[root][:3, :3]
    speed = np.deg2rad(np.concatenate([np.zeros(2), [6.0, 12.0], np.full(22, 15.0)]))
    angles = np.cumsum(speed)  # 0 .. 348 degrees
    theta = np.zeros((len(angles), m.n_dofs))
    for f, a in enumerate(angles):
        theta[f, root_dofs] = A.T @ (P.T @ (m.up_axis * a))  # turn about the model's up at the root joint
        theta[f] = m.canonical(theta[f])
    cfg = SynthConfig(model="builtin", motion="procedural", output=str(tmp_path / "take"), image_scale=0.5,
                      codec="png", rest_frames=2, blend_frames=0, texture_size=512)
    take = render_take(m, theta, cfg, progress=False)
    out = tmp_path / "out"
    run_track(take.take, "builtin", out, config=TrackConfig(recovery=False), progress=False, exports=())
    err = _mpjpe_mm(out, take.gt)
    assert np.rad2deg(angles[-1]) > 340.0
    assert err.max() < 15.0, err.round(1)


def test_prediction_goes_on_through_the_half_turn(builtin_model):
    """Frames at 170 and 185 degrees about the axis of the root DoF ry, the second stored re-expressed as -175:
    the constant-velocity start is 200 degrees (stored as -160), not a jump back by a turn."""
    from skintrack.track.checkpoint import Checkpoint
    from skintrack.track.tracker import predict_start

    m = builtin_model
    (root_dofs,) = m.free_rotations
    ry = root_dofs[1]
    ck = Checkpoint.empty("fp", m.n_dofs, 1)
    for deg in (170.0, 185.0):
        theta = np.zeros(m.n_dofs)
        theta[ry] = np.deg2rad(deg)
        ck = ck.appended(len(ck), m.canonical(theta), np.zeros(1), 0, 0.0, np.zeros(1, np.int64),
                         np.zeros(1, np.int64), 0.0)
    assert np.isclose(np.rad2deg(ck.theta[-1][ry]), -175.0)
    start = predict_start(ck, "constant_velocity", m)
    assert np.isclose(np.rad2deg(start[ry]), -160.0), np.rad2deg(start[ry])
    assert np.allclose(np.delete(start, ry), 0.0)
    assert np.array_equal(predict_start(ck, "previous", m), ck.theta[-1])


def test_a_fitted_shape_must_beat_the_model_as_loaded_by_a_third():
    # The reference is the lower of the start pose's and the pose-only fit's PDE (NaN cameras ignored).
    assert shape_fit_accepted([40.0, 38.0], [8.0, 9.0], [3.0, 4.0])
    assert not shape_fit_accepted([3.8, 3.8], [4.1, 4.1], [2.9, 2.9])  # 0.76 of the model as loaded
    assert not shape_fit_accepted([40.0, 40.0], [3.0, 3.0], [2.5, 2.5])  # the pose alone explains it
    ref = 6.0
    assert shape_fit_accepted([ref, np.nan], [9.0, np.nan], [CHECK.fit_gain * ref, 1.0 * np.nan])
    assert not shape_fit_accepted([ref], [9.0], [CHECK.fit_gain * ref + 1e-6])


def test_a_run_killed_three_times_and_resumed_equals_the_uninterrupted_run(small_take, tmp_path):
    """SIGKILL at three random frames (and random moments within them), resumed each time: the motion
    is the uninterrupted run's, to 1e-9 (the checkpoint holds the KLT tracks; prediction and recovery
    read only finished frames)."""
    import signal
    import subprocess
    import sys
    import time

    whole = run_track(small_take.take, "builtin", tmp_path / "whole", progress=False, exports=())
    n = len(whole.frames)
    rng = np.random.default_rng(11)
    kill_after = sorted(rng.choice(np.arange(2, n - 1), size=3, replace=False).tolist())
    out = tmp_path / "resumed"
    code = ("import sys; from skintrack.track.run import run_track\n"
            "run_track(sys.argv[1], 'builtin', sys.argv[2], progress=False, exports=())\n")
    done_before = 0
    for k in kill_after:
        proc = subprocess.Popen([sys.executable, "-c", code, str(small_take.take), str(out)])
        t0 = time.monotonic()
        while finished_frames(out) < k and proc.poll() is None and time.monotonic() - t0 < 300:
            time.sleep(0.005)
        time.sleep(float(rng.uniform(0.0, 0.05)))  # somewhere inside the next frame
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        reached = finished_frames(out)
        assert proc.returncode == -signal.SIGKILL and done_before < reached < n, (k, reached)
        done_before = reached
    resumed = run_track(small_take.take, "builtin", out, progress=False, exports=())
    assert len(resumed.frames) == n
    assert np.max(np.abs(resumed.frames.theta - whole.frames.theta)) <= 1e-9
    np.testing.assert_array_equal(resumed.frames.frame_indices, whole.frames.frame_indices)


def test_a_long_run_saves_its_checkpoint_at_most_once_a_second(small_take, tmp_path, monkeypatch):
    """Rewriting the checkpoint costs time in proportion to the frames done: past the first frames it
    is saved at most every CHECKPOINT_SECONDS, and always after the last frame."""
    import skintrack.track.tracker as tracker_module
    from skintrack.track.checkpoint import Checkpoint

    saved = []
    original = Checkpoint.save
    monkeypatch.setattr(Checkpoint, "save", lambda self, out: (saved.append(len(self)), original(self, out)))
    monkeypatch.setattr(tracker_module, "CHECKPOINT_EVERY_FRAME_UP_TO", 2)
    monkeypatch.setattr(tracker_module, "CHECKPOINT_SECONDS", 1e9)
    result = run_track(small_take.take, "builtin", tmp_path / "out", stop=8, progress=False, exports=())
    assert saved == [1, 2, 8] and len(result.frames) == 8
