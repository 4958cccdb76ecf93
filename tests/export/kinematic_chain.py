"""A small hand-built skinned chain for export tests, independent of skintrack.model.

It follows the kinematics of docs/design.md exactly:
model_from_bone[b] = model_from_bone[parent] @ Trans(sum_t theta_t e_t) @ parent_from_bone_rest[b]
@ Rot(exp(sum_r theta_r a_r)). Rest bone frames have random orientations (as glTF rigs do) and one
non-root bone has a translational DoF, which the exporters must handle too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from skintrack.export.motion import Motion
from skintrack.geometry import so3
from skintrack.model.rig import Rig


@dataclass(frozen=True)
class ChainDof:
    name: str
    bone: int
    kind: str
    axis: np.ndarray
    lower: float
    upper: float


@dataclass(frozen=True)
class ChainPose:
    vertices: np.ndarray
    model_from_bone: np.ndarray


@dataclass(frozen=True, eq=False)
class ChainModel:
    rig: Rig
    dofs: tuple[ChainDof, ...]

    @property
    def dof_names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.dofs)

    @property
    def bone_names(self) -> tuple[str, ...]:
        return self.rig.bone_names

    @property
    def parents(self) -> np.ndarray:
        return self.rig.parents

    def bone_transforms(self, theta: np.ndarray) -> tuple[np.ndarray, None]:
        theta = np.asarray(theta, dtype=np.float64)
        single = theta.ndim == 1
        th = theta[None] if single else theta
        rest = self.rig.model_from_bone_rest
        B = len(self.bone_names)
        M = np.zeros((th.shape[0], B, 4, 4))
        for b in range(B):
            p = int(self.parents[b])
            parent_from_rest = rest[b] if p < 0 else np.linalg.inv(rest[p]) @ rest[b]
            omega = np.zeros((th.shape[0], 3))
            trans = np.zeros((th.shape[0], 3))
            for i, d in enumerate(self.dofs):
                if d.bone != b:
                    continue
                if d.kind == "rot":
                    omega += th[:, i, None] * d.axis
                else:
                    trans += th[:, i, None] * d.axis
            T = np.tile(np.eye(4), (th.shape[0], 1, 1))
            T[:, :3, 3] = trans
            Rt = np.tile(np.eye(4), (th.shape[0], 1, 1))
            Rt[:, :3, :3] = so3.exp(omega)
            local = T @ parent_from_rest @ Rt
            M[:, b] = local if p < 0 else M[:, p] @ local
        return (M[0] if single else M), None

    def pose(self, theta: np.ndarray) -> ChainPose:
        theta = np.asarray(theta, dtype=np.float64)
        single = theta.ndim == 1
        th = theta[None] if single else theta
        M = self.bone_transforms(th)[0]
        rest = self.rig.model_from_bone_rest
        skin = M @ np.linalg.inv(rest)
        vh = np.concatenate([self.rig.vertices_rest, np.ones((self.rig.n_vertices, 1))], axis=1)
        K = self.rig.skin_bones.shape[1]
        verts = np.zeros((th.shape[0], self.rig.n_vertices, 3))
        for k in range(K):
            A = skin[:, self.rig.skin_bones[:, k]]
            verts += self.rig.skin_weights[None, :, k, None] * np.einsum("fvij,vj->fvi", A, vh)[..., :3]
        if single:
            return ChainPose(verts[0], M[0])
        return ChainPose(verts, M)


def chain_model(rng: np.random.Generator) -> ChainModel:
    """A 6-bone tree (root, spine, head, two arms with a forearm) with K = 5 influences per vertex."""
    names = ("root", "spine", "head", "arm_l", "forearm_l", "arm_r")
    parents = np.array([-1, 0, 1, 1, 3, 1])
    heads = np.array([[0, 0, 0], [0, 0.2, 0], [0, 0.5, 0], [0.15, 0.45, 0], [0.45, 0.45, 0.02], [-0.15, 0.45, 0]])
    rest = np.tile(np.eye(4), (6, 1, 1))
    rest[:, :3, :3] = Rotation.random(6, random_state=int(rng.integers(1 << 30))).as_matrix()
    rest[:, :3, 3] = heads
    verts = np.concatenate([heads + rng.normal(0, 0.03, heads.shape) for _ in range(6)])
    n = verts.shape[0]
    tris = np.array([[i, (i + 1) % n, (i + 2) % n] for i in range(n)], dtype=np.int64)
    K = 5
    sb = rng.integers(0, 6, (n, K))
    sw = rng.uniform(0.1, 1.0, (n, K))
    sw /= sw.sum(axis=1, keepdims=True)
    rig = Rig(names, parents, rest, verts, tris, rng.uniform(0, 1, (n, 2)), sb, sw, "chain")
    e = np.eye(3)
    dofs = [ChainDof(f"root_t{a}", 0, "trans", e[a], -5, 5) for a in range(3)]
    dofs += [ChainDof(f"{names[b]}_r{a}", b, "rot", e[a], -3, 3) for b in (0, 1, 2, 3, 5) for a in range(3)]
    dofs.append(ChainDof("forearm_l_flex", 4, "rot", np.array([0.0, 0.6, 0.8]), -3, 3))
    dofs.append(ChainDof("head_ty", 2, "trans", np.array([0.0, 1.0, 0.0]), -0.1, 0.1))
    return ChainModel(rig, tuple(dofs))


def smooth_theta(rng: np.random.Generator, n_frames: int, n_dofs: int, amplitude: float = 1.2) -> np.ndarray:
    """(F, D) smooth random pose vectors: sums of a few random sinusoids per DoF."""
    t = np.linspace(0.0, 1.0, n_frames)[:, None]
    theta = np.zeros((n_frames, n_dofs))
    for _ in range(3):
        freq = rng.uniform(0.3, 2.0, n_dofs)
        phase = rng.uniform(0, 2 * np.pi, n_dofs)
        theta += amplitude / 3 * np.sin(2 * np.pi * freq * t + phase)
    return theta


def world_from_model_zup(rng: np.random.Generator) -> np.ndarray:
    """A Y-up model stood up in a Z-up world, turned by a random yaw and shifted."""
    stand = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    yaw = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix()
    T = np.eye(4)
    T[:3, :3] = yaw @ stand
    T[:3, 3] = [rng.uniform(-1, 1), rng.uniform(-1, 1), 0.9]
    return T


def make_motion(model, theta: np.ndarray, world_from_model: np.ndarray, fps: float, path, n_cams: int = 2,
                model_ref: str = "builtin", spec: str = "") -> Motion:
    """Pose `model` and write OUT/motion.npz in the tracker's format at `path`; return it read back."""
    from skintrack.export.motion import read_motion
    from skintrack.io_utils import save_npz_atomic

    M = np.asarray(model.bone_transforms(theta)[0])
    heads_model = M[..., :3, 3]
    heads_world = heads_model @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    save_npz_atomic(
        path,
        bone_names=np.array(model.bone_names),
        bone_heads_world=heads_world,
        theta=theta,
        dof_names=np.array(model.dof_names),
        fps=np.float64(fps),
        pde=np.full((theta.shape[0], n_cams), 5.0),
        world_from_model=world_from_model,
        model=np.array(model_ref),
        spec=np.array(spec),
        take=np.array(""),
    )
    return read_motion(path)
