"""Linear blend skinning and its Jacobian: numba kernels and slow, obviously right numpy references.

Notation: B bones, V (or N) vertices, K influences per vertex, D degrees of freedom, F frames.
``skin_from_rest`` (B, 3, 4) float64 is the top 3 rows of ``model_from_bone(theta) @ inv(model_from_bone_rest)``
per bone: it maps a rest vertex (model frame) to where bone b alone would carry it (model frame).

LBS: ``v_i = sum_k w_ik skin_from_rest[b_ik] @ [v_i(0); 1]``.

Jacobian: for DoF j on bone b_j with world axis ``axis_world[j]`` (for a rotation u_j, the angular axis in
the model frame; for a translation e_j, the direction in the model frame),

    dv_i/dtheta_j = sum_{k: b_j ancestor-or-self of b_ik} w_ik (u_j x (v_ik - head_j))   (rotation)
                  = sum_{k: b_j ancestor-or-self of b_ik} w_ik e_j                       (translation)

with v_ik = skin_from_rest[b_ik] @ [v_i(0); 1] and head_j the posed head of bone b_j.
"""

from __future__ import annotations

import numba
import numpy as np

from skintrack.kernels import readonly


@numba.njit(cache=True, nogil=True)
def _skin_frames(skin_from_rest, bones, weights, vertices_rest, out):
    F = skin_from_rest.shape[0]
    V, K = bones.shape
    for f in range(F):
        for i in range(V):
            x = vertices_rest[i, 0]
            y = vertices_rest[i, 1]
            z = vertices_rest[i, 2]
            ox = 0.0
            oy = 0.0
            oz = 0.0
            for k in range(K):
                w = weights[i, k]
                if w == 0.0:
                    continue
                M = skin_from_rest[f, bones[i, k]]
                ox += w * (M[0, 0] * x + M[0, 1] * y + M[0, 2] * z + M[0, 3])
                oy += w * (M[1, 0] * x + M[1, 1] * y + M[1, 2] * z + M[1, 3])
                oz += w * (M[2, 0] * x + M[2, 1] * y + M[2, 2] * z + M[2, 3])
            out[f, i, 0] = ox
            out[f, i, 1] = oy
            out[f, i, 2] = oz


def skin_vertices(skin_from_rest: np.ndarray, bones: np.ndarray, weights: np.ndarray, vertices_rest: np.ndarray) -> np.ndarray:
    """LBS for F frames (numba).

    Args:
        skin_from_rest: (F, B, 3, 4) float64 per-frame bone skinning transforms (model frame).
        bones: (V, K) int64 bone index per influence; weights: (V, K) float64 rows summing to 1.
        vertices_rest: (V, 3) float64 rest positions, model frame.
    Returns:
        (F, V, 3) float64 posed vertices, model frame.
    """
    out = np.empty((skin_from_rest.shape[0], vertices_rest.shape[0], 3))
    _skin_frames(
        np.ascontiguousarray(skin_from_rest, dtype=np.float64),
        readonly(bones, np.int64),
        readonly(weights, np.float64),
        readonly(vertices_rest, np.float64),
        out,
    )
    return out


def skin_vertices_reference(skin_from_rest: np.ndarray, bones: np.ndarray, weights: np.ndarray, vertices_rest: np.ndarray) -> np.ndarray:
    """Same as `skin_vertices` (one frame: skin_from_rest (B, 3, 4) -> (V, 3)), plain numpy, for tests."""
    homog = np.concatenate([vertices_rest, np.ones((len(vertices_rest), 1))], axis=1)
    out = np.zeros((len(vertices_rest), 3))
    for k in range(bones.shape[1]):
        out += weights[:, k, None] * np.einsum("nij,nj->ni", skin_from_rest[bones[:, k]], homog)
    return out


@numba.njit(cache=True, nogil=True)
def _skin_jacobian(skin_from_rest, bones, weights, vertices_rest, ancestor, dof_bone, dof_is_rot, axis_world, heads, out_v, out_J):
    N, K = bones.shape
    D = dof_bone.shape[0]
    for i in range(N):
        x = vertices_rest[i, 0]
        y = vertices_rest[i, 1]
        z = vertices_rest[i, 2]
        for k in range(K):
            w = weights[i, k]
            if w == 0.0:
                continue
            c = bones[i, k]
            M = skin_from_rest[c]
            vx = M[0, 0] * x + M[0, 1] * y + M[0, 2] * z + M[0, 3]
            vy = M[1, 0] * x + M[1, 1] * y + M[1, 2] * z + M[1, 3]
            vz = M[2, 0] * x + M[2, 1] * y + M[2, 2] * z + M[2, 3]
            out_v[i, 0] += w * vx
            out_v[i, 1] += w * vy
            out_v[i, 2] += w * vz
            for j in range(D):
                b = dof_bone[j]
                if not ancestor[b, c]:
                    continue
                ax = axis_world[j, 0]
                ay = axis_world[j, 1]
                az = axis_world[j, 2]
                if dof_is_rot[j]:
                    dx = vx - heads[b, 0]
                    dy = vy - heads[b, 1]
                    dz = vz - heads[b, 2]
                    out_J[i, 0, j] += w * (ay * dz - az * dy)
                    out_J[i, 1, j] += w * (az * dx - ax * dz)
                    out_J[i, 2, j] += w * (ax * dy - ay * dx)
                else:
                    out_J[i, 0, j] += w * ax
                    out_J[i, 1, j] += w * ay
                    out_J[i, 2, j] += w * az


def skin_vertices_and_jacobian(
    skin_from_rest: np.ndarray,
    bones: np.ndarray,
    weights: np.ndarray,
    vertices_rest: np.ndarray,
    ancestor: np.ndarray,
    dof_bone: np.ndarray,
    dof_is_rot: np.ndarray,
    axis_world: np.ndarray,
    heads: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Posed vertices and d vertices / d theta for N chosen vertices (numba).

    Args:
        skin_from_rest: (B, 3, 4) float64; bones, weights: (N, K) of the chosen vertices;
        vertices_rest: (N, 3) float64 model frame; ancestor: (B, B) bool, [b, c] = b is c or an ancestor of c;
        dof_bone: (D,) int64; dof_is_rot: (D,) bool; axis_world: (D, 3) float64 model-frame axes (see the
        module docstring); heads: (B, 3) float64 posed bone heads, model frame.
    Returns:
        (vertices (N, 3), J (N, 3, D)) float64, model frame.
    """
    N = vertices_rest.shape[0]
    out_v = np.zeros((N, 3))
    out_J = np.zeros((N, 3, dof_bone.shape[0]))
    _skin_jacobian(
        np.ascontiguousarray(skin_from_rest, dtype=np.float64),
        np.ascontiguousarray(bones, dtype=np.int64),
        np.ascontiguousarray(weights, dtype=np.float64),
        np.ascontiguousarray(vertices_rest, dtype=np.float64),
        np.ascontiguousarray(ancestor, dtype=np.bool_),
        np.ascontiguousarray(dof_bone, dtype=np.int64),
        np.ascontiguousarray(dof_is_rot, dtype=np.bool_),
        np.ascontiguousarray(axis_world, dtype=np.float64),
        np.ascontiguousarray(heads, dtype=np.float64),
        out_v,
        out_J,
    )
    return out_v, out_J


def skin_vertices_and_jacobian_reference(skin_from_rest, bones, weights, vertices_rest, ancestor, dof_bone, dof_is_rot, axis_world, heads):
    """Same as `skin_vertices_and_jacobian`, vectorised numpy with an ancestor mask, for tests."""
    homog = np.concatenate([vertices_rest, np.ones((len(vertices_rest), 1))], axis=1)
    v_ik = np.einsum("nkij,nj->nki", skin_from_rest[bones], homog)  # (N, K, 3)
    vertices = np.einsum("nk,nki->ni", weights, v_ik)
    mask = ancestor[:, bones].transpose(1, 2, 0)  # (N, K, B): bone b is ancestor-or-self of b_ik
    S = np.einsum("nk,nkb->nb", weights, mask)  # (N, B) weight carried by subtree(b)
    Q = np.einsum("nk,nkb,nki->nbi", weights, mask, v_ik)  # (N, B, 3)
    r = Q - S[:, :, None] * heads[None]
    J = np.where(
        dof_is_rot[None, None, :],
        np.cross(axis_world[None], r[:, dof_bone]).transpose(0, 2, 1),
        (S[:, dof_bone, None] * axis_world[None]).transpose(0, 2, 1),
    )
    return vertices, J


@numba.njit(cache=True, nogil=True)
def point_chains(skin_from_rest, bones, weights, vertices_rest, parents, vertex_ids, bary, n, acc, mass,
                 with_chains):
    """Skinned surface point n, x_n = sum_m bary[n, m] v_{vertex_ids[n, m]}: returns (x, y, z).

    With `with_chains`, acc (B, 3) and mass (B,) are reset and filled with, per bone b, the weighted sum
    of the influences b moves (those of its subtree) and their total weight: what `dof_tangent` reads.
    """
    K = bones.shape[1]
    px = 0.0
    py = 0.0
    pz = 0.0
    if with_chains:
        acc[:, :] = 0.0
        mass[:] = 0.0
    for m in range(vertex_ids.shape[1]):
        beta = bary[n, m]
        if beta == 0.0:
            continue
        i = vertex_ids[n, m]
        x = vertices_rest[i, 0]
        y = vertices_rest[i, 1]
        z = vertices_rest[i, 2]
        for k in range(K):
            w = beta * weights[i, k]
            if w == 0.0:
                continue
            c = bones[i, k]
            S = skin_from_rest[c]
            vx = S[0, 0] * x + S[0, 1] * y + S[0, 2] * z + S[0, 3]
            vy = S[1, 0] * x + S[1, 1] * y + S[1, 2] * z + S[1, 3]
            vz = S[2, 0] * x + S[2, 1] * y + S[2, 2] * z + S[2, 3]
            px += w * vx
            py += w * vy
            pz += w * vz
            if with_chains:
                b = c
                while b >= 0:  # every bone on the chain from c to the root moves this influence
                    acc[b, 0] += w * vx
                    acc[b, 1] += w * vy
                    acc[b, 2] += w * vz
                    mass[b] += w
                    b = parents[b]
    return px, py, pz


@numba.njit(cache=True, nogil=True)
def dof_tangent(j, dof_bone, dof_is_rot, axis_world, heads, acc, mass):
    """d x / d theta_j (tx, ty, tz) of the point whose chain sums `point_chains` left in acc, mass
    (zeros when DoF j's bone does not move it)."""
    b = dof_bone[j]
    if mass[b] == 0.0:
        return 0.0, 0.0, 0.0
    ax = axis_world[j, 0]
    ay = axis_world[j, 1]
    az = axis_world[j, 2]
    if dof_is_rot[j]:
        dx = acc[b, 0] - mass[b] * heads[b, 0]
        dy = acc[b, 1] - mass[b] * heads[b, 1]
        dz = acc[b, 2] - mass[b] * heads[b, 2]
        return ay * dz - az * dy, az * dx - ax * dz, ax * dy - ay * dx
    return mass[b] * ax, mass[b] * ay, mass[b] * az


@numba.njit(cache=True, nogil=True)
def _row_jacobian(skin_from_rest, bones, weights, vertices_rest, parents, dof_bone, dof_is_rot, axis_world, heads,
                  vertex_ids, bary, rows, out):
    N = vertex_ids.shape[0]
    B = parents.shape[0]
    D = dof_bone.shape[0]
    P = rows.shape[1]
    acc = np.zeros((B, 3))
    mass = np.zeros(B)
    for n in range(N):
        point_chains(skin_from_rest, bones, weights, vertices_rest, parents, vertex_ids, bary, n, acc, mass, True)
        for j in range(D):
            cx, cy, cz = dof_tangent(j, dof_bone, dof_is_rot, axis_world, heads, acc, mass)
            for p in range(P):
                out[n, p, j] = rows[n, p, 0] * cx + rows[n, p, 1] * cy + rows[n, p, 2] * cz


def row_jacobian(
    skin_from_rest: np.ndarray,
    bones: np.ndarray,
    weights: np.ndarray,
    vertices_rest: np.ndarray,
    parents: np.ndarray,
    dof_bone: np.ndarray,
    dof_is_rot: np.ndarray,
    axis_world: np.ndarray,
    heads: np.ndarray,
    vertex_ids: np.ndarray,
    bary: np.ndarray,
    rows: np.ndarray,
) -> np.ndarray:
    """Jacobian of scalar functions of surface points, contracted inside the kernel (numba).

    For N surface points x_n = sum_m bary[n, m] v_{vertex_ids[n, m]} and P row vectors per point,
    returns J[n, p, :] = rows[n, p] . d x_n / d theta without forming the (N, 3, D) point Jacobian:
    the influences are summed per bone along their chains to the root, then each DoF reads its bone.

    Args:
        skin_from_rest: (B, 3, 4); bones, weights: (V, K) of the whole mesh; vertices_rest: (V, 3);
        parents: (B,) int64 (-1 for a root); dof_bone, dof_is_rot, axis_world, heads: as in
        `skin_vertices_and_jacobian`; vertex_ids: (N, M) int64; bary: (N, M) float64;
        rows: (N, P, 3) float64, model frame.
    Returns:
        (N, P, D) float64.
    """
    ids = np.ascontiguousarray(vertex_ids, dtype=np.int64)
    r = np.ascontiguousarray(rows, dtype=np.float64)
    out = np.zeros((ids.shape[0], r.shape[1], dof_bone.shape[0]))
    _row_jacobian(
        np.ascontiguousarray(skin_from_rest, dtype=np.float64),
        readonly(bones, np.int64),
        readonly(weights, np.float64),
        readonly(vertices_rest, np.float64),
        readonly(parents, np.int64),
        np.ascontiguousarray(dof_bone, dtype=np.int64),
        np.ascontiguousarray(dof_is_rot, dtype=np.bool_),
        np.ascontiguousarray(axis_world, dtype=np.float64),
        np.ascontiguousarray(heads, dtype=np.float64),
        ids,
        np.ascontiguousarray(bary, dtype=np.float64),
        r,
        out,
    )
    return out
