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


def joint_targets(motion: BvhMotion, pose: BvhPose, joint_map: JointMap, model: BodyModel, heading_frames: int = 5) -> Targets:
    """Model-frame IK targets for every frame of `pose` (FK of `motion`, possibly resampled).

    Args:
        motion: the clip (for its skeleton: parents, rest offsets, End Sites).
        pose: its forward kinematics in the bvh frame: positions (F, J, 3), rotations (F, J, 3, 3).
        joint_map: the correspondences.
        model: the subject.
        heading_frames: frames at the start averaged for the heading.
    """
    rig = model.rig
    rest_model = rig.joints_rest()
    rest_bvh = _rest_pose(motion)
    P, Rg = pose.positions, pose.rotations
    bones = list(int(b) for b in joint_map.model_bones)
    by_bone = {int(b): int(j) for b, j in zip(joint_map.model_bones, joint_map.bvh_joints)}

    def bvh_of(name: str) -> int | None:
        b = _bone(model, name)
        return None if b is None else by_bone.get(b)

    # Hip centre (the targets' root).
    hl, hr = bvh_of("upperleg01.L"), bvh_of("upperleg01.R")
    if hl is not None and hr is not None:
        hip_bones = (_bone(model, "upperleg01.L"), _bone(model, "upperleg01.R"))
        centre_bvh = 0.5 * (P[:, hl] + P[:, hr])
        centre_bvh_rest = 0.5 * (rest_bvh[hl] + rest_bvh[hr])
        centre_model = 0.5 * (rest_model[hip_bones[0]] + rest_model[hip_bones[1]])
    else:
        bj = list(by_bone.values())
        centre_bvh = P[:, bj].mean(axis=1)
        centre_bvh_rest = rest_bvh[bj].mean(axis=0)
        centre_model = rest_model[bones].mean(axis=0)

    # Scale: ratio of leg lengths (hip-knee-ankle), else of the mapped skeletons' extents.
    legs = []
    for side in ("L", "R"):
        names = (f"upperleg01.{side}", f"lowerleg01.{side}", f"foot.{side}")
        js = [bvh_of(n) for n in names]
        if None not in js:
            mb = [_bone(model, n) for n in names]
            lm = np.linalg.norm(rest_model[mb[0]] - rest_model[mb[1]]) + np.linalg.norm(rest_model[mb[1]] - rest_model[mb[2]])
            lb = np.linalg.norm(rest_bvh[js[0]] - rest_bvh[js[1]]) + np.linalg.norm(rest_bvh[js[1]] - rest_bvh[js[2]])
            legs.append(lm / lb)
    if legs:
        scale = float(np.mean(legs))
    else:
        bj = list(by_bone.values())
        scale = float(np.ptp(rest_model[bones], axis=0).max() / max(np.ptp(rest_bvh[bj], axis=0).max(), 1e-9))

    # Heading: the subject's left (hips + shoulders) at the first frames -> the model's left at rest.
    n_head = max(1, min(heading_frames, P.shape[0]))
    left_bvh = np.zeros((n_head, 3))
    left_model = np.zeros((1, 3))
    for a, b in (("upperleg01.L", "upperleg01.R"), ("upperarm01.L", "upperarm01.R")):
        ja, jb = bvh_of(a), bvh_of(b)
        if ja is not None and jb is not None:
            left_bvh += P[:n_head, ja] - P[:n_head, jb]
            left_model += rest_model[_bone(model, a)] - rest_model[_bone(model, b)]
    fwd_bvh = _heading(left_bvh).mean(axis=0)
    fwd_model = _heading(left_model)[0]
    ang = np.arctan2(fwd_bvh[0], fwd_bvh[2]) - np.arctan2(fwd_model[0], fwd_model[2])
    R = _yaw_matrix(-ang)

    # Floor: low percentile over frames of the lowest joint / End Site; model floor: lowest rest vertex.
    lowest = P[..., 1].min(axis=1)
    if pose.end_positions.shape[1]:
        lowest = np.minimum(lowest, pose.end_positions[..., 1].min(axis=1))
    floor_bvh = float(np.percentile(lowest, 5))
    floor_model = float((rig.vertices_rest @ model.up_axis).min())
    origin_bvh = np.array([centre_bvh[0, 0], floor_bvh, centre_bvh[0, 2]])
    origin_model = np.array([centre_model[0], floor_model, centre_model[2]])
    root_target = scale * (centre_bvh - origin_bvh) @ R.T + origin_model

    def oriented(anchor_target: np.ndarray, joint: int, offset_model: np.ndarray) -> np.ndarray:
        """Targets (F, 3) of a point rigid on BVH `joint`, offset_model (3,) from the anchor at rest."""
        return anchor_target + np.einsum("ij,fjk,k->fi", R, Rg[:, joint], R.T @ offset_model)

    F = P.shape[0]
    targets: dict[int, np.ndarray] = {}
    marker_ids: list[int] = []
    marker_weights: list[float] = []
    marker_pos: list[np.ndarray] = []
    mapped = set(bones)
    for b in sorted(bones):
        a = int(model.parents[b])
        while a >= 0 and a not in mapped:
            a = int(model.parents[a])
        j = by_bone[b]
        if a < 0:
            start_model, start_target, start_bvh, start_bvh_rest = centre_model, root_target, centre_bvh, centre_bvh_rest
        else:
            start_model, start_target = rest_model[a], targets[a]
            start_bvh, start_bvh_rest = P[:, by_bone[a]], rest_bvh[by_bone[a]]
        seg = P[:, j] - start_bvh
        seg_len = np.linalg.norm(seg, axis=1, keepdims=True)
        rest_len = max(float(np.linalg.norm(rest_bvh[j] - start_bvh_rest)), 1e-9)
        direction = (seg / np.maximum(seg_len, 1e-12)) @ R.T
        v = toe_marker(model, b) if "toe" in model.bone_names[b].lower() and a >= 0 else -1
        if v >= 0:
            # Toes: a midline vertex rather than the big toe's joint.
            marker_ids.append(v)
            marker_weights.append(W_TOE)
            marker_pos.append(start_target + np.linalg.norm(rig.vertices_rest[v] - start_model) * (seg_len / rest_len) * direction)
            continue
        targets[b] = start_target + np.linalg.norm(rest_model[b] - start_model) * (seg_len / rest_len) * direction

    # Pelvis: the root's unmapped children (spine base) ride on the BVH root joint's orientation.
    roots = [b for b in range(model.n_bones) if model.parents[b] < 0]
    bvh_root = int(np.flatnonzero(motion.parents < 0)[0])
    for r in roots:
        for c in range(model.n_bones):
            if model.parents[c] == r and c not in mapped:
                targets[c] = oriented(root_target, bvh_root, rest_model[c] - centre_model)

    order = sorted(targets)
    return Targets(
        bones=np.array(order, dtype=np.int64),
        positions=np.stack([targets[b] for b in order], axis=1),
        vertices=np.array(marker_ids, dtype=np.int64),
        vertex_positions=np.stack(marker_pos, axis=1) if marker_pos else np.zeros((F, 0, 3)),
        vertex_weights=np.array(marker_weights, dtype=np.float64),
        scale=scale,
        model_from_bvh_rotation=R,
    )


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
