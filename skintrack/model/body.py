"""`BodyModel`: a reduced skinned rig with its degrees of freedom; posing by LBS and analytic Jacobians.

Kinematics (docs/design.md), model frame, for bone b with parent p (model_from_bone[p] = I for a root):

    model_from_bone[b](theta) = model_from_bone[p] @ Trans(sum_t theta_t e_t)
                                @ parent_from_bone_rest[b] @ Rot(exp(hat(omega_b))),
    omega_b = sum_r theta_r a_r,

with a_r the bone's rotational axes in its rest frame and e_t its translational axes in the parent's frame.
LBS: ``v_i(theta) = sum_k w_ik model_from_bone_k(theta) inv(model_from_bone_rest_k) v_i(0)``.

Jacobians. A rotational DoF r of bone b turns everything in b's subtree about b's head p_b with world
angular axis ``u_r = R_model_from_bone_b(theta) @ J_r(omega_b) @ a_r`` (J_r the SO(3) right Jacobian);
a translational DoF moves it along ``R_model_from_parent(theta) @ e_t``. See `skintrack.model.skinning`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from skintrack.geometry import so3
from skintrack.model import kinematics, skinning
from skintrack.model.reduce import reduce_rig
from skintrack.model.rig import Rig
from skintrack.model.spec import DofSpec


@dataclass(frozen=True, eq=False)
class Dof:
    """One degree of freedom of a BodyModel.

    Attributes:
        name: ``"<bone>.<short name>"``, e.g. ``lowerleg01.L.flex``.
        bone: index of its bone in the model's (reduced) rig.
        kind: ``"rot"`` (radians) or ``"trans"`` (metres).
        axis: (3,) float64 unit axis: in the bone's rest frame for ``rot``, in the parent bone's frame
            (the model frame for a root) for ``trans``.
        lower, upper: box limits (radians or metres).
    """

    name: str
    bone: int
    kind: str
    axis: np.ndarray
    lower: float
    upper: float


@dataclass(frozen=True, eq=False)
class Pose:
    """A posed model.

    Attributes:
        vertices: (..., V, 3) float64, model frame.
        model_from_bone: (..., B, 4, 4) float64 bone frames, model frame.
    """

    vertices: np.ndarray
    model_from_bone: np.ndarray

    @property
    def joints(self) -> np.ndarray:
        """(..., B, 3) bone heads, model frame."""
        return self.model_from_bone[..., :3, 3]


@dataclass(frozen=True, eq=False)
class SkinState:
    """A posed model's skinning arrays at one pose (`BodyModel.skin_state`), model frame.

    Attributes:
        skin_from_rest: (B, 3, 4) float64 per-bone skinning transforms (`skintrack.model.skinning`).
        skin_bones, skin_weights: (V, K) int64 / float64 influences; vertices_rest: (V, 3) float64.
        parents: (B,) int64 (-1 for a root); dof_bone: (D,) int64; dof_is_rot: (D,) bool.
        axis_model: (D, 3) float64 DoF axes at the pose; heads: (B, 3) float64 posed bone heads.
    """

    skin_from_rest: np.ndarray
    skin_bones: np.ndarray
    skin_weights: np.ndarray
    vertices_rest: np.ndarray
    parents: np.ndarray
    dof_bone: np.ndarray
    dof_is_rot: np.ndarray
    axis_model: np.ndarray
    heads: np.ndarray


@dataclass(frozen=True, eq=False)
class BodyModel:
    """A skinned body model over the tracked bones, posed by theta (D,) (see `skintrack.conventions`).

    Attributes:
        rig: the reduced Rig (exactly the tracked bones).
        dofs: the D degrees of freedom, in theta's order.
        merges: ((source_bone, target_bone), ...): each untracked bone of the original rig and where its
            skin weights went.
        up_axis: (3,) float64 unit up axis of the model frame at rest (for the subject's height).
        bone_scales: (B, 3) float64 subject shape this model's rig was scaled by (`skintrack.model.shape`),
            or None for the model as loaded.
        unscaled: the model as loaded, when this one is scaled (`reshaped`); else None.
    """

    rig: Rig
    dofs: tuple[Dof, ...]
    merges: tuple[tuple[str, str], ...] = ()
    up_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    bone_scales: np.ndarray | None = None
    unscaled: "BodyModel | None" = None

    @classmethod
    def from_rig(cls, rig: Rig, spec: DofSpec) -> "BodyModel":
        """Reduce `rig` to `spec`'s tracked bones and convert the spec's model-frame axes to bone frames."""
        reduced, merges = reduce_rig(rig, spec)
        R_rest = reduced.model_from_bone_rest[:, :3, :3]
        dofs = []
        for b, name in enumerate(reduced.bone_names):
            p = int(reduced.parents[b])
            for d in spec.bone_spec(name).dofs:
                if d.kind == "rot":
                    axis = R_rest[b].T @ d.axis_model
                else:
                    axis = d.axis_model if p < 0 else R_rest[p].T @ d.axis_model
                axis = axis / np.linalg.norm(axis)
                dofs.append(Dof(f"{name}.{d.name}", b, d.kind, axis, d.lower, d.upper))
        return cls(rig=reduced, dofs=tuple(dofs), merges=merges, up_axis=np.asarray(spec.up_axis, dtype=np.float64))

    # ----- names and limits -----
    @property
    def n_dofs(self) -> int:
        return len(self.dofs)

    @property
    def dof_names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.dofs)

    @property
    def lower(self) -> np.ndarray:
        """(D,) float64 lower limits."""
        return np.array([d.lower for d in self.dofs])

    @property
    def upper(self) -> np.ndarray:
        """(D,) float64 upper limits."""
        return np.array([d.upper for d in self.dofs])

    @property
    def bone_names(self) -> tuple[str, ...]:
        return self.rig.bone_names

    @property
    def parents(self) -> np.ndarray:
        """(B,) int64 parent bone indices, -1 for a root; parents[b] < b."""
        return self.rig.parents

    @property
    def n_bones(self) -> int:
        return self.rig.n_bones

    @property
    def n_vertices(self) -> int:
        return self.rig.n_vertices

    # ----- subject shape -----
    @property
    def shape_base(self) -> "BodyModel":
        """The model as loaded (this one unless it was `reshaped`)."""
        return self if self.unscaled is None else self.unscaled

    @property
    def scales(self) -> np.ndarray:
        """(B, 3) float64 bone scales of this model against `shape_base` (ones when not reshaped)."""
        return np.ones((self.n_bones, 3)) if self.bone_scales is None else self.bone_scales.copy()

    def reshaped(self, bone_scales: np.ndarray, vertex_ids: np.ndarray | None = None) -> "BodyModel":
        """The model as loaded with its rest skeleton and skin scaled by bone_scales (B, 3) float64.

        Scales are always taken against `shape_base` (not compounded); same DoFs, names and topology.
        vertex_ids: (N,) int, or None for all: given, only those vertices are scaled (`reshape_rig`), a
        model to evaluate those vertices alone (the shape fit's residuals).
        """
        from skintrack.model.shape import check_bone_scales, reshape_rig

        base = self.shape_base
        s = check_bone_scales(bone_scales, base.n_bones)
        if np.all(s == 1.0):
            return base
        return BodyModel(rig=reshape_rig(base.rig, s, vertex_ids), dofs=base.dofs, merges=base.merges,
                         up_axis=base.up_axis, bone_scales=s.copy(), unscaled=base)

    def clip(self, theta: np.ndarray) -> np.ndarray:
        """theta (..., D) clipped into the box [lower, upper]."""
        return np.clip(theta, self.lower, self.upper)

    @functools.cached_property
    def free_rotations(self) -> tuple[np.ndarray, ...]:
        """(3,) int64 DoF indices of each bone whose rotation is a free exponential map: three rotational
        DoFs on orthonormal axes whose limits all contain [-pi, pi] (the root). Its angle can be taken
        to at most pi (`canonical`) without leaving the box."""
        out = []
        for b in range(self.n_bones):
            idx = [j for j, d in enumerate(self.dofs) if d.bone == b and d.kind == "rot"]
            if len(idx) != 3:
                continue
            A = np.stack([self.dofs[j].axis for j in idx], axis=1)
            if np.allclose(A.T @ A, np.eye(3), atol=1e-9) and all(
                self.dofs[j].lower <= -np.pi and self.dofs[j].upper >= np.pi for j in idx
            ):
                out.append(np.array(idx, dtype=np.int64))
        return tuple(out)

    def canonical(self, theta: np.ndarray) -> np.ndarray:
        """theta (D,) float64 with each free rotation (`free_rotations`) re-expressed by the exp-map vector
        of angle at most pi: the same pose (conventions: an angle a about unit axis n is also the angle
        a - 2 pi about n). A spin that goes on turning would otherwise run its exp-map coordinates into
        the box limits; the tracker keeps every frame's pose in this form."""
        out = np.array(theta, dtype=np.float64)
        for idx in self.free_rotations:
            A = np.stack([self.dofs[j].axis for j in idx], axis=1)
            omega = A @ out[idx]
            angle = float(np.linalg.norm(omega))
            if angle > np.pi:
                wrapped = angle - 2.0 * np.pi * np.round(angle / (2.0 * np.pi))
                out[idx] = A.T @ (omega * (wrapped / angle))
        return out

    def nearest_equivalent(self, theta: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """theta (D,) float64 with each free rotation re-expressed by the exp-map vector, among those of
        the same rotation (angle a + 2 pi k about the same axis, k = -1, 0, 1), nearest `reference`'s (D,):
        differences of poses (velocities) then do not jump by a turn. The same pose; it may lie outside
        the box."""
        out = np.array(theta, dtype=np.float64)
        ref = np.asarray(reference, dtype=np.float64)
        for idx in self.free_rotations:
            A = np.stack([self.dofs[j].axis for j in idx], axis=1)
            omega, omega_ref = A @ out[idx], A @ ref[idx]
            angle = float(np.linalg.norm(omega))
            if angle < 1e-12:
                continue
            options = [omega * ((angle + 2.0 * np.pi * k) / angle) for k in (-1, 0, 1)]
            best = min(options, key=lambda o: float(np.linalg.norm(o - omega_ref)))
            out[idx] = A.T @ best
        return out

    def subject_height(self) -> float:
        """Extent (metres) of the rest mesh along the up axis."""
        h = self.rig.vertices_rest @ self.up_axis
        return float(h.max() - h.min())

    # ----- derived constants (cached) -----
    @functools.cached_property
    def _consts(self) -> "_Constants":
        return _Constants.build(self)

    # ----- posing -----
    def _check_theta(self, theta: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=np.float64)
        if theta.ndim not in (1, 2) or theta.shape[-1] != self.n_dofs:
            raise ValueError(f"theta must have shape (D,) or (F, D) with D = {self.n_dofs}, got {theta.shape}")
        return theta

    def _check_one_theta(self, theta: np.ndarray) -> np.ndarray:
        theta = self._check_theta(theta)
        if theta.ndim != 1:
            raise ValueError(f"theta must have shape (D,), got {theta.shape}")
        return theta

    def bone_transforms(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics.

        Args:
            theta: (..., D) float64.
        Returns:
            (model_from_bone (..., B, 4, 4), omega (..., B, 3) the bones' exp-map vectors).
        """
        c = self._consts
        theta = np.asarray(theta, dtype=np.float64)
        omega = theta @ c.rot_map  # (..., B*3)
        omega = omega.reshape(theta.shape[:-1] + (self.n_bones, 3))
        trans = (theta @ c.trans_map).reshape(omega.shape)
        R_local = c.parent_from_bone_rest[:, :3, :3] @ so3.exp(omega)  # (..., B, 3, 3)
        t_local = trans + c.parent_from_bone_rest[:, :3, 3]
        out = kinematics.compose_chains(R_local, np.broadcast_to(t_local, R_local.shape[:-1]), self.rig.parents)
        return out, omega

    def _skin_from_rest(self, model_from_bone: np.ndarray) -> np.ndarray:
        """(..., B, 3, 4) = (model_from_bone @ inv(model_from_bone_rest))[..., :3, :]."""
        return (model_from_bone @ self._consts.bone_rest_from_model)[..., :3, :]

    def joints(self, theta: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """Bone heads without skinning the mesh: theta (D,) or (F, D) -> (..., B, 3) float64, model frame
        (memory linear in F, a chunk of `chunk` frames at a time)."""
        theta = self._check_theta(theta)
        flat = theta.reshape(-1, theta.shape[-1])
        out = np.empty((flat.shape[0], self.n_bones, 3))
        for s in range(0, flat.shape[0], chunk):
            out[s:s + chunk] = self.bone_transforms(flat[s:s + chunk])[0][..., :3, 3]
        return out.reshape(theta.shape[:-1] + (self.n_bones, 3))

    def pose(self, theta: np.ndarray) -> Pose:
        """Pose the whole mesh: theta (D,) or (F, D) -> Pose(vertices (..., V, 3), model_from_bone (..., B, 4, 4))."""
        theta = self._check_theta(theta)
        model_from_bone, _ = self.bone_transforms(theta)
        S = self._skin_from_rest(model_from_bone)
        r = self.rig
        verts = skinning.skin_vertices(S.reshape((-1,) + S.shape[-3:]), r.skin_bones, r.skin_weights, r.vertices_rest)
        return Pose(vertices=verts.reshape(theta.shape[:-1] + verts.shape[-2:]), model_from_bone=model_from_bone)

    def vertices(self, theta: np.ndarray, vertex_ids: np.ndarray) -> np.ndarray:
        """Posed vertices of chosen vertices at one pose: theta (D,), vertex_ids (N,) int -> (N, 3) float64, model frame."""
        theta = self._check_one_theta(theta)
        ids = self._check_ids(vertex_ids)
        S, _, _ = self._posed(theta)
        r = self.rig
        return skinning.skin_vertices(S[None], r.skin_bones[ids], r.skin_weights[ids], r.vertices_rest[ids])[0]

    def _posed(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(skin_from_rest (B, 3, 4), DoF axes (D, 3), bone heads (B, 3)) at theta (D,), model frame.

        The last pose's are kept: a solver evaluates points, then their Jacobian, at the same theta.
        """
        key = theta.tobytes()
        last = self.__dict__.get("_last_posed")
        if last is not None and last[0] == key:
            return last[1]
        model_from_bone, omega = self.bone_transforms(theta)
        value = (self._skin_from_rest(model_from_bone), self._dof_world_axes(model_from_bone, omega),
                 model_from_bone[:, :3, 3].copy())
        self.__dict__["_last_posed"] = (key, value)
        return value

    def _check_ids(self, vertex_ids: np.ndarray) -> np.ndarray:
        ids = np.asarray(vertex_ids, dtype=np.int64).reshape(-1)
        if len(ids) and (ids.min() < 0 or ids.max() >= self.n_vertices):
            raise ValueError(f"vertex_ids must lie in 0..{self.n_vertices - 1}")
        return ids

    def _dof_world_axes(self, model_from_bone: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """(D, 3) model-frame DoF axes at one pose: u_r for rotations, R_model_from_parent e_t for translations."""
        c = self._consts
        R = model_from_bone[:, :3, :3]
        Jr = so3.right_jacobian(omega)  # (B, 3, 3)
        b = c.dof_bone
        rot_axes = np.einsum("dij,djk,dk->di", R[b], Jr[b], c.dof_axis)
        R_parent = np.where((c.dof_parent >= 0)[:, None, None], R[np.maximum(c.dof_parent, 0)], np.eye(3))
        trans_axes = np.einsum("dij,dj->di", R_parent, c.dof_axis)
        return np.where(c.dof_is_rot[:, None], rot_axes, trans_axes)

    def vertices_and_jacobian(self, theta: np.ndarray, vertex_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Posed vertices and their Jacobian for chosen vertices at one pose.

        Args:
            theta: (D,) float64.
            vertex_ids: (N,) int indices into the model's vertices.
        Returns:
            (vertices (N, 3), J (N, 3, D)) float64, model frame, J = d vertices / d theta.
        """
        theta = self._check_one_theta(theta)
        ids = self._check_ids(vertex_ids)
        skin_from_rest, axes, heads = self._posed(theta)
        c = self._consts
        r = self.rig
        return skinning.skin_vertices_and_jacobian(skin_from_rest, r.skin_bones[ids], r.skin_weights[ids],
                                                   r.vertices_rest[ids], c.ancestor, c.dof_bone, c.dof_is_rot,
                                                   axes, heads)

    def skin_state(self, theta: np.ndarray) -> "SkinState":
        """Everything a kernel needs to pose surface points and their Jacobian at one pose theta (D,)."""
        theta = self._check_one_theta(theta)
        skin_from_rest, axes, heads = self._posed(theta)
        c = self._consts
        r = self.rig
        return SkinState(skin_from_rest=skin_from_rest, skin_bones=r.skin_bones, skin_weights=r.skin_weights,
                         vertices_rest=r.vertices_rest, parents=r.parents, dof_bone=c.dof_bone,
                         dof_is_rot=c.dof_is_rot, axis_model=axes, heads=heads)

    def row_jacobian(self, theta: np.ndarray, vertex_ids: np.ndarray, bary: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """J[n, p] = rows[n, p] . d x_n / d theta for surface points x_n = sum_m bary[n, m] v_{vertex_ids[n, m]}.

        What a residual on posed points needs (rows = d residual / d point), without the (N, 3, D)
        point Jacobian of `vertices_and_jacobian`.

        Args:
            theta: (D,) float64; vertex_ids: (N, M) int; bary: (N, M) float64;
            rows: (N, P, 3) float64, model frame.
        Returns:
            (N, P, D) float64.
        """
        theta = self._check_one_theta(theta)
        ids = np.asarray(vertex_ids, dtype=np.int64)
        self._check_ids(ids)  # (N, M): checked flattened, passed as it is
        skin_from_rest, axes, heads = self._posed(theta)
        c = self._consts
        r = self.rig
        return skinning.row_jacobian(skin_from_rest, r.skin_bones, r.skin_weights, r.vertices_rest, r.parents,
                                     c.dof_bone, c.dof_is_rot, axes, heads, ids, bary, rows)

    def joints_and_jacobian(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bone heads and their Jacobian at one pose: theta (D,) -> (joints (B, 3), J (B, 3, D)), model frame."""
        theta = self._check_one_theta(theta)
        _, axes, heads = self._posed(theta)  # axes (D, 3)
        c = self._consts
        mask = c.ancestor[c.dof_bone].T  # (B, D): DoF j's bone is ancestor-or-self of bone c
        lever = heads[:, None, :] - heads[c.dof_bone][None, :, :]  # (B, D, 3)
        rot = np.cross(axes[None], lever)
        trans = np.broadcast_to(axes[None], lever.shape)
        J = np.where(c.dof_is_rot[None, :, None], rot, trans) * mask[:, :, None]
        return heads.copy(), J.transpose(0, 2, 1).copy()


@dataclass(frozen=True, eq=False)
class _Constants:
    """Pose-independent arrays derived from a BodyModel (cached on it)."""

    parent_from_bone_rest: np.ndarray  # (B, 4, 4)
    bone_rest_from_model: np.ndarray  # (B, 4, 4)
    rot_map: np.ndarray  # (D, B*3): omega (B*3) = theta @ rot_map
    trans_map: np.ndarray  # (D, B*3): translation (B*3) in parent frame = theta @ trans_map
    ancestor: np.ndarray  # (B, B) bool: [b, c] = b is c or an ancestor of c
    dof_bone: np.ndarray  # (D,) int64
    dof_parent: np.ndarray  # (D,) int64, parent of the DoF's bone (-1 for a root)
    dof_is_rot: np.ndarray  # (D,) bool
    dof_axis: np.ndarray  # (D, 3) float64 axis in its frame (bone rest frame / parent frame)

    @classmethod
    def build(cls, model: BodyModel) -> "_Constants":
        rig = model.rig
        B, D = rig.n_bones, model.n_dofs
        rest = rig.model_from_bone_rest
        inv_rest = np.linalg.inv(rest)
        parent_from_bone = np.array([rest[b] if p < 0 else inv_rest[p] @ rest[b] for b, p in enumerate(rig.parents)])
        rot_map = np.zeros((D, B * 3))
        trans_map = np.zeros((D, B * 3))
        for j, d in enumerate(model.dofs):
            target = rot_map if d.kind == "rot" else trans_map
            target[j, 3 * d.bone : 3 * d.bone + 3] = d.axis
        ancestor = np.zeros((B, B), dtype=bool)
        for c in range(B):
            a = c
            while a >= 0:
                ancestor[a, c] = True
                a = int(rig.parents[a])
        dof_bone = np.array([d.bone for d in model.dofs], dtype=np.int64).reshape(-1)
        return cls(
            parent_from_bone_rest=parent_from_bone.reshape(B, 4, 4),
            bone_rest_from_model=inv_rest,
            rot_map=rot_map,
            trans_map=trans_map,
            ancestor=ancestor,
            dof_bone=dof_bone,
            dof_parent=rig.parents[dof_bone].astype(np.int64) if D else np.zeros(0, dtype=np.int64),
            dof_is_rot=np.array([d.kind == "rot" for d in model.dofs], dtype=bool).reshape(-1),
            dof_axis=np.array([d.axis for d in model.dofs], dtype=np.float64).reshape(-1, 3),
        )
