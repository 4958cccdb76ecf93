"""Reprojection residuals of skinned surface points and their pose Jacobian in one numba kernel.

The tracker's hot path: every LM iteration evaluates `residuals.projection_residuals`, which is
LBS of the correspondences' vertices, projection into their cameras (`Camera.project_with_jacobian`:
pinhole with OpenCV distortion, `skintrack.conventions`), the weighted point-to-point or point-to-line
residual, and the chain rule to theta. Done as numpy steps per camera this cost about 2 ms a call for
~2000 correspondences, most of it temporaries; this kernel does it point by point without them.

`vertex_pixels` is the same projection for vertices without targets: their pixels and d (u, v) /
d theta, what the solver needs to match contour vertices at a pose and then weight the matches
(`combined_rows` turns the pixels' Jacobian into the matches' point-to-line rows). One camera
projection (`_pixel`) serves both kernels.

The same formulas exist as composable numpy steps (`residuals.model_points`, `residuals.point_residuals`,
`residuals.theta_jacobian`); tests check that both agree and that the Jacobian matches finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numba
import numpy as np

from skintrack.camera import distortion
from skintrack.kernels import readonly
from skintrack.model.skinning import dof_tangent, point_chains


@dataclass(frozen=True, eq=False)
class CameraArrays:
    """The take's cameras as arrays for the kernel, composed with the model's placement.

    Attributes:
        cam_from_model: (C, 3, 4) float64 = (cam_from_world @ world_from_model)[:3].
        intrinsics: (C, 5) float64 (fx, skew, cx, fy, cy), pixels.
        dist: (C, 8) float64 OpenCV coefficients (k1, k2, p1, p2, k3, k4, k5, k6).
    """

    cam_from_model: np.ndarray
    intrinsics: np.ndarray
    dist: np.ndarray

    def __len__(self) -> int:
        return int(self.cam_from_model.shape[0])

    @staticmethod
    def of(cameras: Sequence, world_from_model: np.ndarray) -> "CameraArrays":
        """From `Camera`s and world_from_model (4, 4) float64."""
        W = np.asarray(world_from_model, dtype=np.float64)
        cam_from_model = np.array([(c.cam_from_world @ W)[:3] for c in cameras]).reshape(-1, 3, 4)
        intr = np.array([[c.K[0, 0], c.K[0, 1], c.K[0, 2], c.K[1, 1], c.K[1, 2]] for c in cameras]).reshape(-1, 5)
        dist = np.array([distortion.full_coefficients(c.dist) for c in cameras]).reshape(-1, 8)
        return CameraArrays(cam_from_model, intr, dist)


#: The one distortion model (`skintrack.camera.distortion`), compiled for scalars inside the kernel.
_distort_with_jacobian = numba.njit(cache=True, nogil=True)(distortion.distort_with_jacobian)


@numba.njit(cache=True, nogil=True)
def _pixel(px, py, pz, A, intr, dist, with_jacobian, row):
    """Model point (px, py, pz) -> pixel (u, v) of a camera (A (3, 4) cam_from_model, intr (5,), dist (8,)).

    Returns (in_front, u, v); with `with_jacobian`, row (2, 3) is filled with d (u, v) / d point_model.
    A point at or behind the camera (z_cam <= 1e-6) returns in_front False and leaves row as it was.
    """
    cx_ = A[0, 0] * px + A[0, 1] * py + A[0, 2] * pz + A[0, 3]
    cy_ = A[1, 0] * px + A[1, 1] * py + A[1, 2] * pz + A[1, 3]
    cz_ = A[2, 0] * px + A[2, 1] * py + A[2, 2] * pz + A[2, 3]
    if cz_ <= 1e-6:
        return False, 0.0, 0.0
    iz = 1.0 / cz_
    xn = cx_ * iz
    yn = cy_ * iz
    # The camera's distortion and its Jacobian: `distortion.distort_with_jacobian`, compiled (skipped
    # for a camera without distortion, where it is the identity).
    if dist[0] == 0.0 and dist[1] == 0.0 and dist[2] == 0.0 and dist[3] == 0.0 and dist[4] == 0.0 \
            and dist[5] == 0.0 and dist[6] == 0.0 and dist[7] == 0.0:
        xd, yd, a, bb, cc, dd = xn, yn, 1.0, 0.0, 0.0, 1.0
    else:
        xd, yd, a, bb, cc, dd = _distort_with_jacobian(xn, yn, dist)
    fx = intr[0]
    sk = intr[1]
    fy = intr[3]
    u = fx * xd + sk * yd + intr[2]
    v = fy * yd + intr[4]
    if with_jacobian:
        m00 = fx * a + sk * cc
        m01 = fx * bb + sk * dd
        m10 = fy * cc
        m11 = fy * dd
        # d uv / d p_cam (2, 3), then d uv / d p_model = that @ A[:, :3].
        q00 = m00 * iz
        q01 = m01 * iz
        q02 = -(m00 * xn + m01 * yn) * iz
        q10 = m10 * iz
        q11 = m11 * iz
        q12 = -(m10 * xn + m11 * yn) * iz
        for col in range(3):
            row[0, col] = q00 * A[0, col] + q01 * A[1, col] + q02 * A[2, col]
            row[1, col] = q10 * A[0, col] + q11 * A[1, col] + q12 * A[2, col]
    return True, u, v


@numba.njit(cache=True, nogil=True)
def _chain_rule(n, P, row, dof_bone, dof_is_rot, axis, heads, acc, mass, J_out):
    """J_out[n, p, j] = row[p] . d x / d theta_j for the point whose chain sums are in acc, mass
    (`point_chains`), p < P; entries of the DoFs that do not move it are left as they are (zero)."""
    for j in range(dof_bone.shape[0]):
        if mass[dof_bone[j]] == 0.0:
            continue
        tx, ty, tz = dof_tangent(j, dof_bone, dof_is_rot, axis, heads, acc, mass)
        for p in range(P):
            J_out[n, p, j] = row[p, 0] * tx + row[p, 1] * ty + row[p, 2] * tz


@numba.njit(cache=True, nogil=True)
def _surface_residuals(skin_from_rest, bones, weights, vertices_rest, parents, dof_bone, dof_is_rot, axis, heads,
                       vertex_ids, bary, camera_ids, targets, corr_weights, normals, point_to_line,
                       cam_from_model, intr, dist, with_jacobian, r_out, J_out):
    N = vertex_ids.shape[0]
    B = parents.shape[0]
    P = r_out.shape[1]
    acc = np.zeros((B, 3))
    mass = np.zeros(B)
    row = np.zeros((2, 3))
    for n in range(N):
        # Skinned model point and, for the Jacobian, the influences summed along each bone's chain.
        px, py, pz = point_chains(skin_from_rest, bones, weights, vertices_rest, parents, vertex_ids, bary, n,
                                  acc, mass, with_jacobian)
        cam = camera_ids[n]
        in_front, u, v = _pixel(px, py, pz, cam_from_model[cam], intr[cam], dist[cam], with_jacobian, row)
        if not in_front:  # at or behind the camera: no residual, no gradient
            for p in range(P):
                r_out[n, p] = 0.0
            continue
        wgt = corr_weights[n]
        eu = u - targets[n, 0]
        ev = v - targets[n, 1]
        if point_to_line:
            r_out[n, 0] = wgt * (normals[n, 0] * eu + normals[n, 1] * ev)
        else:
            r_out[n, 0] = wgt * eu
            r_out[n, 1] = wgt * ev
        if not with_jacobian:
            continue
        if point_to_line:
            nu = normals[n, 0]
            nv = normals[n, 1]
            for col in range(3):
                row[0, col] = wgt * (nu * row[0, col] + nv * row[1, col])
        else:
            for col in range(3):
                row[0, col] *= wgt
                row[1, col] *= wgt
        _chain_rule(n, P, row, dof_bone, dof_is_rot, axis, heads, acc, mass, J_out)


@numba.njit(cache=True, nogil=True)
def _vertex_pixels(skin_from_rest, bones, weights, vertices_rest, parents, dof_bone, dof_is_rot, axis, heads,
                   vertex_ids, camera_ids, cam_from_model, intr, dist, with_jacobian, uv_out, J_out):
    N = vertex_ids.shape[0]
    B = parents.shape[0]
    acc = np.zeros((B, 3))
    mass = np.zeros(B)
    row = np.zeros((2, 3))
    ids = vertex_ids.reshape(N, 1)
    one = np.ones((N, 1))
    for n in range(N):
        px, py, pz = point_chains(skin_from_rest, bones, weights, vertices_rest, parents, ids, one, n,
                                  acc, mass, with_jacobian)
        cam = camera_ids[n]
        in_front, u, v = _pixel(px, py, pz, cam_from_model[cam], intr[cam], dist[cam], with_jacobian, row)
        if not in_front:
            uv_out[n, 0] = np.nan
            uv_out[n, 1] = np.nan
            continue  # J_out stays zero
        uv_out[n, 0] = u
        uv_out[n, 1] = v
        if not with_jacobian:
            continue
        _chain_rule(n, 2, row, dof_bone, dof_is_rot, axis, heads, acc, mass, J_out)


def _state_arrays(state) -> tuple:
    """A `SkinState`'s arrays in the kernels' argument order and dtypes (skin_from_rest, bones, weights,
    vertices_rest, parents, dof_bone, dof_is_rot, axis, heads)."""
    return (state.skin_from_rest, readonly(state.skin_bones, np.int64), readonly(state.skin_weights, np.float64),
            readonly(state.vertices_rest, np.float64), readonly(state.parents, np.int64), state.dof_bone,
            state.dof_is_rot,
            np.ascontiguousarray(state.axis_model, dtype=np.float64),
            np.ascontiguousarray(state.heads, dtype=np.float64))


def vertex_pixels(state, cameras: CameraArrays, vertex_ids: np.ndarray, camera_ids: np.ndarray,
                  with_jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Where skinned vertices project in their cameras, and d (u, v) / d theta (numba).

    Args:
        state: the model's `SkinState` at the pose; cameras: `CameraArrays` indexed by camera_ids.
        vertex_ids: (N,) int64 model vertices; camera_ids: (N,) int64 the camera of each.
    Returns:
        uv: (N, 2) float64 full-resolution pixels, NaN for a vertex at or behind its camera;
        J: (N, 2, D) float64 (zeros where uv is NaN), or None when not asked for.
    """
    n = int(np.asarray(vertex_ids).shape[0])
    d = state.dof_bone.shape[0]
    uv = np.zeros((n, 2))
    J = np.zeros((n, 2, d)) if with_jacobian else np.zeros((0, 2, d))
    _vertex_pixels(
        *_state_arrays(state),
        np.ascontiguousarray(vertex_ids, dtype=np.int64), np.ascontiguousarray(camera_ids, dtype=np.int64),
        cameras.cam_from_model, cameras.intrinsics, cameras.dist, with_jacobian, uv, J,
    )
    return uv, (J if with_jacobian else None)


def surface_residuals(state, cameras: CameraArrays, corr, with_jacobian: bool = True):
    """Weighted reprojection residuals of `corr`'s surface points and d r / d theta (numba).

    Args:
        state: the model's `SkinState` at the pose; cameras: `CameraArrays` indexed by corr.camera_ids.
        corr: `Correspondences` (point-to-line when it has normals_px).
    Returns:
        r: (N, p) float64 pixels times weight (p = corr.residuals_per_point; 0 for points at or
        behind their camera); J: (N, p, D) float64, or None when not asked for.
    """
    n = len(corr)
    p = corr.residuals_per_point
    d = state.dof_bone.shape[0]
    r = np.zeros((n, p))
    J = np.zeros((n, p, d)) if with_jacobian else np.zeros((0, p, d))
    point_to_line = corr.normals_px is not None
    normals = corr.normals_px if point_to_line else np.zeros((0, 2))
    _surface_residuals(
        *_state_arrays(state),
        np.ascontiguousarray(corr.vertex_ids, dtype=np.int64), np.ascontiguousarray(corr.bary, dtype=np.float64),
        np.ascontiguousarray(corr.camera_ids, dtype=np.int64), np.ascontiguousarray(corr.targets_px, dtype=np.float64),
        np.ascontiguousarray(corr.weights, dtype=np.float64), np.ascontiguousarray(normals, dtype=np.float64),
        point_to_line, cameras.cam_from_model, cameras.intrinsics, cameras.dist, with_jacobian, r, J,
    )
    return r, (J if with_jacobian else None)


@numba.njit(cache=True, nogil=True)
def _combined_rows(jac_uv, rows, coef, out):
    for m in range(rows.shape[0]):
        i = rows[m]
        a = coef[m, 0]
        b = coef[m, 1]
        for j in range(jac_uv.shape[2]):
            out[m, j] = a * jac_uv[i, 0, j] + b * jac_uv[i, 1, j]


def combined_rows(jac_uv: np.ndarray, rows: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """(M, D) float64 coef[m, 0] * jac_uv[rows[m], 0] + coef[m, 1] * jac_uv[rows[m], 1]: the Jacobian of
    residuals coef . (u, v) of points rows (M,) int64 from their pixels' Jacobian jac_uv (N, 2, D)
    float64 (`vertex_pixels`); coef (M, 2) float64 (a weighted normal, for point-to-line residuals)."""
    out = np.empty((len(rows), jac_uv.shape[2]))
    _combined_rows(np.ascontiguousarray(jac_uv, dtype=np.float64), np.ascontiguousarray(rows, dtype=np.int64),
                   np.ascontiguousarray(coef, dtype=np.float64), out)
    return out
