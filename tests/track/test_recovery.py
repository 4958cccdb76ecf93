"""Failure detection on PDE / correspondence histories, and recovery from wrong poses."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.cues.border import BorderMap
from skintrack.errors import InputError
from skintrack.track.correspondence import Correspondences
from skintrack.track.recovery import (
    LossConfig,
    RecoveryConfig,
    chain_dofs,
    detect_loss,
    loss_reason,
    mirrored_chain,
    pointed_chain,
    recover,
    start_hypotheses,
    turned_about_up,
)
from skintrack.track.scene import Scene
from skintrack.track.solver import SolverConfig, solve_frame
from skintrack.track.views import missed_parts, render_views

UP = np.array([0.0, 0.0, 1.0])
#: A recovered pose's mean joint error against the truth (metres), and its knee angle error (radians).
RECOVERED_MPJPE_M = 0.01
RECOVERED_KNEE_RAD = np.deg2rad(5.0)


def _steady(rng, frames=20, cameras=4, level=6.0):
    return level + rng.normal(0.0, 0.4, (frames, cameras))


def test_steady_history_is_not_lost(rng):
    pde = _steady(rng)
    n = np.full((20, 4), 300) + rng.integers(-20, 20, (20, 4))
    assert not detect_loss(pde, n)
    assert loss_reason(pde, None) is None


def test_pde_spike_is_lost(rng):
    pde = _steady(rng)
    pde[-1] = [20.0, 18.0, 7.0, 6.0]
    assert detect_loss(pde, None)
    assert "running median" in loss_reason(pde, None)
    # A spike older than the latest frame is history, not a loss now.
    assert not detect_loss(np.vstack([pde, _steady(rng, 1)]), None)


def test_small_rise_and_short_history_are_not_lost(rng):
    pde = _steady(rng)
    pde[-1] = 9.0  # 9% < 1.8 x 6%: a rise, not a spike
    assert not detect_loss(pde, None)
    short = np.array([[5.0, 5.0], [12.0, 12.0]])
    assert not detect_loss(short, None)  # one earlier frame: only the ceiling (15 %) applies
    assert detect_loss(np.array([[5.0, 5.0], [28.0, 32.0]]), None)
    assert not detect_loss(np.array([[5.0, 5.0], [28.0, 32.0]]), None, LossConfig(pde_ceiling=40.0))


def test_a_limb_lost_at_a_low_pde_level_is_lost(rng):
    """At the exact model's level (about 3 %), a forearm folded into the body raises the PDE by 3 points:
    above 1.8 x the median and the median + 2.5 points."""
    pde = 2.8 + rng.normal(0.0, 0.3, (20, 4))
    pde[-1] = 5.9
    assert detect_loss(pde, None)
    pde[-1] = 4.6
    assert not detect_loss(pde, None)


@pytest.fixture(scope="module")
def folded_forearm(builtin_model, world_from_model, cameras):
    """True pose: the rest pose, arms out and straight; estimate: the right elbow bent fully, the
    forearm folded back along the upper arm. Returns the true silhouettes and both poses' views."""
    m = builtin_model
    truth = np.zeros(m.n_dofs)
    masks = [v.mask() for v in render_views(m, truth, world_from_model, cameras)]
    folded = truth.copy()
    elbow = m.dof_names.index("lowerarm01.R.flex")
    folded[elbow] = m.upper[elbow]
    return masks, render_views(m, truth, world_from_model, cameras), render_views(m, folded, world_from_model, cameras)


def test_a_folded_forearm_is_a_missed_part_where_the_pde_says_nothing(folded_forearm):
    """The real forearm sticks out of the model's silhouette in every camera that sees it: the largest
    uncovered region is a forearm's share of the silhouette, while at the true pose nothing is left. A
    running median that has drifted up with the estimate does not see it."""
    masks, at_truth, at_folded = folded_forearm
    config = LossConfig()
    right = missed_parts(at_truth, masks, config.missed_part_opening_px)
    wrong = missed_parts(at_folded, masks, config.missed_part_opening_px)
    assert np.all(right < 0.2), right
    assert np.sum(wrong >= config.missed_part_percent) >= config.missed_part_cameras, wrong
    assert np.all(wrong < 15.0), wrong  # a forearm, not the body
    from skintrack.track.views import views_pde

    drifted = np.tile(views_pde(at_folded, masks), (20, 1))  # the history has followed the estimate
    assert loss_reason(drifted, None, config) is None
    assert "missed in" in loss_reason(drifted, None, config, wrong)
    assert loss_reason(drifted, None, config, right) is None
    # Off, or seen in fewer cameras than asked: not lost.
    assert loss_reason(drifted, None, LossConfig(missed_part_percent=0.0), wrong) is None
    assert loss_reason(drifted, None, LossConfig(missed_part_cameras=len(wrong) + 1), wrong) is None


def test_missed_parts_leave_out_the_outlines_misfit(builtin_model, world_from_model, cameras):
    """A silhouette a few pixels wider than the model all round (a keyed outline, a shape a little off)
    misses no part; an empty one gives NaN; a mask of another size is refused."""
    import cv2

    views = render_views(builtin_model, np.zeros(builtin_model.n_dofs), world_from_model, cameras)
    wider = [cv2.dilate(v.mask().view(np.uint8), np.ones((5, 5), np.uint8)) for v in views]
    assert np.all(missed_parts(views, wider, 7) == 0.0)
    # The same band with a blob of 30 x 30 pixels stuck to it: the blob, not the band, is the missed part.
    blob = [w.copy() for w in wider]
    ys, xs = np.nonzero(blob[0])
    blob[0][ys.min() - 30:ys.min(), xs.min():xs.min() + 30] = 1
    got = missed_parts(views, blob, 7)
    assert got[0] == pytest.approx(100.0 * 900 / np.count_nonzero(blob[0]), rel=0.05) and np.all(got[1:] == 0.0)
    empty = [np.zeros_like(w) for w in wider]
    assert np.all(np.isnan(missed_parts(views, empty, 7)))
    with pytest.raises(ValueError, match="raster image"):
        missed_parts(views, [w[:-1] for w in wider], 7)


def test_correspondence_collapse_is_lost(rng):
    pde = _steady(rng)
    n = np.full(20, 1200)
    n[-1] = 300
    assert detect_loss(pde, n)
    assert "correspondences" in loss_reason(pde, n)
    n[-1] = 900
    assert not detect_loss(pde, n)


def test_cameras_without_silhouette_are_ignored(rng):
    pde = _steady(rng)
    pde[:, 2] = np.nan
    assert not detect_loss(pde, None)
    pde[-1, :] = np.nan
    assert not detect_loss(pde, None)


def test_loss_bad_input():
    with pytest.raises(InputError, match="pde_history"):
        detect_loss(np.zeros(5), None)
    with pytest.raises(InputError, match="n_correspondences"):
        detect_loss(np.zeros((5, 2)), np.zeros(4))
    with pytest.raises(InputError, match="collapse_fraction"):
        LossConfig(collapse_fraction=1.5)
    with pytest.raises(InputError, match="missed_part"):
        LossConfig(missed_part_cameras=0)
    with pytest.raises(InputError, match="missed must be"):
        loss_reason(np.zeros((5, 2)), None, LossConfig(), np.zeros(3))


def test_a_long_run_is_judged_frame_by_frame_from_its_window_alone(rng):
    """Each frame's test reads its `window` frames before it, so judging every frame of a long run costs
    in proportion to its length (it was quadratic: 125 s for 3000 frames)."""
    import time

    from skintrack.track.recovery import loss_reason, loss_reasons

    config = LossConfig()
    pde = rng.uniform(2.0, 4.0, (2000, 4))
    pde[1500] = 40.0
    n = np.full(2000, 400)
    t = time.perf_counter()
    reasons = loss_reasons(pde, n, config)
    assert time.perf_counter() - t < 20.0
    assert [i for i, r in enumerate(reasons) if r] == [1500]
    for i in (5, 700, 1500, 1999):
        tail = slice(max(0, i - config.window), i + 1)
        assert loss_reason(pde[: i + 1], n[: i + 1], config) == loss_reason(pde[tail], n[tail], config)


def test_chains_and_mirroring(builtin_model, rng):
    m = builtin_model
    names = m.dof_names
    leg = {names[j].rsplit(".", 1)[0] for j in chain_dofs(m, "upperleg01.L")}
    assert leg == {"upperleg01.L", "lowerleg01.L", "foot.L", "toe1-1.L"}
    theta = np.zeros(m.n_dofs)
    right_arm = chain_dofs(m, "upperarm01.R")
    theta[right_arm] = rng.uniform(-0.4, 0.4, len(right_arm))
    theta = m.clip(theta)
    mirrored = mirrored_chain(m, theta, "upperarm01.L")
    J = m.pose(mirrored).joints
    flip = np.array([-1.0, 1.0, 1.0])  # the model's x is the subject's left
    for side in ("upperarm01", "lowerarm01", "wrist"):
        left, right = m.bone_names.index(f"{side}.L"), m.bone_names.index(f"{side}.R")
        np.testing.assert_allclose(J[left], J[right] * flip, atol=1e-9)
    with pytest.raises(InputError, match="no bone"):
        chain_dofs(m, "tail")
    assert mirrored_chain(m, theta, "spine05") is None


def test_turn_about_up_rotates_the_body_about_the_root(builtin_model, world_from_model, rng):
    m = builtin_model
    theta = m.clip(rng.normal(0.0, 0.2, m.n_dofs))
    turned = turned_about_up(m, world_from_model, theta, np.deg2rad(30.0), UP)
    R, t = world_from_model[:3, :3], world_from_model[:3, 3]
    before = m.pose(theta).joints @ R.T + t
    after = m.pose(turned).joints @ R.T + t
    c, s = np.cos(np.deg2rad(30.0)), np.sin(np.deg2rad(30.0))
    Q = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(after, (before - before[0]) @ Q.T + before[0], atol=1e-9)


def test_pointed_chain_points_the_bone_and_straightens_the_rest(builtin_model, rng):
    m = builtin_model
    theta = m.clip(rng.normal(0.0, 0.3, m.n_dofs) * np.array([d.kind == "rot" for d in m.dofs]))
    names = m.bone_names
    b, child = names.index("upperarm01.L"), names.index("lowerarm01.L")
    own = np.array([j for j, d in enumerate(m.dofs) if d.bone == b])
    wide = m.__class__(rig=m.rig, dofs=tuple(d.__class__(d.name, d.bone, d.kind, d.axis, -10.0, 10.0) for d in m.dofs),
                       merges=m.merges, up_axis=m.up_axis)  # no box: the pointing itself is checked
    for target in (np.array([0.0, 0.0, 1.0]), np.array([1.0, -1.0, 1.0]) / np.sqrt(3.0), np.array([0.0, -1.0, 0.0])):
        out = pointed_chain(wide, theta, "upperarm01.L", target)
        frames = wide.pose(out).model_from_bone
        bone_dir = frames[child, :3, 3] - frames[b, :3, 3]
        in_parent = frames[m.parents[b], :3, :3].T @ (bone_dir / np.linalg.norm(bone_dir))
        assert np.isclose(in_parent @ target, 1.0, atol=1e-9)
        below = np.setdiff1d(chain_dofs(m, "upperarm01.L"), own)
        assert np.all(out[below] == 0.0)
        others = np.setdiff1d(np.arange(m.n_dofs), chain_dofs(m, "upperarm01.L"))
        assert np.array_equal(out[others], theta[others])
        boxed = pointed_chain(m, theta, "upperarm01.L", target)  # with the box: clipped into it
        assert np.all(boxed >= m.lower) and np.all(boxed <= m.upper)
    assert pointed_chain(m, theta, "root", np.array([0.0, 1.0, 0.0])) is None  # no parent


def test_hypotheses_skip_duplicates(builtin_model, world_from_model):
    m = builtin_model
    hyps = start_hypotheses(m, world_from_model, np.zeros(m.n_dofs), UP)
    # At rest every chain is at rest and symmetric already: only the turns are new.
    assert [n for n, _ in hyps] == ["previous", "turn:-30", "turn:+30"]
    wide = RecoveryConfig(directions=True, passes=2)
    pointed = [n for n, _ in start_hypotheses(m, world_from_model, np.zeros(m.n_dofs), UP, wide)
               if n.startswith("point:")]
    for bone in RecoveryConfig().limb_roots:
        count = sum(n.startswith(f"point:{bone}:") for n in pointed)
        if bone.startswith("upper"):  # 14, less any that the box clips onto another
            assert 10 <= count <= 14, (bone, count)
        else:  # an elbow or a knee (one DoF) cannot be pointed
            assert count == 0, (bone, count)


@pytest.fixture(scope="module")
def stuck_knee(builtin_model, world_from_model, cameras):
    """True pose: the left thigh forward with a straight knee; estimate: that knee at its flexion limit."""
    m = builtin_model
    truth = np.zeros(m.n_dofs)
    truth[m.dof_names.index("upperleg01.L.flex")] = 0.3
    truth[m.dof_names.index("upperarm01.R.flex")] = 0.4
    masks = [v.mask() for v in render_views(m, truth, world_from_model, cameras)]
    knee = m.dof_names.index("lowerleg01.L.flex")
    stuck = truth.copy()
    stuck[knee] = m.upper[knee]
    return truth, stuck, masks, [BorderMap.from_mask(x) for x in masks], knee


def test_tracker_alone_stays_stuck(builtin_model, world_from_model, cameras, stuck_knee):
    truth, stuck, _, borders, knee = stuck_knee
    sol = solve_frame(builtin_model, cameras, world_from_model, stuck, Correspondences.empty(), borders,
                      SolverConfig(outer_iterations=6))
    assert abs(sol.theta[knee] - truth[knee]) > np.deg2rad(60.0)


@pytest.mark.slow
def test_recovery_straightens_a_stuck_knee(builtin_model, world_from_model, cameras, stuck_knee):
    m = builtin_model
    truth, stuck, masks, borders, knee = stuck_knee
    result = recover(Scene.of_cameras(m, cameras, world_from_model), stuck, borders, masks)
    assert abs(result.theta[knee] - truth[knee]) < RECOVERED_KNEE_RAD, np.degrees(result.theta[knee])
    mpjpe = np.linalg.norm(m.pose(result.theta).joints - m.pose(truth).joints, axis=1).mean()
    assert mpjpe < RECOVERED_MPJPE_M, mpjpe
    assert result.hypothesis.startswith(("reset:upperleg01.L", "reset:lowerleg01.L", "mirror:upperleg01.L",
                                         "mirror:lowerleg01.L"))
    previous = next(c for c in result.candidates if c.name == "previous")
    assert previous.theta is not None and previous.pde > result.mean_pde + 3.0
    assert np.all(result.theta >= m.lower) and np.all(result.theta <= m.upper)
    # The hypotheses are screened and refined independently: one thread gives exactly what two give.
    serial = recover(Scene.of_cameras(m, cameras, world_from_model), stuck, borders, masks, RecoveryConfig(workers=1))
    assert serial.hypothesis == result.hypothesis and np.array_equal(serial.theta, result.theta)
    assert [c.name for c in serial.candidates] == [c.name for c in result.candidates]
    assert [c.screen_pde for c in serial.candidates] == [c.screen_pde for c in result.candidates]


def test_recover_bad_input(builtin_model, world_from_model, cameras, stuck_knee):
    _, stuck, masks, borders, _ = stuck_knee
    with pytest.raises(InputError, match="theta_prev"):
        recover(Scene.of_cameras(builtin_model, cameras, world_from_model), stuck[:-1], borders, masks)
    with pytest.raises(InputError, match="one border and one mask"):
        recover(Scene.of_cameras(builtin_model, cameras, world_from_model), stuck, borders[:2], masks)
    with pytest.raises(InputError, match="max_refined"):
        RecoveryConfig(max_refined=0)
    with pytest.raises(InputError, match="workers"):
        RecoveryConfig(workers=0)


@pytest.mark.slow
def test_the_last_good_frame_is_refined_whatever_it_screens(builtin_model, world_from_model, cameras):
    """A fast motion: the lost estimate has three limbs wrong, out of reach of any one chain's reset or
    mirror, while the last good frame's pose, a step behind the truth, refines onto it."""
    m = builtin_model
    ix = m.dof_names.index
    truth = np.zeros(m.n_dofs)
    for name, value in (("upperarm01.R.flex", 1.2), ("lowerarm01.R.flex", 1.4), ("upperleg01.L.flex", 0.5),
                        ("lowerleg01.L.flex", 0.6)):
        truth[ix(name)] = value
    masks = [v.mask() for v in render_views(m, truth, world_from_model, cameras)]
    borders = [BorderMap.from_mask(x) for x in masks]
    last = truth.copy()
    for name, value in (("upperarm01.R.flex", 0.9), ("upperleg01.L.flex", 0.3), ("lowerleg01.L.flex", 0.4)):
        last[ix(name)] = value
    lost = truth.copy()
    for name, value in (("upperarm01.R.twist", m.upper[ix("upperarm01.R.twist")]), ("upperarm01.R.abd", 0.9),
                        ("lowerarm01.R.flex", m.lower[ix("lowerarm01.R.flex")]), ("upperleg01.L.flex", -0.3),
                        ("lowerleg01.L.flex", m.upper[ix("lowerleg01.L.flex")]),
                        ("upperleg01.L.twist", m.lower[ix("upperleg01.L.twist")]), ("upperarm01.L.flex", -0.8),
                        ("lowerarm01.L.flex", m.upper[ix("lowerarm01.L.flex")])):
        lost[ix(name)] = value

    def err(theta):
        return np.linalg.norm(m.pose(theta).joints - m.pose(truth).joints, axis=1).mean()

    without = recover(Scene.of_cameras(m, cameras, world_from_model), lost, borders, masks)
    result = recover(Scene.of_cameras(m, cameras, world_from_model), lost, borders, masks, theta_last=last)
    assert err(result.theta) < RECOVERED_MPJPE_M < err(without.theta), (err(result.theta), err(without.theta))
    assert result.hypothesis == "last frame"
    refined = [c.name for c in result.candidates if c.theta is not None]
    assert "previous" in refined and "last frame" in refined
    # Refined in place of another start: the search costs what it did.
    assert len(refined) == RecoveryConfig().max_refined == len([c for c in without.candidates if c.theta is not None])
    with pytest.raises(InputError, match="theta_last"):
        recover(Scene.of_cameras(m, cameras, world_from_model), lost, borders, masks, theta_last=last[:-1])


def test_person_silhouettes_have_their_own_pde_ceiling():
    from skintrack.track.recovery import LossConfig, loss_reason

    config = LossConfig()
    history = np.full((10, 2), 18.0)  # a steady 18 %: lost against keyed silhouettes' 15 % ceiling
    assert "ceiling" in loss_reason(history, None, config)
    person = config.for_silhouettes("person")
    assert person.pde_ceiling == config.person_pde_ceiling and loss_reason(history, None, person) is None
    assert config.for_silhouettes("chroma") is config
    history[-1] = 40.0  # a spike is still a spike
    assert loss_reason(history, None, person) is not None


def test_recovery_uses_the_trackers_solver_settings_and_floor(builtin_model, world_from_model, cameras, stuck_knee,
                                                                monkeypatch):
    """A user's --robust cauchy and --iterations reach the recovery's solves, with its own rounds; the
    tracker's floor reaches the screening and the refinement (both were dropped before)."""
    from skintrack.track import recovery

    _, stuck, masks, borders, _ = stuck_knee
    seen_configs, seen_floors = [], []
    real_solve, real_render = recovery.solve_frame, recovery.render_views

    def solve(*args, floor=None, **kwargs):
        seen_configs.append(args[6])
        seen_floors.append(floor)
        return real_solve(*args, floor=floor, **kwargs)

    def render(*args, floor=None, **kwargs):
        seen_floors.append(floor)
        return real_render(*args, floor=floor, **kwargs)

    monkeypatch.setattr(recovery, "solve_frame", solve)
    monkeypatch.setattr(recovery, "render_views", render)
    scene = Scene.of_cameras(builtin_model, cameras, world_from_model, floor_height=-0.5)
    floor = scene.floor
    user = SolverConfig(robust_loss="cauchy", inner_iterations=3)
    config = RecoveryConfig(workers=1, max_refined=2)
    recover(scene, stuck, borders, masks, config, solver=user)
    assert seen_configs and all(c.robust_loss == "cauchy" and c.inner_iterations == 3 for c in seen_configs)
    assert all(c.outer_iterations == config.outer_iterations for c in seen_configs)
    assert seen_floors and all(f is floor for f in seen_floors)
