"""Retargeting BVH motion capture onto a BodyModel: joint correspondence, scaling, axes, inverse kinematics.

Steps:

1. Correspondence (`map_joints`): BVH joints to model bones by name, for the CMU conventions
   (MotionBuilder-style ``LeftUpLeg/LeftLeg/LeftFoot/LeftToeBase/LeftShoulder(clavicle)/LeftArm/...``,
   3dsMax-style ``LeftHip/LeftKnee/LeftAnkle/LeftToe/LeftCollar/LeftShoulder(arm)/LeftElbow/...``,
   prefixed rigs such as ``Neo_LeftUpLeg``), or a user mapping file (YAML ``bvh_joint: model_bone``).
2. Targets (`joint_targets`): the BVH's Y-up axes are turned about the vertical so that the subject's
   heading at the clip's first frames matches the model's (facing +Z), scaled by the ratio of the leg
   lengths, and moved so that the hip centre of the first frame lies over the model's rest hip centre
   with the BVH floor on the model's floor. Segment directions come from the BVH, segment lengths from
   the model (scaled by how much the BVH segment is shorter than at the BVH's rest, for chords that
   span unmapped joints such as hip-to-neck), so the targets are reachable by the model.
3. Inverse kinematics (`solve_ik`): per frame, theta minimising the joint position errors plus small
   regularisation towards the previous frame and towards zero, within the DoF limits
   (`scipy.optimize.least_squares` with the model's analytic Jacobian), warm-started from the previous
   frame. A final vertical shift puts the feet on the floor. The pelvis follows the BVH root joint's
   orientation (both rigs' rest pelvis is upright); the head's own rotation is left to the
   regularisation (the rigs' rest head tilts differ), so the head follows the neck-to-head direction.

Names: ``bvh`` is the BVH file's frame (Y up, file units); ``model`` the model's frame (metres).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from skintrack.errors import InputError, require_file
from skintrack.model.body import BodyModel
from skintrack.synth.bvh import BvhMotion, BvhPose

log = logging.getLogger(__name__)

#: Canonical joints: the model bone names (Anny / built-in rig) each one corresponds to.
MODEL_BONES: dict[str, tuple[str, ...]] = {
    "hip.L": ("upperleg01.L",),
    "knee.L": ("lowerleg01.L",),
    "ankle.L": ("foot.L",),
    "toe.L": ("toe1-1.L",),
    "hip.R": ("upperleg01.R",),
    "knee.R": ("lowerleg01.R",),
    "ankle.R": ("foot.R",),
    "toe.R": ("toe1-1.R",),
    "neck": ("neck01",),
    "head": ("head",),
    "shoulder.L": ("upperarm01.L",),
    "elbow.L": ("lowerarm01.L",),
    "wrist.L": ("wrist.L",),
    "shoulder.R": ("upperarm01.R",),
    "elbow.R": ("lowerarm01.R",),
    "wrist.R": ("wrist.R",),
}
#: Canonical joints the retargeting cannot do without.
REQUIRED = ("hip.L", "knee.L", "ankle.L", "hip.R", "knee.R", "ankle.R", "neck", "shoulder.L", "elbow.L",
            "wrist.L", "shoulder.R", "elbow.R", "wrist.R")
#: Name prefixes stripped from BVH joint names before matching (exporters' namespaces).
PREFIXES = ("Neo_", "mixamorig:", "mixamorig_", "Bip01_", "Bip01 ")

#: IK weights: joint residuals (per metre), regularisation towards the previous frame and towards zero
#: (per radian or metre of theta).
W_JOINT = 1.0
W_PREV = 0.01
W_ZERO = 0.003
#: Weight of the toe targets: they set the foot's pitch; the model's 2-DoF ankle cannot follow every toe-out.
W_TOE = 0.3


def _bvh_names(side_conv: str) -> dict[str, tuple[str, ...]]:
    """Canonical joint -> candidate BVH names (after prefix stripping) for a naming convention."""
    out: dict[str, tuple[str, ...]] = {}
    for s, side in (("L", "Left"), ("R", "Right")):
        out[f"hip.{s}"] = (f"{side}UpLeg", f"{side}Hip", f"{side}Thigh")
        out[f"knee.{s}"] = (f"{side}Leg", f"{side}Knee", f"{side}Shin")
        out[f"ankle.{s}"] = (f"{side}Foot", f"{side}Ankle")
        out[f"toe.{s}"] = (f"{side}ToeBase", f"{side}Toe", f"{side}Toes")
        if side_conv == "max":
            # 3dsMax-friendly CMU: LeftCollar = clavicle, LeftShoulder = the shoulder joint.
            out[f"shoulder.{s}"] = (f"{side}Shoulder",)
        else:
            out[f"shoulder.{s}"] = (f"{side}Arm", f"{side}UpperArm")
        out[f"elbow.{s}"] = (f"{side}ForeArm", f"{side}Elbow", f"{side}LowerArm")
        out[f"wrist.{s}"] = (f"{side}Hand", f"{side}Wrist")
    out["neck"] = ("Neck", "lowerneck") if side_conv == "mb" else ("lowerneck", "Neck")
    out["head"] = ("Head",)
    return out


def _strip(name: str) -> str:
    for p in PREFIXES:
        if name.startswith(p):
            return name[len(p):]
    return name


@dataclass(frozen=True)
class JointMap:
    """BVH joint <-> model bone correspondences.

    Attributes:
        bvh_joints: (N,) int64 BVH joint indices.
        model_bones: (N,) int64 model bone indices.
        names: (N,) (bvh_joint_name, model_bone_name) pairs, for messages and the GT file.
    """

    bvh_joints: tuple[int, ...]
    model_bones: tuple[int, ...]
    names: tuple[tuple[str, str], ...]


def read_mapping(path: str | Path) -> dict[str, str]:
    """Read a YAML mapping file ``{bvh_joint: model_bone}``."""
    from skintrack.documents import load_yaml

    p = require_file(path, "joint mapping file")
    data = load_yaml(p, "joint mapping file")
    if not isinstance(data, dict) or not data or not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
        raise InputError("a joint mapping must be a YAML mapping of BVH joint names to model bone names", p)
    return dict(data)


def map_joints(motion: BvhMotion, model: BodyModel, mapping: dict[str, str] | None = None, mapping_source: str | None = None) -> JointMap:
    """Pair BVH joints with model bones, by the CMU naming conventions or a user `mapping`.

    Raises:
        InputError: a required model bone has no BVH joint (names them and the mapping option), or a
            user mapping names joints or bones that do not exist.
    """
    bones = {n: i for i, n in enumerate(model.bone_names)}
    joints = {n: i for i, n in enumerate(motion.joint_names)}
    pairs: list[tuple[int, int]] = []
    if mapping is not None:
        bad_j = [j for j in mapping if j not in joints]
        bad_b = [b for b in mapping.values() if b not in bones]
        if bad_j or bad_b:
            what = []
            if bad_j:
                what.append(f"BVH joints not in the file: {', '.join(bad_j)}")
            if bad_b:
                what.append(f"model bones not in the model: {', '.join(bad_b)}")
            raise InputError(f"joint mapping names {'; '.join(what)}", mapping_source)
        pairs = [(joints[j], bones[b]) for j, b in mapping.items()]
    else:
        stripped = {_strip(n): i for i, n in enumerate(motion.joint_names)}
        conv = "max" if ("LeftCollar" in stripped or "LeftHip" in stripped) and "LeftArm" not in stripped else "mb"
        candidates = _bvh_names(conv)
        missing = []
        for key, model_names in MODEL_BONES.items():
            b = next((bones[n] for n in model_names if n in bones), None)
            j = next((stripped[n] for n in candidates[key] if n in stripped), None)
            if b is None or j is None:
                if key in REQUIRED:
                    missing.append(model_names[0] if b is None else f"{model_names[0]} (BVH {'/'.join(candidates[key])})")
                continue
            pairs.append((j, b))
        if missing:
            raise InputError(
                f"cannot map these model bones to BVH joints: {', '.join(missing)}; give a joint mapping "
                "file (YAML bvh_joint: model_bone) with --map",
                motion.source or None,
            )
    if len({b for _, b in pairs}) != len(pairs):
        raise InputError("joint mapping uses a model bone twice", mapping_source)
    pairs.sort(key=lambda jb: jb[1])
    return JointMap(
        bvh_joints=tuple(j for j, _ in pairs),
        model_bones=tuple(b for _, b in pairs),
        names=tuple((motion.joint_names[j], model.bone_names[b]) for j, b in pairs),
    )


def _bone(model: BodyModel, name: str) -> int | None:
    return model.bone_names.index(name) if name in model.bone_names else None


def _heading(left: np.ndarray) -> np.ndarray:
    """Unit horizontal forward (F, 3) from left-pointing vectors (F, 3) in a Y-up frame: forward = left x up."""
    f = np.cross(left, np.array([0.0, 1.0, 0.0]))
    f[:, 1] = 0.0
    n = np.linalg.norm(f, axis=1, keepdims=True)
    return f / np.maximum(n, 1e-12)


def _yaw_matrix(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True, eq=False)
class Targets:
    """IK targets in the model frame.

    Attributes:
        bones: (N,) int64 model bones whose heads have a target.
        positions: (F, N, 3) float64 targets of those bone heads, model frame, metres.
        vertices: (M,) int64 model vertices with a target (markers on the toes).
        vertex_positions: (F, M, 3) float64 their targets.
        vertex_weights: (M,) float64 their IK weights.
        scale: metres per BVH unit applied to the root trajectory.
        model_from_bvh_rotation: (3, 3) float64 heading rotation about the vertical.
    """

    bones: np.ndarray
    positions: np.ndarray
    vertices: np.ndarray
    vertex_positions: np.ndarray
    vertex_weights: np.ndarray
    scale: float
    model_from_bvh_rotation: np.ndarray


def _rest_pose(motion: BvhMotion) -> np.ndarray:
    """(J, 3) joint positions of the BVH skeleton with all channels zero (its OFFSETs alone)."""
    p = np.zeros((motion.n_joints, 3))
    for j in range(motion.n_joints):
        a = motion.parents[j]
        p[j] = motion.offsets[j] + (p[a] if a >= 0 else 0.0)
    return p


def toe_marker(model: BodyModel, toe_bone: int) -> int:
    """The rest vertex nearest the centroid of the vertices mostly carried by `toe_bone` (-1 if none).

    It lies on the foot's midline, where the BVH toe joint is (the model's toe joint is the big toe's).
    """
    rig = model.rig
    dominant = rig.skin_bones[np.arange(rig.n_vertices), np.argmax(rig.skin_weights, axis=1)]
    ids = np.flatnonzero(dominant == toe_bone)
    if ids.size == 0:
        return -1
    c = rig.vertices_rest[ids].mean(axis=0)
    return int(ids[np.argmin(np.linalg.norm(rig.vertices_rest[ids] - c, axis=1))])


@dataclass(frozen=True, eq=False)
class _RestSkeletons:
    """The two rigs at rest and their mapped joints.

    Attributes:
        bones: (N,) mapped model bones, in the joint map's order.
        by_bone: model bone -> its BVH joint.
        bvh: (J, 3) float64 BVH joints with all channels zero, bvh frame, file units.
        model: (B, 3) float64 model bone heads at rest, model frame, metres.
    """

    bones: list[int]
    by_bone: dict[int, int]
    bvh: np.ndarray
    model: np.ndarray


@dataclass(frozen=True, eq=False)
class _HipCentre:
    """The targets' root: the centre of the hips (of all mapped joints when a hip is unmapped).

    Attributes:
        bvh: (F, 3) float64 per frame, bvh frame.
        bvh_rest: (3,) float64 at the BVH's rest, bvh frame.
        model: (3,) float64 at the model's rest, model frame.
    """

    bvh: np.ndarray
    bvh_rest: np.ndarray
    model: np.ndarray


@dataclass(frozen=True, eq=False)
class _SegmentTargets:
    """Targets of the mapped bones (see `_segment_targets`).

    Attributes:
        bones: model bone -> (F, 3) float64 target of its head, model frame.
        marker_ids: (M,) model vertices targeted instead of a toe bone's head.
        marker_weights: (M,) their IK weights.
        marker_positions: (M,) arrays (F, 3) float64 of their targets, model frame.
    """

    bones: dict[int, np.ndarray]
    marker_ids: list[int]
    marker_weights: list[float]
    marker_positions: list[np.ndarray]


def joint_targets(motion: BvhMotion, pose: BvhPose, joint_map: JointMap, model: BodyModel, heading_frames: int = 5) -> Targets:
    """Model-frame IK targets for every frame of `pose` (FK of `motion`, possibly resampled).

    Args:
        motion: the clip (for its skeleton: parents, rest offsets, End Sites).
        pose: its forward kinematics in the bvh frame: positions (F, J, 3), rotations (F, J, 3, 3).
        joint_map: the correspondences.
        model: the subject.
        heading_frames: frames at the start averaged for the heading.
    """
    rest = _RestSkeletons(bones=[int(b) for b in joint_map.model_bones],
                          by_bone={int(b): int(j) for b, j in zip(joint_map.model_bones, joint_map.bvh_joints)},
                          bvh=_rest_pose(motion), model=model.rig.joints_rest())
    centre = _hip_centre(model, rest, pose.positions)
    scale = _retarget_scale(model, rest)
    R = _heading_rotation(model, rest, pose.positions, heading_frames)
    root_target = _root_target(model, pose, centre, scale, R)
    segments = _segment_targets(model, rest, pose.positions, centre, root_target, R)
    targets = dict(segments.bones)
    targets.update(_pelvis_targets(motion, pose, model, rest, centre, root_target, R))
    order = sorted(targets)
    F = pose.positions.shape[0]
    marker_pos = segments.marker_positions
    return Targets(
        bones=np.array(order, dtype=np.int64),
        positions=np.stack([targets[b] for b in order], axis=1),
        vertices=np.array(segments.marker_ids, dtype=np.int64),
        vertex_positions=np.stack(marker_pos, axis=1) if marker_pos else np.zeros((F, 0, 3)),
        vertex_weights=np.array(segments.marker_weights, dtype=np.float64),
        scale=scale,
        model_from_bvh_rotation=R,
    )


def _bvh_joint(model: BodyModel, rest: _RestSkeletons, name: str) -> int | None:
    """The BVH joint mapped to model bone `name` (None when the bone is absent or unmapped)."""
    b = _bone(model, name)
    return None if b is None else rest.by_bone.get(b)


def _hip_centre(model: BodyModel, rest: _RestSkeletons, positions: np.ndarray) -> _HipCentre:
    """The hip centre in both rigs, from the BVH joint `positions` (F, J, 3) float64, bvh frame."""
    hl, hr = _bvh_joint(model, rest, "upperleg01.L"), _bvh_joint(model, rest, "upperleg01.R")
    if hl is not None and hr is not None:
        hip_bones = (_bone(model, "upperleg01.L"), _bone(model, "upperleg01.R"))
        return _HipCentre(bvh=0.5 * (positions[:, hl] + positions[:, hr]),
                          bvh_rest=0.5 * (rest.bvh[hl] + rest.bvh[hr]),
                          model=0.5 * (rest.model[hip_bones[0]] + rest.model[hip_bones[1]]))
    bj = list(rest.by_bone.values())
    return _HipCentre(bvh=positions[:, bj].mean(axis=1), bvh_rest=rest.bvh[bj].mean(axis=0),
                      model=rest.model[rest.bones].mean(axis=0))


def _retarget_scale(model: BodyModel, rest: _RestSkeletons) -> float:
    """Metres per BVH unit: the ratio of the leg lengths (hip-knee-ankle), else of the mapped skeletons' extents."""
    legs = []
    for side in ("L", "R"):
        names = (f"upperleg01.{side}", f"lowerleg01.{side}", f"foot.{side}")
        js = [_bvh_joint(model, rest, n) for n in names]
        if None not in js:
            mb = [_bone(model, n) for n in names]
            lm = (np.linalg.norm(rest.model[mb[0]] - rest.model[mb[1]])
                  + np.linalg.norm(rest.model[mb[1]] - rest.model[mb[2]]))
            lb = np.linalg.norm(rest.bvh[js[0]] - rest.bvh[js[1]]) + np.linalg.norm(rest.bvh[js[1]] - rest.bvh[js[2]])
            legs.append(lm / lb)
    if legs:
        return float(np.mean(legs))
    bj = list(rest.by_bone.values())
    return float(np.ptp(rest.model[rest.bones], axis=0).max() / max(np.ptp(rest.bvh[bj], axis=0).max(), 1e-9))


def _heading_rotation(model: BodyModel, rest: _RestSkeletons, positions: np.ndarray, heading_frames: int) -> np.ndarray:
    """(3, 3) float64 model_from_bvh rotation about the vertical: the subject's left (hips + shoulders)
    averaged over the first `heading_frames` frames of `positions` ((F, J, 3) float64, bvh frame) is
    turned onto the model's left at rest."""
    n_head = max(1, min(heading_frames, positions.shape[0]))
    left_bvh = np.zeros((n_head, 3))
    left_model = np.zeros((1, 3))
    for a, b in (("upperleg01.L", "upperleg01.R"), ("upperarm01.L", "upperarm01.R")):
        ja, jb = _bvh_joint(model, rest, a), _bvh_joint(model, rest, b)
        if ja is not None and jb is not None:
            left_bvh += positions[:n_head, ja] - positions[:n_head, jb]
            left_model += rest.model[_bone(model, a)] - rest.model[_bone(model, b)]
    fwd_bvh = _heading(left_bvh).mean(axis=0)
    fwd_model = _heading(left_model)[0]
    ang = np.arctan2(fwd_bvh[0], fwd_bvh[2]) - np.arctan2(fwd_model[0], fwd_model[2])
    return _yaw_matrix(-ang)


def _root_target(model: BodyModel, pose: BvhPose, centre: _HipCentre, scale: float, R: np.ndarray) -> np.ndarray:
    """(F, 3) float64 hip centre targets, model frame.

    The BVH hip centre's trajectory, scaled by `scale` (metres per BVH unit) and turned by R ((3, 3)
    model_from_bvh), with its first frame over the model's rest hip centre and the BVH floor (low
    percentile over frames of the lowest joint or End Site) on the model's floor (its lowest rest vertex).
    """
    lowest = pose.positions[..., 1].min(axis=1)
    if pose.end_positions.shape[1]:
        lowest = np.minimum(lowest, pose.end_positions[..., 1].min(axis=1))
    floor_bvh = float(np.percentile(lowest, 5))
    floor_model = float((model.rig.vertices_rest @ model.up_axis).min())
    origin_bvh = np.array([centre.bvh[0, 0], floor_bvh, centre.bvh[0, 2]])
    origin_model = np.array([centre.model[0], floor_model, centre.model[2]])
    return scale * (centre.bvh - origin_bvh) @ R.T + origin_model


def _segment_targets(model: BodyModel, rest: _RestSkeletons, positions: np.ndarray, centre: _HipCentre,
                     root_target: np.ndarray, R: np.ndarray) -> _SegmentTargets:
    """Targets of the mapped bones' heads, parents first, each from its nearest mapped ancestor's target.

    Segment directions come from the BVH, lengths from the model, scaled by how much the BVH segment is
    shorter than at the BVH's rest; toe bones get a midline vertex target (`toe_marker`) instead.

    Args:
        positions: (F, J, 3) float64 BVH joint positions, bvh frame.
        centre: the hip centre (the start of segments without a mapped ancestor).
        root_target: (F, 3) float64 the hip centre's targets, model frame.
        R: (3, 3) float64 model_from_bvh heading rotation.
    """
    rig = model.rig
    P, by_bone = positions, rest.by_bone
    targets: dict[int, np.ndarray] = {}
    marker_ids: list[int] = []
    marker_weights: list[float] = []
    marker_pos: list[np.ndarray] = []
    mapped = set(rest.bones)
    for b in sorted(rest.bones):
        a = int(model.parents[b])
        while a >= 0 and a not in mapped:
            a = int(model.parents[a])
        j = by_bone[b]
        if a < 0:
            start_model, start_target = centre.model, root_target
            start_bvh, start_bvh_rest = centre.bvh, centre.bvh_rest
        else:
            start_model, start_target = rest.model[a], targets[a]
            start_bvh, start_bvh_rest = P[:, by_bone[a]], rest.bvh[by_bone[a]]
        seg = P[:, j] - start_bvh
        seg_len = np.linalg.norm(seg, axis=1, keepdims=True)
        rest_len = max(float(np.linalg.norm(rest.bvh[j] - start_bvh_rest)), 1e-9)
        direction = (seg / np.maximum(seg_len, 1e-12)) @ R.T
        v = toe_marker(model, b) if "toe" in model.bone_names[b].lower() and a >= 0 else -1
        if v >= 0:
            # Toes: a midline vertex rather than the big toe's joint.
            marker_ids.append(v)
            marker_weights.append(W_TOE)
            marker_pos.append(start_target + np.linalg.norm(rig.vertices_rest[v] - start_model) * (seg_len / rest_len) * direction)
            continue
        targets[b] = start_target + np.linalg.norm(rest.model[b] - start_model) * (seg_len / rest_len) * direction
    return _SegmentTargets(bones=targets, marker_ids=marker_ids, marker_weights=marker_weights,
                           marker_positions=marker_pos)


def _pelvis_targets(motion: BvhMotion, pose: BvhPose, model: BodyModel, rest: _RestSkeletons, centre: _HipCentre,
                    root_target: np.ndarray, R: np.ndarray) -> dict[int, np.ndarray]:
    """Targets of the model roots' unmapped children (spine base): points rigid on the BVH root joint
    (its rotations (F, 3, 3) from `pose`), at their rest offset from the hip centre.

    Args:
        root_target: (F, 3) float64 the hip centre's targets, model frame.
        R: (3, 3) float64 model_from_bvh heading rotation.
    Returns:
        model bone -> (F, 3) float64 target of its head, model frame.
    """
    mapped = set(rest.bones)
    roots = [b for b in range(model.n_bones) if model.parents[b] < 0]
    bvh_root = int(np.flatnonzero(motion.parents < 0)[0])
    out: dict[int, np.ndarray] = {}
    for r in roots:
        for c in range(model.n_bones):
            if model.parents[c] == r and c not in mapped:
                offset_model = rest.model[c] - centre.model
                out[c] = root_target + np.einsum("ij,fjk,k->fi", R, pose.rotations[:, bvh_root], R.T @ offset_model)
    return out


@dataclass(frozen=True, eq=False)
class IkResult:
    """Inverse kinematics over a clip.

    Attributes:
        theta: (F, D) float64 poses in the model's DoF (within the limits).
        joint_error: (F, N) float64 distance (metres) of each targeted bone head from its target.
    """

    theta: np.ndarray
    joint_error: np.ndarray


def solve_ik(model: BodyModel, targets: Targets, theta0: np.ndarray | None = None, progress=None) -> IkResult:
    """Per-frame bounded least squares on joint positions, warm-started from the previous frame.

    Args:
        model: the subject.
        targets: model-frame targets from `joint_targets`.
        theta0: (D,) float64 start for the first frame (default zero, the rest pose).
        progress: optional callable(n) called after each frame (a progress bar's update).
    """
    D = model.n_dofs
    lower, upper = model.lower, model.upper
    root = np.array([model.parents[d.bone] < 0 for d in model.dofs])
    zero_w = np.where(root, 0.0, W_ZERO)
    bones = targets.bones
    w_bone = np.full(3 * len(bones), W_JOINT)
    w_vert = np.repeat(targets.vertex_weights, 3)
    verts = targets.vertices
    use_verts = verts.size > 0
    F, N = targets.positions.shape[:2]
    theta = np.zeros((F, D))
    prev = np.zeros(D) if theta0 is None else np.asarray(theta0, dtype=np.float64)
    prev = np.clip(prev, lower, upper)
    err = np.zeros((F, N))
    eye = np.eye(D)
    velocity = None
    margin = np.minimum(1e-4, 0.25 * (upper - lower))
    for f in range(F):
        goal = targets.positions[f]
        vgoal = targets.vertex_positions[f]
        cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

        def evaluate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            key = x.tobytes()
            if key not in cache:
                joints, J = model.joints_and_jacobian(x)
                res = [w_bone * (joints[bones] - goal).ravel()]
                jac = [w_bone[:, None] * J[bones].reshape(-1, D)]
                if use_verts:
                    v, Jv = model.vertices_and_jacobian(x, verts)
                    res.append(w_vert * (v - vgoal).ravel())
                    jac.append(w_vert[:, None] * Jv.reshape(-1, D))
                res += [W_PREV * (x - prev), zero_w * x]
                jac += [W_PREV * eye, np.diag(zero_w)]
                cache.clear()
                cache[key] = (np.concatenate(res), np.vstack(jac))
            return cache[key]

        # Start from a constant-velocity prediction, inside the box.
        # (strictly inside: trf's scaling freezes a component that starts exactly on its bound).
        start = prev if velocity is None else prev + velocity
        start = np.clip(start, lower + margin, upper - margin)
        sol = least_squares(lambda x: evaluate(x)[0], start, jac=lambda x: evaluate(x)[1], bounds=(lower, upper),
                            method="trf", xtol=1e-7, ftol=1e-7, gtol=1e-8, max_nfev=60)
        x = model.clip(model.canonical(sol.x))  # the root's exp map at angle <= pi (spins)
        velocity = (x - prev) if f > 0 and np.array_equal(x, sol.x) else None
        theta[f] = x
        joints, _ = model.joints_and_jacobian(x)
        err[f] = np.linalg.norm(joints[bones] - goal, axis=1)
        prev = x
        if progress is not None:
            progress(1)
    return IkResult(theta=theta, joint_error=err)


def floor_shift(model: BodyModel, theta: np.ndarray, percentile: float = 10.0, chunk: int = 32) -> float:
    """Vertical offset (metres, along the model's up axis) that puts the feet on the floor.

    The floor is the model's lowest rest vertex; the clip's contact level is the `percentile` over
    frames of each frame's lowest vertex.
    """
    up = model.up_axis
    floor = float((model.rig.vertices_rest @ up).min())
    lows = []
    for s in range(0, theta.shape[0], chunk):
        v = model.pose(theta[s : s + chunk]).vertices
        lows.append((v @ up).min(axis=1))
    return floor - float(np.percentile(np.concatenate(lows), percentile))


def root_translation_dofs(model: BodyModel) -> np.ndarray:
    """(3, D) float64 matrix M with theta @ M.T = the root's translation in the model frame."""
    M = np.zeros((3, model.n_dofs))
    for i, d in enumerate(model.dofs):
        if d.kind == "trans" and model.parents[d.bone] < 0:
            M[:, i] = d.axis
    return M


def translate_root(model: BodyModel, theta: np.ndarray, offset_model: np.ndarray) -> np.ndarray:
    """theta (F, D) with the root moved by offset_model (3,) (model frame), via the root's translation DoFs."""
    M = root_translation_dofs(model)
    delta, *_ = np.linalg.lstsq(M, np.asarray(offset_model, dtype=np.float64), rcond=None)
    return theta + delta
