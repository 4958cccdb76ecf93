"""Reading the tracker's output, ``OUT/motion.npz``, into a validated `Motion`.

The file (numpy .npz, no pickles) holds: bone_names (B,), bone_heads_world (F, B, 3) float64 metres,
theta (F, D), dof_names (D,), fps, pde (F, C) percent, world_from_model (4, 4), model (a path or
"builtin"), spec (a path or ""), take (a path); optionally vertices (F, V, 3) float32 (model frame),
camera_names (C,) and bone_scales (B, 3), the subject shape fitted to the model (`skintrack.model.shape`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.errors import InputError, require_file

MOTION_FILE = "motion.npz"


@dataclass(frozen=True, eq=False)
class Motion:
    """A tracked motion.

    Attributes:
        bone_names: (B,) names of the model's bones.
        bone_heads_world: (F, B, 3) float64 bone heads (joints), world frame, metres.
        theta: (F, D) float64 pose vectors (see `skintrack.conventions`).
        dof_names: (D,) DoF names, the order of theta's columns.
        fps: frame rate of the take, frames per second.
        pde: (F, C) float64 pixel disagreement error per frame and camera, percent (NaN unknown).
        world_from_model: (4, 4) float64 rigid placement of the model frame in the world.
        model: the model's path, or "builtin".
        spec: the DoF spec's path, or "" for the default.
        take: the take's directory (may be "" when unknown).
        vertices: (F, V, 3) float32 posed vertices, model frame, or None.
        camera_names: (C,) camera names (generated "cam0".. when the file has none).
        path: the file read.
        bone_scales: (B, 3) float64 shape the model was reshaped by for this motion, or None (as loaded).
    """

    bone_names: tuple[str, ...]
    bone_heads_world: np.ndarray
    theta: np.ndarray
    dof_names: tuple[str, ...]
    fps: float
    pde: np.ndarray
    world_from_model: np.ndarray
    model: str
    spec: str
    take: str
    vertices: np.ndarray | None
    camera_names: tuple[str, ...]
    path: Path
    bone_scales: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return int(self.bone_heads_world.shape[0])

    @property
    def times(self) -> np.ndarray:
        """(F,) float64 time of each frame in seconds from the first."""
        return np.arange(self.n_frames) / self.fps


#: Frames of posed vertices skinned at a time when `write_motion` adds them: memory flat in the take's length.
VERTEX_CHUNK_FRAMES = 64


def write_motion(out_dir: str | Path, model, theta: np.ndarray, world_from_model: np.ndarray, fps: float,
                 pde: np.ndarray, camera_names, frame_indices: np.ndarray, model_path: str, spec: str, take: str,
                 save_vertices: bool = False) -> Path:
    """Write OUT/motion.npz (the module docstring's arrays) atomically, once; returns its path.

    Args:
        model: the tracked `BodyModel` (its bone and DoF names, its shape); theta: (F, D) float64 poses.
        world_from_model: (4, 4) float64 the model's placement; fps: the take's frame rate.
        pde: (F, C) float64 percent; camera_names: (C,); frame_indices: (F,) int64 take frames.
        model_path, spec, take: what the motion came from (paths, "builtin", "" for the default spec).
        save_vertices: add the posed vertices (F, V, 3) float32 in the model frame, skinned
            `VERTEX_CHUNK_FRAMES` frames at a time as they are written.
    """
    from skintrack.io_utils import save_npz_streamed

    theta = np.asarray(theta, dtype=np.float64)
    world_from_model = np.asarray(world_from_model, dtype=np.float64)
    # The joints alone: skinning every frame's mesh here would hold F x V vertices at once.
    joints_model = model.joints(theta) if len(theta) else np.zeros((0, model.n_bones, 3))
    arrays = {
        "bone_names": np.array(model.bone_names),
        "bone_heads_world": joints_model @ world_from_model[:3, :3].T + world_from_model[:3, 3],
        "theta": theta,
        "dof_names": np.array(model.dof_names),
        "fps": np.array(float(fps)),
        "pde": np.asarray(pde, dtype=np.float64),
        "world_from_model": world_from_model,
        "model": np.array(str(model_path)),
        "spec": np.array(str(spec or "")),
        "take": np.array(str(take)),
        "camera_names": np.array(list(camera_names)),
        "frame_indices": np.asarray(frame_indices),
        "bone_scales": model.scales,
    }
    streamed = {}
    if save_vertices:
        chunks = (model.pose(theta[s:s + VERTEX_CHUNK_FRAMES]).vertices for s in range(0, len(theta),
                                                                                      VERTEX_CHUNK_FRAMES))
        streamed["vertices"] = ((len(theta), model.n_vertices, 3), np.float32, chunks)
    path = Path(out_dir) / MOTION_FILE
    save_npz_streamed(path, arrays, streamed)
    return path


def _string(z, key: str, path: Path, default: str | None = None) -> str:
    if key not in z.files:
        if default is not None:
            return default
        raise InputError(f"missing array {key!r}", path)
    return str(np.asarray(z[key]).reshape(-1)[0]) if np.asarray(z[key]).size else ""


def motion_path(out: str | Path) -> Path:
    """`out` itself if it is a file, else `out`/motion.npz."""
    p = Path(out)
    return p / MOTION_FILE if p.is_dir() else p


def read_motion(out: str | Path) -> Motion:
    """Read and validate a tracker output (its directory or the motion.npz itself).

    Raises:
        InputError: missing file or array, wrong shapes, non-finite joints, bad fps or placement.
    """
    from skintrack.documents import open_npz

    path = require_file(motion_path(out), "motion file")
    z = open_npz(path, "motion file")
    with z:
        for key in ("bone_names", "bone_heads_world", "theta", "dof_names", "fps", "world_from_model"):
            if key not in z.files:
                raise InputError(f"missing array {key!r}", path)
        names = tuple(str(n) for n in z["bone_names"])
        heads = np.asarray(z["bone_heads_world"], dtype=np.float64)
        theta = np.asarray(z["theta"], dtype=np.float64)
        dof_names = tuple(str(n) for n in z["dof_names"])
        fps = float(np.asarray(z["fps"]).reshape(-1)[0])
        wfm = np.asarray(z["world_from_model"], dtype=np.float64)
        if heads.ndim != 3 or heads.shape[1:] != (len(names), 3) or heads.shape[0] == 0:
            raise InputError(f"bone_heads_world must be (F, {len(names)}, 3) with F > 0, got {heads.shape}", path)
        n = heads.shape[0]
        if theta.shape != (n, len(dof_names)):
            raise InputError(f"theta must be ({n}, {len(dof_names)}), got {theta.shape}", path)
        if not (np.all(np.isfinite(heads)) and np.all(np.isfinite(theta))):
            raise InputError("bone_heads_world or theta has non-finite values", path)
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(f"fps must be positive, got {fps}", path)
        if wfm.shape != (4, 4) or not np.allclose(wfm[:3, :3] @ wfm[:3, :3].T, np.eye(3), atol=1e-6):
            raise InputError("world_from_model must be a rigid (4, 4) transform", path)
        pde = np.asarray(z["pde"], dtype=np.float64) if "pde" in z.files else np.zeros((n, 0))
        if pde.ndim != 2 or pde.shape[0] != n:
            raise InputError(f"pde must be ({n}, C), got {pde.shape}", path)
        if "camera_names" in z.files:
            cams = tuple(str(c) for c in z["camera_names"])
            if len(cams) != pde.shape[1]:
                raise InputError(f"camera_names has {len(cams)} names for {pde.shape[1]} PDE columns", path)
        else:
            cams = tuple(f"cam{c}" for c in range(pde.shape[1]))
        verts = None
        if "vertices" in z.files:
            verts = np.asarray(z["vertices"])
            if verts.ndim != 3 or verts.shape[0] != n or verts.shape[2] != 3:
                raise InputError(f"vertices must be ({n}, V, 3), got {verts.shape}", path)
        scales = None
        if "bone_scales" in z.files:
            scales = np.asarray(z["bone_scales"], dtype=np.float64)
            if scales.shape != (len(names), 3) or not np.all(np.isfinite(scales)) or np.any(scales <= 0):
                raise InputError(f"bone_scales must be ({len(names)}, 3), finite and positive", path)
        return Motion(
            bone_names=names,
            bone_heads_world=heads,
            theta=theta,
            dof_names=dof_names,
            fps=fps,
            pde=pde,
            world_from_model=wfm,
            model=_string(z, "model", path, "builtin"),
            spec=_string(z, "spec", path, ""),
            take=_string(z, "take", path, ""),
            vertices=verts,
            camera_names=cams,
            path=path,
            bone_scales=scales,
        )
