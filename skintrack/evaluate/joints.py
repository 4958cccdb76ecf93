"""Joint errors of a tracked motion against ground truth: MPJPE, PA-MPJPE, hinge angles, lost frames.

Joints are bone heads in the world frame, metres. Only bones present in both the tracked motion and
the ground truth (matched by name) are compared, so a reduced 22-bone model can be scored against
the full 104-bone rig of the shared sample takes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skintrack.errors import InputError

#: A frame whose MPJPE exceeds this (metres) counts as lost.
LOST_FRAME_MPJPE = 0.100


def match_bones(names_a: tuple[str, ...], names_b: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Bones present in both lists, in the order of `names_a`.

    Returns:
        (idx_a (M,) int64, idx_b (M,) int64, names (M,)): names_a[idx_a] == names_b[idx_b] == names.
    """
    where_b = {n: i for i, n in enumerate(names_b)}
    pairs = [(i, where_b[n]) for i, n in enumerate(names_a) if n in where_b]
    ia = np.array([p[0] for p in pairs], dtype=np.int64)
    ib = np.array([p[1] for p in pairs], dtype=np.int64)
    return ia, ib, tuple(names_a[i] for i in ia)


def similarity_align(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Least-squares similarity (scale, rotation, translation) of each frame of `source` onto `target`.

    Umeyama's closed form, per frame, reflections excluded.

    Args:
        source: (F, N, 3) or (N, 3) float64 points.
        target: same shape.

    Returns:
        `source` aligned onto `target`, same shape.
    """
    src = np.asarray(source, dtype=np.float64)
    tgt = np.asarray(target, dtype=np.float64)
    single = src.ndim == 2
    if single:
        src, tgt = src[None], tgt[None]
    mu_s = src.mean(axis=1, keepdims=True)
    mu_t = tgt.mean(axis=1, keepdims=True)
    xs, xt = src - mu_s, tgt - mu_t
    cov = np.einsum("fni,fnj->fij", xt, xs) / src.shape[1]
    U, S, Vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    E = np.ones((src.shape[0], 3))
    E[:, 2] = d
    R = U @ (E[:, :, None] * Vt)
    var_s = np.sum(xs * xs, axis=(1, 2)) / src.shape[1]
    scale = np.where(var_s > 0, np.sum(S * E, axis=1) / np.where(var_s > 0, var_s, 1.0), 1.0)
    out = scale[:, None, None] * np.einsum("fij,fnj->fni", R, xs) + mu_t
    return out[0] if single else out


def hinge_flexion(heads: np.ndarray, bone: int, parent: int, child: int) -> np.ndarray:
    """Flexion angle (radians) at a hinge joint: angle between the parent segment and the bone segment.

    Args:
        heads: (F, B, 3) float64 bone heads (any frame).
        bone, parent, child: indices of the hinge bone, its parent and the child ending its segment.

    Returns:
        (F,) float64 angle between (head[bone] - head[parent]) and (head[child] - head[bone]), in [0, pi].
    """
    a = heads[:, bone] - heads[:, parent]
    b = heads[:, child] - heads[:, bone]
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.arctan2(cross, np.sum(a * b, axis=-1))


@dataclass(frozen=True)
class HingeError:
    """Joint-angle error of one hinge (1-DoF) bone.

    Attributes:
        bone: bone name.
        method: "theta" (both motions carry this DoF; its values are compared) or "direction"
            (flexion angle between the parent segment and the bone segment, from joint positions).
        per_frame_deg: (F,) float64 absolute error, degrees.
    """

    bone: str
    method: str
    per_frame_deg: np.ndarray

    @property
    def mean_deg(self) -> float:
        return float(np.mean(self.per_frame_deg)) if self.per_frame_deg.size else float("nan")


@dataclass(frozen=True)
class JointErrors:
    """Joint errors of a tracked motion against ground truth.

    Attributes:
        bone_names: (M,) the compared bones (present in both).
        per_joint_frame: (F, M) float64 Euclidean error per frame and joint, metres, world frame.
        pa_per_joint_frame: (F, M) float64 same after per-frame Procrustes alignment with scale.
        hinges: joint-angle errors of the hinge bones.
        lost_threshold: MPJPE above which a frame is lost, metres.
    """

    bone_names: tuple[str, ...]
    per_joint_frame: np.ndarray
    pa_per_joint_frame: np.ndarray
    hinges: tuple[HingeError, ...]
    lost_threshold: float = LOST_FRAME_MPJPE

    @property
    def per_frame(self) -> np.ndarray:
        """(F,) MPJPE of each frame, metres."""
        return self.per_joint_frame.mean(axis=1)

    @property
    def pa_per_frame(self) -> np.ndarray:
        """(F,) PA-MPJPE of each frame, metres."""
        return self.pa_per_joint_frame.mean(axis=1)

    @property
    def per_joint(self) -> np.ndarray:
        """(M,) mean error of each joint over the frames, metres."""
        return self.per_joint_frame.mean(axis=0)

    @property
    def mpjpe(self) -> float:
        return float(self.per_joint_frame.mean())

    @property
    def pa_mpjpe(self) -> float:
        return float(self.pa_per_joint_frame.mean())

    @property
    def lost_frames(self) -> np.ndarray:
        """(L,) int64 indices of the frames whose MPJPE exceeds `lost_threshold`."""
        return np.flatnonzero(self.per_frame > self.lost_threshold)


def _hinge_bones(
    names: tuple[str, ...], parents: np.ndarray, dofs: tuple, compared: set[str], heads: np.ndarray
) -> list[tuple[str, int, int, int, str]]:
    """Hinge bones (exactly one DoF, rotational) with a compared parent and child.

    Args:
        heads: (B, 3) bone heads of one frame, to pick the child that continues the chain.

    Returns (name, bone, parent, child, dof name) with indices into `names`. The segment of a hinge
    bone ends at the compared child that best continues the parent segment's direction (the only
    child for limbs: knee -> ankle; neck rather than clavicles for the upper spine).
    """
    count: dict[int, list] = {}
    for d in dofs:
        count.setdefault(int(d.bone), []).append(d)
    out = []
    for b, name in enumerate(names):
        ds = count.get(b, [])
        if len(ds) != 1 or ds[0].kind != "rot" or name not in compared:
            continue
        p = int(parents[b])
        if p < 0 or names[p] not in compared:
            continue
        children = [c for c in range(len(names)) if int(parents[c]) == b and names[c] in compared]
        if not children:
            continue
        along = heads[b] - heads[p]
        along = along / max(float(np.linalg.norm(along)), 1e-12)

        def straightness(c: int) -> float:
            d = heads[c] - heads[b]
            return float(d @ along) / max(float(np.linalg.norm(d)), 1e-12)

        out.append((name, b, p, max(children, key=straightness), ds[0].name))
    return out


def joint_errors(
    pred_names: tuple[str, ...],
    pred_heads_world: np.ndarray,
    gt_names: tuple[str, ...],
    gt_heads_world: np.ndarray,
    parents: np.ndarray | None = None,
    dofs: tuple = (),
    pred_theta: np.ndarray | None = None,
    pred_dof_names: tuple[str, ...] = (),
    gt_theta: np.ndarray | None = None,
    gt_dof_names: tuple[str, ...] = (),
    lost_threshold: float = LOST_FRAME_MPJPE,
) -> JointErrors:
    """Compare tracked joints with ground truth over the bones both have.

    Args:
        pred_names: (B,) tracked bone names; `parents` and `dofs` refer to this list.
        pred_heads_world: (F, B, 3) float64 tracked bone heads, world frame, metres.
        gt_names: (G,) ground-truth bone names.
        gt_heads_world: (F, G, 3) ground-truth bone heads, world frame, metres.
        parents: (B,) int64 parent of each tracked bone (-1 root), needed for hinge errors.
        dofs: the tracked model's `Dof`s (name, bone index into `pred_names`, kind, ...), for hinge errors.
        pred_theta, pred_dof_names: (F, D) tracked pose vectors and their DoF names.
        gt_theta, gt_dof_names: (F, D') ground-truth pose vectors and names, when known.
        lost_threshold: MPJPE (metres) above which a frame counts as lost.

    Returns:
        JointErrors over the M bones present in both.
    """
    pred = np.asarray(pred_heads_world, dtype=np.float64)
    gt = np.asarray(gt_heads_world, dtype=np.float64)
    if pred.ndim != 3 or pred.shape[1:] != (len(pred_names), 3):
        raise InputError(f"tracked bone heads must be (F, {len(pred_names)}, 3), got {pred.shape}")
    if gt.ndim != 3 or gt.shape[1:] != (len(gt_names), 3):
        raise InputError(f"ground-truth bone heads must be (F, {len(gt_names)}, 3), got {gt.shape}")
    if pred.shape[0] != gt.shape[0]:
        raise InputError(f"tracked motion has {pred.shape[0]} frames, ground truth {gt.shape[0]}")
    ip, ig, names = match_bones(tuple(pred_names), tuple(gt_names))
    if len(names) < 3:
        raise InputError(f"only {len(names)} bones are named alike in the motion and the ground truth (need 3)")
    p, g = pred[:, ip], gt[:, ig]
    err = np.linalg.norm(p - g, axis=-1)
    pa_err = np.linalg.norm(similarity_align(p, g) - g, axis=-1)

    hinges: list[HingeError] = []
    if parents is not None and dofs:
        compared = set(names)
        gt_index = {n: i for i, n in enumerate(gt_names)}
        pred_dof = {n: i for i, n in enumerate(pred_dof_names)}
        gt_dof = {n: i for i, n in enumerate(gt_dof_names)}
        hinge_bones = _hinge_bones(tuple(pred_names), np.asarray(parents), dofs, compared, pred[0])
        for name, b, par, child, dof_name in hinge_bones:
            if pred_theta is not None and gt_theta is not None and dof_name in pred_dof and dof_name in gt_dof:
                diff = np.asarray(pred_theta)[:, pred_dof[dof_name]] - np.asarray(gt_theta)[:, gt_dof[dof_name]]
                hinges.append(HingeError(name, "theta", np.degrees(np.abs(diff))))
                continue
            f_pred = hinge_flexion(pred, b, par, child)
            gi = np.array([gt_index[pred_names[b]], gt_index[pred_names[par]], gt_index[pred_names[child]]])
            f_gt = hinge_flexion(gt, int(gi[0]), int(gi[1]), int(gi[2]))
            hinges.append(HingeError(name, "direction", np.degrees(np.abs(f_pred - f_gt))))
    return JointErrors(names, err, pa_err, tuple(hinges), float(lost_threshold))
