"""The second pass (`skintrack.track.second_pass`): stretches that look lost, tracked backwards."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from skintrack.synth.procedural import stepping_motion
from skintrack.synth.take_writer import SynthConfig, render_take
from skintrack.track.second_pass import (
    SecondPassConfig,
    Stretch,
    lost_flags,
    lost_stretches,
    second_pass,
    switch_frame,
)


def test_stretches_run_from_the_next_good_frame_back_through_the_margin():
    frames = np.arange(100, 130)
    lost = np.zeros(30, bool)
    lost[[5, 6, 7, 15, 16, 28, 29]] = True
    got = lost_stretches(frames, lost, margin=4, max_frames=60)
    # 5-7 from 8 with 4 frames of margin (1-4); 15-16 from 17, its margin stopped at the previous origin 8;
    # 28-29 lost to the end: nothing to start from.
    assert got == [Stretch(101, 107, 108), Stretch(111, 116, 117)]


def test_a_stretch_holds_at_most_max_frames():
    lost = np.zeros(50, bool)
    lost[10:40] = True
    assert lost_stretches(np.arange(50), lost, margin=10, max_frames=12) == [Stretch(29, 39, 40)]
    assert lost_stretches(np.arange(50), lost, margin=10, max_frames=60) == [Stretch(0, 39, 40)]
    assert lost_stretches(np.arange(50), np.zeros(50, bool), 10, 60) == []
    with pytest.raises(Exception, match="margin"):
        SecondPassConfig(margin=-1)


def test_the_switch_is_where_the_summed_pde_is_lowest():
    fwd = np.array([5.0, 5.0, 20.0, 30.0, 30.0])
    bwd = np.array([9.0, 6.0, 8.0, 7.0, 6.0])
    assert switch_frame(fwd, bwd) == 2  # forward 0-1, backward 2-4
    assert switch_frame(bwd, fwd) == 5  # the forward poses are the better ones throughout
    assert switch_frame(np.ones(3), np.ones(3)) == 3  # a tie keeps the forward poses
    # One change only: per frame it would be forward, backward, forward (4 %); one switch gives 1 + 2 + 40.
    assert switch_frame(np.array([1.0, 50.0, 1.0]), np.array([40.0, 2.0, 40.0])) == 1
    assert switch_frame(np.array([np.inf, 9.0]), np.array([5.0, 5.0])) == 0


@pytest.fixture(scope="module")
def tracked(tmp_path_factory, builtin_model):
    """A small take of the built-in subject, tracked forward (nothing looks lost there)."""
    from skintrack.track.run import run_track

    out = tmp_path_factory.mktemp("second_pass")
    theta = stepping_motion(builtin_model, seconds=0.6, fps=21.0, rest_frames=3, blend_frames=4)
    cfg = SynthConfig(model="builtin", motion="procedural", output=str(out / "take"), image_scale=0.5, codec="png",
                      rest_frames=3, blend_frames=4, texture_size=512)
    take = render_take(builtin_model, theta, cfg, progress=False)
    result = run_track(take.take, "builtin", out / "run", progress=False, exports=())
    return take, result, out / "run"


def _forward_step(take_dir, result):
    from skintrack.cues.from_take import extractor_for_take, resolve_silhouettes
    from skintrack.model.load import load_model
    from skintrack.take.take import open_take
    from skintrack.track.scene import Scene
    from skintrack.track.tracker import FrameStep, TrackConfig, solver_for_take

    take = open_take(take_dir)
    config = TrackConfig()
    config = dataclasses.replace(config, cues=resolve_silhouettes(take, config.cues))
    model = load_model("builtin")
    scene = Scene.of_take(take, model, take.init.world_from_model, (), config.render_vertices, None)
    run = FrameStep(scene, config, solver_for_take(take, config), config.loss.for_silhouettes(config.cues.silhouette.method),
                    0, np.zeros(model.n_dofs))
    return take, run, extractor_for_take(take, config.cues)


def test_a_frame_left_missing_a_part_looks_lost_to_the_second_pass(tracked):
    """The second pass reads each frame's missed parts as the forward loss test does: a frame whose final
    estimate leaves a part uncovered in 2 cameras is tracked back; in one camera, or below the share, not."""
    from skintrack.track.recovery import LossConfig

    _, result, _ = tracked
    forward = result.frames
    loss = LossConfig()
    assert not lost_flags(forward, loss).any()
    missed = np.zeros_like(forward.missed)
    missed[6, :2] = loss.missed_part_percent + 0.5
    missed[8, 0] = 20.0
    missed[9, :] = loss.missed_part_percent - 0.5
    flags = lost_flags(dataclasses.replace(forward, missed=missed), loss)
    assert np.flatnonzero(flags).tolist() == [6]
    assert not lost_flags(dataclasses.replace(forward, missed=missed), LossConfig(missed_part_percent=0.0)).any()


def test_frames_made_to_look_lost_are_tracked_back_onto_the_subject(tracked):
    take_result, result, out = tracked
    diagnostics = json.loads((out / "diagnostics.json").read_text())
    assert diagnostics["second_pass"] is None  # the forward pass lost nothing
    forward = result.frames
    n = len(forward)
    take, run, extractor = _forward_step(take_result.take, result)
    # Frames 9-11 given a wrong pose (the arms flung up) and the PDE a lost frame has.
    bad = forward.theta.copy()
    arm_dofs = [i for i, name in enumerate(run.scene.model.dof_names) if "upperarm" in name]
    bad[9:12, arm_dofs] += 1.2
    pde = forward.pde.copy()
    pde[9:12] = 60.0
    broken = dataclasses.replace(forward, theta=bad, pde=pde)
    try:
        first = second_pass(take, run, broken, extractor)
        again = second_pass(take, run, broken, extractor)
    finally:
        extractor.close()
    assert first.stretches == (Stretch(0, 11, 12),)  # 10 frames of margin, clipped at the run's start
    assert first.lost_before == 3 and first.lost_after == 0
    assert set(range(9, 12)) <= set(first.replaced.tolist())
    merged = first.checkpoint
    scene = run.scene
    for f in range(9, 12):
        err = np.linalg.norm(scene.joints_world(merged.theta[f]) - scene.joints_world(forward.theta[f]), axis=1)
        assert err.mean() < 0.02, (f, err.mean())  # back on the forward pass's (good) track
    untouched = np.setdiff1d(np.arange(n), first.replaced)
    np.testing.assert_array_equal(merged.theta[untouched], broken.theta[untouched])
    assert np.all(merged.seconds >= broken.seconds) and merged.seconds[:12].sum() > broken.seconds[:12].sum()
    # Deterministic: a resumed run repeats it exactly.
    np.testing.assert_array_equal(again.checkpoint.theta, merged.theta)
