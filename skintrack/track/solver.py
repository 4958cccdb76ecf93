"""One frame's pose estimate: alternate correspondences and bounded LM (ICP-style outer loop).

At each outer iteration (round) the model is rendered at the current pose and its contour vertices
taken; a few LM steps run on the stacked residuals (flow, silhouette, temporal prior) with cue
weights, per-camera balance and robust IRLS weights. By default the contour vertices are matched to
the observed borders again at every pose the LM evaluates (`SolverConfig.dynamic_matches`); with it
off, each round's matches are held through its LM (the paper's scheme). Flow correspondences are
fixed for the frame (they are attached at theta(t-1)); those whose residual stays far above the rest
after the first round are pruned as outliers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from skintrack.errors import InputError
from skintrack.track.correspondence import Correspondences
from skintrack.track.lm import LMConfig, minimize_bounded_lm
from skintrack.track.matching import (
    ContourPoints,
    SilhouetteMatchConfig,
    contour_matches,
    contour_points,
)
from skintrack.track.residuals import prior_residuals, projection_residuals, robust_sqrt_weights, stack
from skintrack.track.surface_projection import CameraArrays, combined_rows, vertex_pixels
from skintrack.track.views import RenderMesh, render_views


@dataclass(frozen=True)
class SolverConfig:
    """Weights, robust losses and iteration counts of the per-frame minimisation."""

    #: Most ICP-style rounds a frame (the model rendered and its contour taken again each round).
    #: Higher: closer fits, slower. Measurements: docs/history/settings.md.
    outer_iterations: int = 3
    #: Most LM iterations per round. Higher: each round converges further, slower.
    inner_iterations: int = 6
    #: Weight of the flow cue's squared residuals (dimensionless, against the silhouettes'). Higher: flow
    #: counts more; 10 is the paper's. Measurements: docs/history/settings.md.
    flow_weight: float = 1.0
    #: Weight of the silhouette cue's squared residuals (dimensionless, against the flow's).
    silhouette_weight: float = 1.0
    #: Give each camera the same total weight per cue (instead of per correspondence).
    balance_cameras: bool = True
    #: Robust loss on each correspondence's residual: "l2", "huber" or "cauchy".
    robust_loss: str = "huber"
    #: Scale of the robust loss (pixels): residuals beyond it are down-weighted. Lower: outliers (a
    #: shadow, a badly keyed patch) count less, and so do large true misfits. Measurements: docs/history/settings.md.
    robust_scale_px: float = 2.0
    #: Flow outlier pruning after the first round: drop flow residuals above max(factor x median, floor).
    flow_outlier_factor: float = 4.0
    #: The floor of that pruning (pixels).
    flow_outlier_floor_px: float = 3.0
    #: Temporal prior towards the start pose: sigma of each rotation DoF (radians). Lower: a stiffer pull.
    prior_sigma_rotation: float = 0.5
    #: The same for each translation DoF (metres).
    prior_sigma_translation: float = 0.3
    #: Raster resolution for silhouette correspondences, relative to the image. Higher: finer, slower.
    raster_scale: float = 0.5
    #: Stop the outer loop when the pose changes less than this in a round (max abs over DoFs, radians or
    #: metres). Higher: fewer rounds, faster. Measurements: docs/history/settings.md.
    outer_tol: float = 1e-3
    #: Stop a round's LM when an accepted step lowers the cost by less than this fraction.
    lm_cost_rtol: float = 1e-3
    #: With held matches (`dynamic_matches` off): this many extra matchings and LM runs a round, on the same
    #: contour vertices at the new pose (no new render). Higher: closer, slower. Measurements: docs/history/settings.md.
    rematches: int = 0
    #: Match the round's contour vertices to the observed borders again at every pose the LM evaluates (as
    #: LM-ICP); off: each round's matches are held through its LM (the paper). Measurements: docs/history/settings.md.
    dynamic_matches: bool = True
    #: How contour vertices meet the observed silhouette borders (`SilhouetteMatchConfig`).
    silhouette: SilhouetteMatchConfig = field(default_factory=SilhouetteMatchConfig)

    def __post_init__(self) -> None:
        if self.rematches < 0:
            raise InputError(f"rematches must be >= 0, got {self.rematches}")
        if self.rematches and self.dynamic_matches:
            raise InputError("rematches re-match held matches: it needs dynamic_matches off (--static-matches)")


@dataclass(frozen=True, eq=False)
class FrameSolution:
    """Result of `solve_frame`.

    Attributes:
        theta: (D,) float64 estimated pose.
        cost: final weighted cost; iterations: LM iterations over all rounds; rounds: outer rounds.
        n_flow: (C,) int flow correspondences used per camera; n_silhouette: (C,) int silhouette
            correspondences per camera in the last round (with dynamic matches: at the final pose).
    """

    theta: np.ndarray
    cost: float
    iterations: int
    rounds: int
    n_flow: np.ndarray
    n_silhouette: np.ndarray


def _camera_balance(camera_ids: np.ndarray, n_cameras: int) -> np.ndarray:
    """Per-correspondence factor giving every camera the same total squared weight."""
    counts = np.bincount(camera_ids, minlength=n_cameras).astype(np.float64)
    present = counts > 0
    if not np.any(present):
        return np.ones(len(camera_ids))
    mean = counts[present].mean()
    return np.sqrt(mean / np.maximum(counts[camera_ids], 1.0))


def _residual_norms(model, theta, world_from_model, cameras, corr: Correspondences) -> np.ndarray:
    unweighted = corr.with_weights(np.ones(len(corr)))
    r, _ = projection_residuals(model, theta, world_from_model, cameras, unweighted, with_jacobian=False)
    return np.linalg.norm(r.reshape(len(corr), -1), axis=1)


def correspondence_weights(camera_ids: np.ndarray, norms: np.ndarray, cue_weight: float, n_cameras: int,
                           config: SolverConfig) -> np.ndarray:
    """(N,) float64 cue, camera-balance and robust weights of correspondences in cameras camera_ids (N,)
    int64 whose unweighted residual norms are `norms` (N,) float64, pixels."""
    w = np.full(len(camera_ids), np.sqrt(cue_weight))
    if config.balance_cameras:
        w *= _camera_balance(camera_ids, n_cameras)
    return w * robust_sqrt_weights(norms, config.robust_loss, config.robust_scale_px)


def weighted_correspondences(model, theta, world_from_model, cameras, corr, cue_weight, config: SolverConfig,
              norms: np.ndarray | None = None):
    """`corr` with cue, camera-balance and robust weights; `norms` (N,): its residual norms if known."""
    if len(corr) == 0:
        return corr
    if norms is None:
        norms = _residual_norms(model, theta, world_from_model, cameras, corr)
    return corr.with_weights(correspondence_weights(corr.camera_ids, norms, cue_weight, len(cameras), config))


@dataclass(frozen=True, eq=False)
class _Matched:
    """A round's contour points matched at one pose (`_matched_at`).

    Attributes:
        corr: the silhouette correspondences (unit weights); rows: (M,) int64 their contour point.
        norms: (M,) float64 unweighted residual norms, pixels (0 for a point at or behind its camera).
        err: (M, 2) float64 projection minus target, pixels (0 where not finite).
        jac_uv: (N, 2, D) float64 d (u, v) / d theta of every contour point, or None.
    """

    corr: Correspondences
    rows: np.ndarray
    norms: np.ndarray
    err: np.ndarray
    jac_uv: np.ndarray | None

    def residuals(self, weights: np.ndarray, with_jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Residual block (r, J) of the matches with per-match `weights` (M,): point-to-line along the
        observed normal (1 residual each) when the correspondences have normals, else point-to-point."""
        n = self.corr.normals_px
        if n is not None:
            r = weights * np.sum(n * self.err, axis=1)
            if not with_jacobian:
                return r, None
            return r, combined_rows(self.jac_uv, self.rows, weights[:, None] * n)
        r = (weights[:, None] * self.err).reshape(-1)
        if not with_jacobian:
            return r, None
        return r, (weights[:, None, None] * self.jac_uv[self.rows]).reshape(len(r), -1)


def _matched_at(model, theta, proj: CameraArrays, points: ContourPoints, borders, config: SilhouetteMatchConfig,
                with_jacobian: bool = False) -> _Matched:
    """The silhouette correspondences of `points` projected at theta (`contour_matches`), with what
    their residual block needs (the contour points' pixels and Jacobian in one kernel)."""
    d = len(theta)
    if not len(points):
        corr, rows = contour_matches(points, np.zeros((0, 2)), borders, config)
        return _Matched(corr, rows, np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2, d)) if with_jacobian else None)
    uv, jac_uv = vertex_pixels(model.skin_state(theta), proj, points.vertex_ids, points.camera_ids, with_jacobian)
    corr, rows = contour_matches(points, uv, borders, config)
    err = uv[rows] - corr.targets_px
    # A point at or behind its camera (NaN) has no residual and no gradient.
    err = np.where(np.isfinite(err), err, 0.0)
    if corr.normals_px is not None:
        norms = np.abs(np.sum(corr.normals_px * err, axis=1))
    else:
        norms = np.linalg.norm(err, axis=1)
    return _Matched(corr, rows, norms, err, jac_uv)


def solve_frame(
    model,
    cameras: Sequence,
    world_from_model: np.ndarray,
    theta_start: np.ndarray,
    flow: Correspondences,
    borders: Sequence,
    config: SolverConfig = SolverConfig(),
    theta_prior: np.ndarray | None = None,
    mesh=None,
    floor=None,
) -> FrameSolution:
    """Estimate the pose for one frame.

    Args:
        model: `BodyModel`; cameras: the take's cameras; world_from_model: (4, 4) float64.
        theta_start: (D,) float64 start pose (theta(t-1) or a prediction).
        flow: flow correspondences attached at theta(t-1) (may be empty).
        borders: per camera the observed `BorderMap` (or None).
        theta_prior: (D,) pose the temporal prior pulls towards (default theta_start).
        mesh: the `RenderMesh` rendered for the silhouette correspondences (the model's own, built
            here, when None).
        floor: a `FloorOccluder` hiding the model behind the studio floor, or None.
    """
    lower, upper = model.lower, model.upper
    theta = np.clip(np.asarray(theta_start, dtype=np.float64), lower, upper)
    ref = theta.copy() if theta_prior is None else np.asarray(theta_prior, dtype=np.float64)
    sigma = np.where(np.array([d.kind == "trans" for d in model.dofs]),
                     config.prior_sigma_translation, config.prior_sigma_rotation)
    n_cam = len(cameras)
    if mesh is None:
        mesh = RenderMesh.of_model(model)
    total_iterations = 0
    cost = 0.0
    proj = CameraArrays.of(cameras, world_from_model)  # the kernel's camera arrays, built once a frame
    sil = Correspondences.empty(config.silhouette.point_to_line)
    rounds = 0
    for rounds in range(1, config.outer_iterations + 1):
        views = render_views(model, theta, world_from_model, cameras, scale=config.raster_scale,
                             mesh=mesh, floor=floor)
        points = contour_points(views, borders, config.silhouette)
        flow, flow_w = _round_flow(model, theta, world_from_model, proj, flow, config, rounds)
        theta, cost, iterations, change, held = _round_solves(model, theta, world_from_model, proj, points, borders,
                                                              flow_w, ref, sigma, config)
        total_iterations += iterations
        sil = held if held is not None else sil
        if change < config.outer_tol:
            break
    if config.dynamic_matches and rounds:
        sil = _matched_at(model, theta, proj, points, borders, config.silhouette).corr
    return FrameSolution(
        theta=theta,
        cost=cost,
        iterations=total_iterations,
        rounds=rounds,
        n_flow=np.bincount(flow.camera_ids, minlength=n_cam),
        n_silhouette=np.bincount(sil.camera_ids, minlength=n_cam),
    )


def _round_flow(model, theta, world_from_model, proj: CameraArrays, flow: Correspondences, config: SolverConfig,
                rounds: int) -> tuple[Correspondences, Correspondences]:
    """(the flow kept, the same weighted) for round `rounds`: at the second round, the tracks whose residual
    at theta (D,) exceeds `flow_outlier_factor` x their median (at least `flow_outlier_floor_px`) go."""
    flow_norms = None
    if rounds == 2 and len(flow) > 0:
        norms = _residual_norms(model, theta, world_from_model, proj, flow)
        limit = max(config.flow_outlier_factor * float(np.median(norms)), config.flow_outlier_floor_px)
        keep = norms <= limit
        flow, flow_norms = flow.subset(keep), norms[keep]
    return flow, weighted_correspondences(model, theta, world_from_model, proj, flow, config.flow_weight, config,
                                          flow_norms)


def _round_solves(model, theta, world_from_model, proj: CameraArrays, points: ContourPoints, borders,
                  flow_w: Correspondences, ref: np.ndarray, sigma: np.ndarray, config: SolverConfig):
    """One round's bounded LM solves from theta (D,): 1 + `rematches` of them, each on the silhouette matches
    of the round's contour `points` (re-matched at every pose the LM tries, or held from its start), the
    weighted flow `flow_w` and the prior towards `ref` (D,) with sigmas (D,).

    Returns (theta, cost, LM iterations, the largest step of a DoF, the last held matches or None)."""
    n_cam = len(proj)
    total, change, cost, sil = 0, 0.0, 0.0, None

    def matched_weights(m: _Matched) -> np.ndarray:
        """(M,) cue, camera-balance and robust weights of matches `m`."""
        return correspondence_weights(m.corr.camera_ids, m.norms, config.silhouette_weight, n_cam, config)

    for _ in range(1 + config.rematches):
        # Held matches are made at the round's pose, then (re-matching steps) at each LM's result.
        held = None
        if not config.dynamic_matches:
            m = _matched_at(model, theta, proj, points, borders, config.silhouette)
            sil = m.corr
            held = m.corr.with_weights(matched_weights(m))

        def fun(x, with_jacobian, held=held):
            if held is None:
                m = _matched_at(model, x, proj, points, borders, config.silhouette, with_jacobian)
                silhouette = m.residuals(matched_weights(m), with_jacobian)
            else:
                silhouette = projection_residuals(model, x, world_from_model, proj, held, with_jacobian)
            blocks = [
                projection_residuals(model, x, world_from_model, proj, flow_w, with_jacobian),
                silhouette,
                prior_residuals(x, ref, sigma, with_jacobian),
            ]
            return stack(blocks, len(x), with_jacobian)

        result = minimize_bounded_lm(fun, theta, model.lower, model.upper,
                                     LMConfig(max_iterations=config.inner_iterations, cost_rtol=config.lm_cost_rtol))
        total += result.iterations
        change = max(change, float(np.max(np.abs(result.x - theta))))
        theta, cost = result.x, result.cost
    return theta, cost, total, change, sil
