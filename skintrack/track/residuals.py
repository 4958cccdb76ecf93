"""Residual blocks. Each returns (residuals, Jacobian with respect to theta) and is tested alone.

* `projection_residuals`: reprojection of model surface points into their cameras against observed
  pixels, point-to-point (2 residuals each) or point-to-line along a normal (1 each); Jacobian =
  d projection / d world point  x  world_from_model rotation  x  d skinned point / d theta, fused in
  one numba kernel (`surface_projection`); `model_points`, `point_residuals` (from given model points,
  with d residual / d point) and `theta_jacobian` are the same steps one by one, for callers that
  change the points (the shape fit) and as the kernel's reference in tests.
* `prior_residuals`: (theta - theta_ref) / sigma, a Tikhonov pull towards a reference pose.
* `robust_sqrt_weights`: iteratively-reweighted least-squares weights of the Huber and Cauchy losses.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from skintrack.track.correspondence import Correspondences
from skintrack.track.surface_projection import CameraArrays, surface_residuals
from skintrack.track.views import project_vertices


def model_points(model, theta: np.ndarray, corr: Correspondences) -> np.ndarray:
    """Skinned model points of `corr`: (N, 3) float64, model frame (no Jacobian)."""
    unique, inverse = corr.unique_vertices
    verts = model.vertices(theta, unique)
    return _blend(verts, inverse, corr)


def _blend(verts: np.ndarray, inverse: np.ndarray, corr: Correspondences) -> np.ndarray:
    """Points of `corr` from its unique vertices' positions (U, 3) (barycentric blend on the surface)."""
    if corr.at_vertex:
        return verts[inverse[:, 0]]
    b = corr.bary
    return b[:, 0:1] * verts[inverse[:, 0]] + b[:, 1:2] * verts[inverse[:, 1]] + b[:, 2:3] * verts[inverse[:, 2]]


def model_points_and_jacobian(model, theta: np.ndarray, corr: Correspondences) -> tuple[np.ndarray, np.ndarray]:
    """Skinned model points of `corr` and their Jacobian, model frame.

    Returns:
        points_model: (N, 3) float64; jac: (N, 3, D) float64 = d points_model / d theta.
    """
    unique, inverse = corr.unique_vertices
    verts, jac_v = model.vertices_and_jacobian(theta, unique)
    if corr.at_vertex:
        return verts[inverse[:, 0]], jac_v[inverse[:, 0]]
    b = corr.bary
    points = _blend(verts, inverse, corr)
    jac = (b[:, 0, None, None] * jac_v[inverse[:, 0]] + b[:, 1, None, None] * jac_v[inverse[:, 1]]
           + b[:, 2, None, None] * jac_v[inverse[:, 2]])
    return points, jac


def projection_residuals(
    model,
    theta: np.ndarray,
    world_from_model: np.ndarray,
    cameras: Sequence,
    corr: Correspondences,
    with_jacobian: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Weighted reprojection residuals of `corr` at pose `theta`.

    Args:
        model: a `BodyModel`; theta: (D,) float64.
        world_from_model: (4, 4) float64 placement of the model in the world.
        cameras: the take's cameras (`Camera.project_with_jacobian`), indexed by corr.camera_ids, or
            their `CameraArrays` for this world_from_model (built once by a caller that calls often).
    Returns:
        r: (N * p,) float64 with p = corr.residuals_per_point, in pixels times weight;
        J: (N * p, D) float64, or None when not asked for.
    """
    n = len(corr)
    p = corr.residuals_per_point
    d = len(theta)
    if n == 0:
        return np.zeros(0), (np.zeros((0, d)) if with_jacobian else None)
    if isinstance(cameras, CameraArrays):
        arrays = cameras
    else:
        arrays = CameraArrays.of(cameras, world_from_model)
    r, J = surface_residuals(model.skin_state(theta), arrays, corr, with_jacobian)
    return r.reshape(-1), (None if J is None else J.reshape(n * p, d))


def theta_jacobian(model, theta: np.ndarray, corr: Correspondences, rows: np.ndarray) -> np.ndarray:
    """(N, p, D) float64 d residual / d theta from rows (N, p, 3) = d residual / d model point."""
    if corr.at_vertex:
        return model.row_jacobian(theta, corr.vertex_ids[:, :1], np.ones((len(corr), 1)), rows)
    return model.row_jacobian(theta, corr.vertex_ids, corr.bary, rows)


def point_residuals(
    points_model: np.ndarray,
    world_from_model: np.ndarray,
    cameras: Sequence,
    corr: Correspondences,
    with_rows: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Weighted reprojection residuals of given model points against `corr`'s targets.

    Args:
        points_model: (N, 3) float64 the correspondences' model points, model frame.
        world_from_model: (4, 4) float64; cameras: indexed by corr.camera_ids.
    Returns:
        r: (N, p) float64 (p = corr.residuals_per_point), pixels times weight;
        rows: (N, p, 3) float64 d r / d points_model, or None when not asked for.
    """
    n = len(corr)
    p = corr.residuals_per_point
    R = world_from_model[:3, :3]
    points_world = points_model @ R.T + world_from_model[:3, 3]
    r = np.zeros((n, p))
    rows = np.zeros((n, p, 3)) if with_rows else None
    for c in np.unique(corr.camera_ids):
        sel = np.flatnonzero(corr.camera_ids == c)
        if with_rows:
            uv, juv, z = cameras[c].project_with_jacobian(points_world[sel])
        else:
            uvz = project_vertices(points_world[sel], cameras[c])
            uv, z = uvz[:, :2], uvz[:, 2]
        w = corr.weights[sel] * (z > 1e-6)
        err = uv - corr.targets_px[sel]
        if corr.normals_px is not None:
            nrm = corr.normals_px[sel]
            r[sel, 0] = w * np.sum(nrm * err, axis=1)
            if with_rows:
                # d(n . uv)/d point_model = n^T J_uv R
                rows[sel, 0] = w[:, None] * (np.einsum("nc,nck->nk", nrm, juv) @ R)
        else:
            r[sel] = w[:, None] * err
            if with_rows:
                rows[sel] = w[:, None, None] * (juv @ R)
    return r, rows


def prior_residuals(
    theta: np.ndarray, theta_ref: np.ndarray, sigma: np.ndarray, with_jacobian: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """(theta - theta_ref) / sigma and its Jacobian diag(1 / sigma); sigma (D,) > 0 (inf disables a DoF)."""
    inv = 1.0 / np.asarray(sigma, dtype=np.float64)
    r = (theta - theta_ref) * inv
    return r, (np.diag(inv) if with_jacobian else None)


def robust_sqrt_weights(residual_norms: np.ndarray, loss: str, scale: float) -> np.ndarray:
    """IRLS weights (applied to residuals, i.e. the square roots of the loss weights).

    Args:
        residual_norms: (N,) float64 length of each correspondence's residual, pixels.
        loss: "l2" (all ones), "huber" or "cauchy"; scale: the loss's scale in pixels.
    """
    e = np.asarray(residual_norms, dtype=np.float64) / scale
    if loss == "l2":
        return np.ones_like(e)
    if loss == "huber":
        return np.sqrt(np.where(e <= 1.0, 1.0, 1.0 / np.maximum(e, 1e-12)))
    if loss == "cauchy":
        return np.sqrt(1.0 / (1.0 + e * e))
    raise ValueError(f"unknown robust loss {loss!r} (choose l2, huber or cauchy)")


def stack(blocks: Sequence[tuple[np.ndarray, np.ndarray | None]], n_dofs: int, with_jacobian: bool):
    """Concatenate residual blocks into one (r (M,), J (M, D) or None)."""
    r = np.concatenate([b[0] for b in blocks]) if blocks else np.zeros(0)
    if not with_jacobian:
        return r, None
    J = np.concatenate([b[1] for b in blocks], axis=0) if blocks else np.zeros((0, n_dofs))
    return r, J
