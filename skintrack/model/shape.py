"""Subject shape as per-bone scales of the rest skeleton and its skin (fitting a model to its subject).

A body model rarely matches its subject exactly (a generic MakeHuman/Anny body, last year's scan). The
shape here is `bone_scales`: (B, 3) float64, for each bone three scale factors along the axes of its
rest frame (`model_from_bone_rest[b]`), about its head; all ones is the model as loaded. A bone's scale
stretches the part of the skin it carries and moves its children's heads with it:

    j'_b = j'_p + R_p diag(s_p) R_p^T (j_b - j_p)                (heads; j'_root = j_root)
    v'_i = sum_k w_ik [ j'_k + R_k diag(s_k) R_k^T (v_i - j_k) ]   (rest vertices)

with R_k the rest rotation of bone k and w the skin weights. Bone orientations, the skin weights and
the degrees of freedom stay as they are, so poses carry over between shapes. For a fixed pose the posed
vertices are affine in the scales (`shaped_points_jacobian` gives their exact derivatives).

Measured on the two Anny subjects (same mesh topology): per-bone scales tied left/right take the
neutral body's rest vertices to the short female's within 3.5 mm on average (10.7 mm p95), against 62 mm
unscaled and 12 mm for the best single scale.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from skintrack.model.rig import Rig

#: Suffixes of mirrored bones, whose scales are tied in `scale_groups`.
_SIDES = (".L", ".R", "_L", "_R", ".l", ".r", "_l", "_r")


def check_bone_scales(bone_scales: np.ndarray, n_bones: int) -> np.ndarray:
    """bone_scales as (B, 3) float64, checked finite and positive (ValueError otherwise)."""
    s = np.asarray(bone_scales, dtype=np.float64)
    if s.shape != (n_bones, 3):
        raise ValueError(f"bone_scales must have shape ({n_bones}, 3), got {s.shape}")
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError("bone_scales must be finite and positive")
    return s


def scale_groups(bone_names: tuple[str, ...], parents: np.ndarray | None = None) -> tuple[tuple[int, ...], ...]:
    """Bones sharing one set of scales: each left/right pair (by name suffix) together, others alone.

    With `parents` (B,) given, an end bone (no children: toes, hands, head) also shares its parent's
    scales: the silhouettes hardly tell its length from its parent's (fitted alone on the exact model,
    the toes shrank to 0.73 along their length while the feet grew to 1.08).
    """
    owner = list(range(len(bone_names)))
    if parents is not None:
        has_child = np.zeros(len(bone_names), dtype=bool)
        has_child[[p for p in parents if p >= 0]] = True
        for b, p in enumerate(parents):
            if p >= 0 and not has_child[b]:
                owner[b] = int(p)
    groups: dict[str, list[int]] = {}
    for b in range(len(bone_names)):
        name = bone_names[owner[b]]
        key = next((name[: -len(s)] + "|side" for s in _SIDES if name.endswith(s)), name)
        groups.setdefault(key, []).append(b)
    return tuple(tuple(g) for g in groups.values())


def rest_joints(rig: Rig, bone_scales: np.ndarray) -> np.ndarray:
    """Rest bone heads of the scaled skeleton.

    Args:
        rig: the (reduced) rig; bone_scales: (..., B, 3) float64.
    Returns:
        (..., B, 3) float64 heads j', model frame.
    """
    s = np.asarray(bone_scales, dtype=np.float64)
    R = rig.model_from_bone_rest[:, :3, :3]
    j = rig.model_from_bone_rest[:, :3, 3]
    out = np.broadcast_to(j, s.shape).copy()
    for b, p in enumerate(rig.parents):
        if p >= 0:
            local = R[p].T @ (j[b] - j[p])  # (3,) in the parent's rest frame
            out[..., b, :] = out[..., p, :] + (s[..., p, :] * local) @ R[p].T
    return out


def rest_points(rig: Rig, bone_scales: np.ndarray, vertex_ids: np.ndarray | None = None,
                joints: np.ndarray | None = None) -> np.ndarray:
    """Rest positions of chosen vertices of the scaled model.

    Args:
        rig: the (reduced) rig; bone_scales: (..., B, 3) float64.
        vertex_ids: (N,) int vertex indices (default all).
        joints: (..., B, 3) `rest_joints(rig, bone_scales)` if already computed.
    Returns:
        (..., N, 3) float64, model frame.
    """
    s = np.asarray(bone_scales, dtype=np.float64)
    ids = np.arange(rig.n_vertices) if vertex_ids is None else np.asarray(vertex_ids, dtype=np.int64)
    jn = rest_joints(rig, s) if joints is None else joints
    R = rig.model_from_bone_rest[:, :3, :3]
    j = rig.model_from_bone_rest[:, :3, 3]
    bones, weights, v = rig.skin_bones[ids], rig.skin_weights[ids], rig.vertices_rest[ids]  # (N, K), (N, K), (N, 3)
    local = np.einsum("nkji,nkj->nki", R[bones], v[:, None, :] - j[bones])  # (N, K, 3) in each bone's rest frame
    scaled = s[..., bones, :] * local  # (..., N, K, 3)
    moved = jn[..., bones, :] + np.einsum("nkij,...nkj->...nki", R[bones], scaled)
    return np.einsum("nk,...nki->...ni", weights, moved)


def reshape_rig(rig: Rig, bone_scales: np.ndarray, vertex_ids: np.ndarray | None = None) -> Rig:
    """`rig` with its rest skeleton and skin scaled by bone_scales (B, 3) (see the module docstring).

    vertex_ids: (N,) int, or None for all. Given, only those vertices are scaled and the others keep
    `rig`'s rest positions: a rig to evaluate those vertices alone (the shape fit's residuals), in the
    time of N vertices.
    """
    s = check_bone_scales(bone_scales, rig.n_bones)
    joints = rest_joints(rig, s)
    rest = rig.model_from_bone_rest.copy()
    rest[:, :3, 3] = joints
    if vertex_ids is None:
        vertices = rest_points(rig, s, joints=joints)
    else:
        vertices = np.array(rig.vertices_rest)
        vertices[vertex_ids] = rest_points(rig, s, vertex_ids, joints=joints)
    return dataclasses.replace(rig, model_from_bone_rest=rest, vertices_rest=vertices)


def shaped_points_jacobian(model, theta: np.ndarray, vertex_ids: np.ndarray) -> np.ndarray:
    """d (posed vertices) / d (bone scales) of `model`'s shape-neutral rig at pose theta, exact.

    The posed vertices are affine in the scales (module docstring), so this does not depend on the scales.
    With A_k = R_k(theta) R_k0^T and, for an edge p -> c of the skeleton, L_c = R_p0^T (j_c - j_p):
        d j'_c / d s_(b,a) = R_b0[:, a] L_c'[a]        (c' the child of b on the path to c; 0 off it)
        d h'_c / d s_(b,a) = R_b(theta)[:, a] L_c'[a]  (posed heads, likewise)
        d v'_i = sum_m w_im (d j'_m + [m = b] R_b0[:, a] l_ib[a]),  l_ib = R_b0^T (v_i - j_b)
        d v_i  = sum_k w_ik (A_k (d v'_i - d j'_k) + d h'_k)

    Args:
        model: a `BodyModel` (its `shape_base` is what is scaled); theta: (D,) float64; vertex_ids: (N,) int.
    Returns:
        (N, 3, B, 3) float64: [n, :, b, a] = d v_n / d bone_scales[b, a], model frame.
    """
    base = model.shape_base
    rig = base.rig
    ids = np.asarray(vertex_ids, dtype=np.int64)
    model_from_bone, _ = base.bone_transforms(np.asarray(theta, dtype=np.float64))
    R_pose = model_from_bone[:, :3, :3]
    R_rest = rig.model_from_bone_rest[:, :3, :3]
    j = rig.model_from_bone_rest[:, :3, 3]
    n_bones = rig.n_bones
    # Per bone c, dJ[c] = d j'_c / d s and dH[c] = d h'_c / d s: (3 coordinates, B * 3 scales (b, a)).
    dJ = np.zeros((n_bones, 3, 3 * n_bones))
    dH = np.zeros((n_bones, 3, 3 * n_bones))
    for c, p in enumerate(rig.parents):
        if p < 0:
            continue
        local = R_rest[p].T @ (j[c] - j[p])  # (3,) L_c
        dJ[c], dH[c] = dJ[p], dH[p]
        dJ[c, :, 3 * p:3 * p + 3] = R_rest[p] * local  # [:, a] = R_p0[:, a] L_c[a]
        dH[c, :, 3 * p:3 * p + 3] = R_pose[p] * local
    A = R_pose @ np.swapaxes(R_rest, 1, 2)  # (B, 3, 3) A_k
    bones, weights, v = rig.skin_bones[ids], rig.skin_weights[ids], rig.vertices_rest[ids]  # (N, K), (N, K), (N, 3)
    n, rows = len(ids), np.arange(len(ids))
    W = np.zeros((n, n_bones))  # dense skin weights: every sum over k below is W @ (per-bone array)
    for k in range(bones.shape[1]):
        np.add.at(W, (rows, bones[:, k]), weights[:, k])
    dv_rest = (W @ dJ.reshape(n_bones, -1)).reshape(n, 3, 3 * n_bones)
    local_v = np.einsum("nkji,nkj->nki", R_rest[bones], v[:, None, :] - j[bones])  # (N, K, 3) l_ik
    cols = 3 * bones[:, :, None] + np.arange(3)  # (N, K, 3) the columns (b, a) of each influence
    own = weights[:, :, None, None] * R_rest[bones] * local_v[:, :, None, :]  # (N, K, 3 j, 3 a)
    for k in range(bones.shape[1]):
        np.add.at(dv_rest, (rows[:, None, None], np.arange(3)[None, :, None], cols[:, k][:, None, :]), own[:, k])
    blend = (W @ A.reshape(n_bones, 9)).reshape(n, 3, 3)  # sum_k w_ik A_k
    dv = (blend @ dv_rest - (W @ (A @ dJ).reshape(n_bones, -1)).reshape(n, 3, -1)
          + (W @ dH.reshape(n_bones, -1)).reshape(n, 3, -1))
    return dv.reshape(n, 3, n_bones, 3)
