"""BVH export of a tracked skeleton (Biovision hierarchy, as Blender and MotionBuilder read it).

Layout (see docs/exports.md):
* joints are the model's bones, with their names, in the model's tree;
* each joint's rest frame has the output frame's axes (Y up, see `skintrack.export.axes`), so the
  OFFSETs are the rest joint positions relative to the parent, and every rotation channel is the
  bone's rotation relative to its rest orientation;
* the root has ``Xposition Yposition Zposition`` (its head in the output frame; OFFSET 0 0 0) and
  three rotation channels; other joints have three rotation channels, plus position channels (the
  full offset from the parent joint, in the parent's frame) if they have translational DoFs;
* leaf joints end in an End Site towards the far end of the mesh part they carry;
* units: metres, or centimetres with scale=100; frame time = 1 / the take's fps.

BVH semantics: for channels "Zrotation Yrotation Xrotation" the joint's rotation is
Rz(a) @ Ry(b) @ Rx(c), and ``global_joint = global_parent @ Translate(offset) @ Rotation``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.errors import InputError
from skintrack.export.euler import ORDERS, continuous_euler
from skintrack.export.skeleton import PosedSkeleton, local_transforms, pose_skeleton
from skintrack.io_utils import write_text_atomic

_END_SITE_FALLBACK = 0.05


@dataclass(frozen=True, eq=False)
class BvhMotion:
    """Everything a BVH file holds, in the file's units.

    Attributes:
        names: (B,) joint names, topological (parents before children).
        parents: (B,) int64 parent joint, -1 for the root (exactly one root).
        offsets: (B, 3) float64 rest offset from the parent joint, parent's frame (root: zeros).
        end_sites: (B, 3) float64 End Site offset of each leaf joint (ignored for inner joints).
        position_channels: (B,) bool, joints with X/Y/Zposition channels (always the root).
        positions: (F, B, 3) float64 position channel values (root: its position; others: their
            full offset from the parent), used where position_channels is set.
        rotations_deg: (F, B, 3) float64 Euler angles in degrees, in the order of `order`.
        order: rotation channel order, one of `euler.ORDERS`.
        frame_time: seconds per frame.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    end_sites: np.ndarray
    position_channels: np.ndarray
    positions: np.ndarray
    rotations_deg: np.ndarray
    order: str
    frame_time: float


def end_site_offsets(model, out_from_model: np.ndarray) -> np.ndarray:
    """(B, 3) End Site offsets (output frame, metres) for leaf bones of a `BodyModel`.

    The far end of a leaf is taken at twice the distance to the centroid of the vertices it carries
    most (a head's crown, a hand's fingertips, roughly); a bone carrying none gets a short stub
    along its parent offset.
    """
    rig = model.rig
    rest = np.asarray(rig.model_from_bone_rest, dtype=np.float64)
    heads = rest[:, :3, 3]
    verts = np.asarray(rig.vertices_rest, dtype=np.float64)
    sb = np.asarray(rig.skin_bones)
    sw = np.asarray(rig.skin_weights)
    dominant = sb[np.arange(sb.shape[0]), np.argmax(sw, axis=1)]
    parents = np.asarray(model.parents)
    out = np.zeros((len(parents), 3))
    R = out_from_model[:3, :3]
    for b in range(len(parents)):
        mine = verts[dominant == b]
        if mine.shape[0]:
            out[b] = 2.0 * (mine.mean(axis=0) - heads[b])
        if np.linalg.norm(out[b]) < 1e-6:
            p = parents[b]
            d = heads[b] - heads[p] if p >= 0 else np.array([0.0, 1.0, 0.0])
            n = np.linalg.norm(d)
            out[b] = _END_SITE_FALLBACK * (d / n if n > 0 else np.array([0.0, 1.0, 0.0]))
    return out @ R.T


def bvh_motion(
    skeleton: PosedSkeleton, end_sites: np.ndarray, order: str = "ZYX", scale: float = 1.0
) -> BvhMotion:
    """Convert posed bones to BVH channels.

    Args:
        skeleton: the motion's bones in the output frame (`skeleton.pose_skeleton`).
        end_sites: (B, 3) End Site offsets, output frame, metres (`end_site_offsets`).
        order: rotation channel order.
        scale: file units per metre (1 for metres, 100 for centimetres).
    """
    if order not in ORDERS:
        raise InputError(f"rotation order must be one of {', '.join(ORDERS)}, got {order!r}")
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"scale must be positive, got {scale}")
    parents = skeleton.parents
    roots = np.flatnonzero(parents < 0)
    if len(roots) != 1 or roots[0] != 0:
        raise InputError(f"BVH needs one root bone first in the tree, the model has roots {roots.tolist()}")
    B = len(parents)
    rest = skeleton.out_from_bone_rest
    posed = skeleton.out_from_bone
    # Each BVH joint frame = bone frame with the rest orientation removed: out_from_joint = out_from_bone @ R_rest^T.
    joint = posed.copy()
    joint[..., :3, :3] = posed[..., :3, :3] @ np.swapaxes(rest[:, :3, :3], -1, -2)
    local = local_transforms(joint, parents)
    offsets = np.zeros((B, 3))
    for b in range(1, B):
        offsets[b] = rest[b, :3, 3] - rest[parents[b], :3, 3]
    pos_ch = skeleton.has_translation.copy()
    pos_ch[0] = True
    rotations = np.stack([continuous_euler(local[:, b, :3, :3], order) for b in range(B)], axis=1)
    return BvhMotion(
        names=skeleton.bone_names,
        parents=parents,
        offsets=offsets * scale,
        end_sites=np.asarray(end_sites, dtype=np.float64) * scale,
        position_channels=pos_ch,
        positions=local[..., :3, 3] * scale,
        rotations_deg=np.degrees(rotations),
        order=order,
        frame_time=1.0 / skeleton.fps,
    )


def _fmt(v: np.ndarray) -> str:
    return " ".join(f"{x:.6f}" for x in v)


def bvh_text(m: BvhMotion) -> str:
    """The BVH file's text for `m` (LF line endings, tab indentation)."""
    children: list[list[int]] = [[] for _ in m.names]
    for b, p in enumerate(m.parents):
        if p >= 0:
            children[p].append(b)
    rot_channels = " ".join(f"{a}rotation" for a in m.order)
    lines = ["HIERARCHY"]
    column_of: list[tuple[int, str]] = []

    def write(b: int, depth: int) -> None:
        ind = "\t" * depth
        lines.append(f"{ind}{'ROOT' if m.parents[b] < 0 else 'JOINT'} {m.names[b]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET {_fmt(m.offsets[b])}")
        if m.position_channels[b]:
            lines.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}")
            column_of.append((b, "pos"))
        else:
            lines.append(f"{ind}\tCHANNELS 3 {rot_channels}")
        column_of.append((b, "rot"))
        for c in children[b]:
            write(c, depth + 1)
        if not children[b]:
            lines.append(f"{ind}\tEnd Site")
            lines.append(f"{ind}\t{{")
            lines.append(f"{ind}\t\tOFFSET {_fmt(m.end_sites[b])}")
            lines.append(f"{ind}\t}}")
        lines.append(f"{ind}}}")

    for name in m.names:
        if any(c.isspace() for c in name) or not name:
            raise InputError(f"BVH joint names cannot be empty or contain spaces: {name!r}")
    write(0, 0)
    n_frames = m.rotations_deg.shape[0]
    lines += ["MOTION", f"Frames: {n_frames}", f"Frame Time: {m.frame_time:.8f}"]
    blocks = [m.positions[:, b] if kind == "pos" else m.rotations_deg[:, b] for b, kind in column_of]
    table = np.concatenate(blocks, axis=1)
    lines += [_fmt(row) for row in table]
    return "\n".join(lines) + "\n"


def write_bvh(path: str | Path, model, motion, order: str = "ZYX", scale: float = 1.0, up: str = "z") -> Path:
    """Write the BVH of `motion` (a `Motion`) tracked with `model` (a `BodyModel`) to `path`, atomically."""
    skeleton = pose_skeleton(model, motion, up)
    m = bvh_motion(skeleton, end_site_offsets(model, skeleton.out_from_model), order, scale)
    write_text_atomic(path, bvh_text(m))
    return Path(path)
