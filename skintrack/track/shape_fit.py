"""Fit the subject's shape (per-bone scales, `skintrack.model.shape`) and pose to one frame's silhouettes.

A calibration step before tracking, for a model that does not match its subject exactly. The unknowns
are one uniform scale of the whole body, three scale factors per bone group (`scale_groups`: left and
right tied, end bones with their parent) and the pose theta; the
objective is the solver's: silhouette correspondences (point-to-line, robust and camera-balanced
weights) recomputed each round, then bounded LM with them held fixed, plus priors pulling the scales
towards 1 and the pose towards its start. The pose part of the Jacobian is the model's analytic one; the
shape part is exact too, because posed points are affine in the scales for a fixed pose
(`skintrack.model.shape.shaped_points_jacobian`).

The frame should show the subject in an open pose (A- or T-pose: limbs apart from the body in every
camera), as at the start of a session.

Measured on the benchmark's 2 s walk (`skintrack bench` takes; 85 scored frames), tracked with
anny_neutral.glb and the matches' former half-pixel border offset, PDE % / MPJPE mm: the take of
anny_female_short.glb 9.87 / 22.2 unfitted, 4.32 / 10.1 fitted; the take of anny_neutral.glb itself
2.96 / 3.5 unfitted, 3.68 / 6.0 fitted (one frame's silhouettes do not pin every scale: the fit drifts
a little where the model was right). Variants measured on the same two takes (mismatched / exact):
group scales alone with sigma 0.1 and end bones fitted on their own 4.95 / 12.5 and 3.81 / 8.1; border
offset 0 in the fit alone 4.63 / 12.0 and 3.59 / 7.0. The tracker now matches keyed silhouettes with
offset 0 (`TrackConfig.keyed_border_offset_px`), and the fit with it; the benchmark with it is in
docs/history/benchmark-2026-12.md.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from skintrack.errors import InputError
from skintrack.model.shape import scale_groups, shaped_points_jacobian
from skintrack.track.correspondence import Correspondences
from skintrack.track.lm import LMConfig, minimize_bounded_lm
from skintrack.track.matching import silhouette_correspondences
from skintrack.track.residuals import model_points, point_residuals, prior_residuals, theta_jacobian
from skintrack.track.solver import SolverConfig, weighted_correspondences
from skintrack.track.views import RenderMesh, render_views

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ShapeFitConfig:
    """Rounds, priors and bounds of the shape fit."""

    #: ICP-style rounds at most (silhouette correspondences recomputed at the current shape and pose).
    rounds: int = 40
    #: Stop once the mean cost of a round's fresh matches at its start has not fallen below the lowest so far
    #: by `min_gain` (relative) for this many rounds, and return the state of that lowest (0: run every
    #: round, return the last). Re-matching makes the rounds jitter about the optimum rather than settle.
    #: Measurements: docs/history/settings.md.
    patience: int = 3
    #: The relative fall of that cost that counts as progress.
    min_gain: float = 0.01
    #: LM iterations per round.
    inner_iterations: int = 8
    #: A bone's scales are u * d_g: one uniform scale u of the whole body, times three factors d_g of its
    #: group. Prior (u - 1) / sigma_global (dimensionless). Higher: the body's size follows the silhouettes more.
    sigma_global: float = 0.2
    #: Prior (d_g - 1) / sigma on each group factor (dimensionless). Higher: proportions follow the silhouettes more.
    sigma: float = 0.05
    #: Lower bound of u and of each d_g.
    lower: float = 0.7
    #: Upper bound of u and of each d_g.
    upper: float = 1.4
    #: Pose prior towards the start pose per rotation DoF (radians); looser than tracking's, as the start
    #: pose was stated for another body.
    prior_sigma_rotation: float = 1.0
    #: The same per translation DoF (metres).
    prior_sigma_translation: float = 0.3
    #: End bones (toes, hands, head) share their parent's scales (`scale_groups`).
    tie_end_bones: bool = True

    def __post_init__(self) -> None:
        if self.rounds < 1 or self.inner_iterations < 1:
            raise InputError("shape fit rounds and inner_iterations must be at least 1")
        if self.patience < 0 or not 0.0 <= self.min_gain < 1.0:
            raise InputError(f"shape fit patience must be >= 0 and min_gain in [0, 1), got {self.patience}, "
                             f"{self.min_gain}")
        if not 0 < self.lower <= 1.0 <= self.upper or not (self.sigma > 0 and self.sigma_global > 0):
            raise InputError(f"shape fit needs 0 < lower <= 1 <= upper and sigmas > 0, got lower {self.lower}, "
                             f"upper {self.upper}, sigma {self.sigma}, sigma_global {self.sigma_global}")


@dataclass(frozen=True)
class ShapeCheckConfig:
    """When the shape is fitted before tracking, and when a fitted shape is kept (`run.check_subject_shape`).

    Measurements behind the defaults: docs/history/settings.md ("ShapeCheckConfig").
    """

    #: A run whose mean PDE ends above this (percent) without a shape fit is told that the model may not be
    #: its subject's.
    hint_pde: float = 6.0
    #: With fit_shape "auto", the shape is fitted where the model at the start pose disagrees with the first
    #: frame's silhouettes by more than this PDE (percent)...
    check_pde: float = 6.0
    #: ...and by more than this on average along the observed outline (pixels: disagreeing pixels over border
    #: pixels, all cameras), which does not grow as images shrink.
    check_band_px: float = 1.0
    #: A fitted shape is kept only where its PDE at the fitted frame is at most this fraction of the model as
    #: loaded (the lower of its PDE at the start pose and after the same fit of the pose alone).
    fit_gain: float = 2.0 / 3.0
    #: With person silhouettes the gain is taken above the PDE an exact model would still have against an
    #: outline this uncertain (pixels; `run.outline_floor_pde`).
    person_outline_px: float = 2.0

    def __post_init__(self) -> None:
        if not 0.0 < self.fit_gain <= 1.0:
            raise InputError(f"fit_gain must lie in (0, 1], got {self.fit_gain}")
        if min(self.hint_pde, self.check_pde, self.check_band_px, self.person_outline_px) < 0.0:
            raise InputError("the shape check's thresholds must be >= 0")


@dataclass(frozen=True, eq=False)
class ShapeFit:
    """Result of `fit_shape`.

    Attributes:
        bone_scales: (B, 3) float64 scales against the model as loaded (`BodyModel.reshaped`).
        theta: (D,) float64 pose at the fitted frame.
        cost_start, cost: the weighted cost of the first round at the start and of the returned state
            (its round's fresh matches, or with `patience` 0 the last round's at its end).
        rounds, iterations: rounds run and LM iterations over all of them.
    """

    bone_scales: np.ndarray
    theta: np.ndarray
    cost_start: float
    cost: float
    rounds: int
    iterations: int


def _expand(q: np.ndarray, groups: Sequence[Sequence[int]], n_bones: int) -> np.ndarray:
    """(B, 3) bone scales from the shape vector q = [u, d_0 (3,), d_1 (3,), ...] (1 + 3 G,)."""
    s = np.ones((n_bones, 3))
    for g, bones in enumerate(groups):
        s[list(bones)] = q[1 + 3 * g : 4 + 3 * g]
    return q[0] * s


def _shape_jacobian_points(model, theta, q: np.ndarray, groups, unique: np.ndarray) -> np.ndarray:
    """d posed points / d q: (U, 3, 1 + 3 G), exact (`shaped_points_jacobian`: points are affine in the scales)."""
    per_bone = shaped_points_jacobian(model, theta, unique)  # (U, 3, B, 3)
    per_group = np.concatenate([per_bone[:, :, list(bones), :].sum(axis=2) for bones in groups], axis=-1)  # (U, 3, 3G)
    # s = u d: d/du = sum_g d/d(s_g) d_g, d/d(d_g) = u d/d(s_g).
    return np.concatenate([per_group @ q[1:][:, None], q[0] * per_group], axis=-1)


def fit_shape(
    model,
    cameras: Sequence,
    world_from_model: np.ndarray,
    theta_start: np.ndarray,
    borders: Sequence,
    config: ShapeFitConfig = ShapeFitConfig(),
    solver: SolverConfig = SolverConfig(),
    mesh: RenderMesh | None = None,
    floor=None,
    fit_scales: bool = True,
) -> ShapeFit:
    """Fit bone scales and the pose of one frame to its observed silhouette borders.

    Args:
        model: a `BodyModel` (its `shape_base` is what is scaled); cameras: the take's cameras.
        world_from_model: (4, 4) float64 placement; theta_start: (D,) float64 start pose.
        borders: per camera the observed `BorderMap` (None for a camera without one).
        solver: the tracker's solver settings (silhouette matching, robust loss, raster scale).
        mesh: the `RenderMesh` rendered for the correspondences (default the model's own).
        fit_scales: False holds every scale at 1 and fits the pose alone, with the same objective: the
            reference a fitted shape has to beat (`skintrack.track.run.fit_subject_shape`).
    """
    base = model.shape_base
    groups = scale_groups(base.bone_names, base.parents if config.tie_end_bones else None)
    n_shape = 1 + 3 * len(groups)
    if mesh is None:
        mesh = RenderMesh.of_model(base)
    theta0 = base.clip(np.asarray(theta_start, dtype=np.float64))
    sigma_pose = np.where(np.array([d.kind == "trans" for d in base.dofs]),
                          config.prior_sigma_translation, config.prior_sigma_rotation)
    lower = np.concatenate([np.full(n_shape, config.lower if fit_scales else 1.0), base.lower])
    upper = np.concatenate([np.full(n_shape, config.upper if fit_scales else 1.0), base.upper])
    x = np.concatenate([np.ones(n_shape), theta0])
    ones = np.ones(n_shape)
    sigma_shape = np.full(n_shape, config.sigma)
    sigma_shape[0] = config.sigma_global
    iterations, cost_start, cost, rounds = 0, float("nan"), float("nan"), 0
    best_x, best_cost, best_mean, since_best = x, float("nan"), np.inf, 0
    for rounds in range(1, config.rounds + 1):
        s, theta = _expand(x[:n_shape], groups, base.n_bones), x[n_shape:]
        current = base.reshaped(s)
        views = render_views(current, theta, world_from_model, cameras, scale=solver.raster_scale, mesh=mesh,
                             floor=floor)
        sil = silhouette_correspondences(views, borders, solver.silhouette)
        if len(sil) == 0:
            raise InputError("no silhouette correspondences for the shape fit (is the subject in view?)")
        sil_w = weighted_correspondences(current, theta, world_from_model, cameras, sil, solver.silhouette_weight,
                                         solver)

        def fun(xx, with_jacobian, sil_w=sil_w):
            return _residuals(base, groups, xx, n_shape, world_from_model, cameras, sil_w,
                              (ones, sigma_shape, theta0, sigma_pose), with_jacobian, fit_scales)

        result = minimize_bounded_lm(fun, x, lower, upper,
                                     LMConfig(max_iterations=config.inner_iterations,
                                              cost_rtol=solver.lm_cost_rtol))
        if rounds == 1:
            cost_start = result.initial_cost
        if config.patience > 0:
            mean = result.initial_cost / len(sil)  # this round's matches at its start: the state x
            if mean < best_mean * (1.0 - config.min_gain):
                best_x, best_cost, best_mean, since_best = x, result.initial_cost, mean, 0
            else:
                since_best += 1
                if since_best >= config.patience:
                    break
        iterations += result.iterations
        x, cost = result.x, result.cost
    if config.patience > 0:
        x, cost = best_x, best_cost
    bone_scales = _expand(x[:n_shape], groups, base.n_bones)
    return ShapeFit(bone_scales=bone_scales, theta=x[n_shape:].copy(), cost_start=float(cost_start),
                    cost=float(cost), rounds=rounds, iterations=iterations)


def _residuals(base, groups, x, n_shape, world_from_model, cameras, corr: Correspondences, priors,
               with_jacobian: bool, fit_scales: bool = True):
    """Stacked (silhouette, shape prior, pose prior) residuals at x = [group scales, theta] and their Jacobian.
    Without `fit_scales` the scales are held at 1 (their bounds): the model as loaded, zero columns for them."""
    q, theta = x[:n_shape], x[n_shape:]
    unique, inverse = corr.unique_vertices
    # Only the correspondences' vertices are read below: the others are left unscaled.
    model = base.reshaped(_expand(q, groups, base.n_bones), unique) if fit_scales else base
    points = model_points(model, theta, corr)
    r_sil, rows = point_residuals(points, world_from_model, cameras, corr, with_jacobian)
    ones, sigma_shape, theta0, sigma_pose = priors
    r_shape, J_shape_prior = prior_residuals(q, ones, sigma_shape, with_jacobian)
    r_pose, J_pose_prior = prior_residuals(theta, theta0, sigma_pose, with_jacobian)
    r = np.concatenate([r_sil.reshape(-1), r_shape, r_pose])
    if not with_jacobian:
        return r, None
    n, p = r_sil.shape
    J_theta = theta_jacobian(model, theta, corr, rows)
    d = len(theta)
    J = np.zeros((len(r), n_shape + d))
    if fit_scales:
        dv = _shape_jacobian_points(base, theta, q, groups, unique)  # (U, 3, S)
        b = corr.bary
        dpoints = sum(b[:, m, None, None] * dv[inverse[:, m]] for m in range(3))  # (N, 3, S)
        J[: n * p, :n_shape] = np.einsum("npk,nks->nps", rows, dpoints).reshape(n * p, n_shape)
    J[: n * p, n_shape:] = J_theta.reshape(n * p, d)
    J[n * p : n * p + n_shape, :n_shape] = J_shape_prior
    J[n * p + n_shape :, n_shape:] = J_pose_prior
    return r, J
