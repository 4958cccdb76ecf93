"""Body plan of the built-in subject: joint positions and the implicit-surface primitives around them.

Everything here is for the reference subject (`REFERENCE_HEIGHT` = 1.70 m) in the model frame
(metres, +Y up, facing +Z, the subject's left at +X), with the floor at y = 0; `skintrack.model.builtin`
moves the origin to the pelvis and scales to the requested height. Proportions follow anthropometric
segment ratios of stature (Drillis & Contini as tabulated by Winter, "Biomechanics and Motor Control of
Human Movement") and the shared Anny subjects' joint layout (A-pose, arms 45 degrees down).

The surface is the zero level set of a smooth union of signed distances to primitives (round cones and
ellipsoids). Each primitive belongs to one bone: the skin weights are derived from the distances to
each bone's primitives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

#: Height (metres) the body plan below is drawn for.
REFERENCE_HEIGHT = 1.70

#: Blend radius (metres) of the smooth union used where a primitive gives none.
DEFAULT_BLEND = 0.03


@dataclass(frozen=True, eq=False)
class RoundCone:
    """A capsule whose radius varies linearly from `radius_a` at `a` to `radius_b` at `b`.

    Attributes:
        bone: name of the bone the primitive belongs to.
        a, b: (3,) float64 end centres, model frame, metres.
        radius_a, radius_b: radii (metres) at `a` and `b`.
        blend: smooth-union radius (metres) with the primitives before it.
    """

    bone: str
    a: np.ndarray
    b: np.ndarray
    radius_a: float
    radius_b: float
    blend: float = DEFAULT_BLEND

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo (3,), hi (3,)) axis-aligned box containing the primitive."""
        lo = np.minimum(self.a - self.radius_a, self.b - self.radius_b)
        hi = np.maximum(self.a + self.radius_a, self.b + self.radius_b)
        return lo, hi

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (N,) float64 of `points` (N, 3) float64, model frame; negative inside."""
        return round_cone_sdf(points, self.a, self.b, self.radius_a, self.radius_b)


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """An ellipsoid with semi-axes `semi` along the columns of `model_from_local`.

    Attributes:
        bone: name of the bone the primitive belongs to.
        centre: (3,) float64, model frame, metres.
        model_from_local: (3, 3) float64 rotation whose columns are the ellipsoid's axes.
        semi: (3,) float64 semi-axis lengths (metres).
        blend: smooth-union radius (metres) with the primitives before it.
    """

    bone: str
    centre: np.ndarray
    model_from_local: np.ndarray
    semi: np.ndarray
    blend: float = DEFAULT_BLEND

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo (3,), hi (3,)) axis-aligned box containing the primitive."""
        half = np.sqrt(np.sum((self.model_from_local * self.semi[None, :]) ** 2, axis=1))
        return self.centre - half, self.centre + half

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """Approximate signed distance (N,) float64 of `points` (N, 3) float64; negative inside."""
        local = (points - self.centre) @ self.model_from_local
        return ellipsoid_sdf(local, self.semi)


Primitive = RoundCone | Ellipsoid


def round_cone_sdf(points: np.ndarray, a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> np.ndarray:
    """Exact signed distance (N,) to the round cone a-b with radii ra, rb; points (N, 3) float64.

    The round cone is the convex hull of the spheres (a, ra) and (b, rb). Written with squared
    quantities scaled by |b - a|^2 to avoid square roots where possible (I. Quilez's formulation).
    """
    ba = b - a
    l2 = float(ba @ ba)
    rr = ra - rb
    a2 = l2 - rr * rr
    pa = points - a
    y = pa @ ba
    z = y - l2
    x2 = np.sum((pa * l2 - y[:, None] * ba) ** 2, axis=1)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    side = (np.sqrt(x2 * a2 / l2) + y * rr) / l2 - ra
    cap_b = np.sqrt(x2 + z2) / l2 - rb
    cap_a = np.sqrt(x2 + y2) / l2 - ra
    return np.where(np.sign(z) * a2 * z2 > k, cap_b, np.where(np.sign(y) * a2 * y2 < k, cap_a, side))


def ellipsoid_sdf(local: np.ndarray, semi: np.ndarray) -> np.ndarray:
    """Approximate signed distance (N,) to an axis-aligned ellipsoid; local (N, 3) in its frame.

    k0 (k0 - 1) / k1 with k0 = |p / semi|, k1 = |p / semi^2|: exact on the surface, a good
    approximation near it, and with the right sign everywhere.
    """
    k0 = np.linalg.norm(local / semi, axis=1)
    k1 = np.linalg.norm(local / (semi * semi), axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def smooth_min(a: np.ndarray, b: np.ndarray, blend: float) -> np.ndarray:
    """Polynomial smooth minimum of two distance fields (element-wise); equals min when |a-b| >= blend."""
    h = np.maximum(blend - np.abs(a - b), 0.0) / blend
    return np.minimum(a, b) - h * h * blend * 0.25


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def frame_along(direction, forward=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(3, 3) rotation with column 1 along `direction` and column 2 as close to `forward` as possible."""
    y = _unit(direction)
    z = np.asarray(forward, dtype=np.float64)
    z = _unit(z - (z @ y) * y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def joint_positions() -> dict[str, np.ndarray]:
    """Named landmarks (3,) float64 of the reference subject, metres, floor at y = 0.

    Keys are bone names (the bone's head, its joint) plus the end points used as tails:
    "head_top", "hand_tip.L/R", "toe_tip.L/R", "heel.L/R".
    """
    p: dict[str, np.ndarray] = {
        "root": np.array([0.0, 0.908, 0.0]),
        "spine05": np.array([0.0, 0.935, -0.02]),
        "spine03": np.array([0.0, 1.051, -0.02]),
        "spine01": np.array([0.0, 1.268, -0.035]),
        "neck01": np.array([0.0, 1.430, -0.025]),
        "head": np.array([0.0, 1.540, 0.0]),
        "head_top": np.array([0.0, 1.700, 0.0]),
    }
    down_out = np.array([np.sin(np.radians(45.0)), -np.cos(np.radians(45.0)), 0.0])
    for side, s in (("L", 1.0), ("R", -1.0)):
        m = np.array([s, 1.0, 1.0])
        shoulder = np.array([0.172, 1.352, -0.01])
        elbow = shoulder + 0.290 * down_out
        wrist = elbow + 0.250 * down_out
        p[f"clavicle.{side}"] = m * np.array([0.025, 1.375, 0.025])
        p[f"upperarm01.{side}"] = m * shoulder
        p[f"lowerarm01.{side}"] = m * elbow
        p[f"wrist.{side}"] = m * wrist
        p[f"hand_tip.{side}"] = m * (wrist + 0.185 * down_out)
        p[f"upperleg01.{side}"] = m * np.array([0.092, 0.878, 0.0])
        p[f"lowerleg01.{side}"] = m * np.array([0.103, 0.488, 0.01])
        p[f"foot.{side}"] = m * np.array([0.112, 0.078, -0.01])
        p[f"toe1-1.{side}"] = m * np.array([0.120, 0.026, 0.135])
        p[f"toe_tip.{side}"] = m * np.array([0.124, 0.020, 0.200])
        p[f"heel.{side}"] = m * np.array([0.110, 0.040, -0.060])
    return p


def _ell(bone, centre, semi, axes=None, blend=DEFAULT_BLEND) -> Ellipsoid:
    r = np.eye(3) if axes is None else np.asarray(axes, dtype=np.float64)
    return Ellipsoid(bone, np.asarray(centre, float), r, np.asarray(semi, float), blend)


def _cone(bone, a, b, ra, rb, blend=DEFAULT_BLEND) -> RoundCone:
    return RoundCone(bone, np.asarray(a, float), np.asarray(b, float), float(ra), float(rb), blend)


def body_primitives(neck_bone: str = "neck01") -> tuple[Primitive, ...]:
    """The primitives (in smooth-union order) of the reference subject, floor at y = 0.

    Args:
        neck_bone: the bone that carries the neck (a tracked neck bone, or "head" without one).
    """
    j = joint_positions()
    prims: list[Primitive] = [
        # Pelvis, buttocks, abdomen, chest, shoulder girdle.
        _ell("root", [0.0, 0.925, -0.005], [0.155, 0.105, 0.110], blend=0.05),
        _ell("root", [0.062, 0.875, -0.050], [0.088, 0.095, 0.080], blend=0.04),
        _ell("root", [-0.062, 0.875, -0.050], [0.088, 0.095, 0.080], blend=0.04),
        _ell("spine05", [0.0, 1.045, 0.0], [0.145, 0.120, 0.102], blend=0.06),
        _ell("spine03", [0.0, 1.195, 0.005], [0.160, 0.140, 0.110], blend=0.06),
        _ell("spine03", [0.060, 1.215, 0.045], [0.080, 0.065, 0.060], blend=0.05),
        _ell("spine03", [-0.060, 1.215, 0.045], [0.080, 0.065, 0.060], blend=0.05),
        _ell("spine01", [0.0, 1.320, -0.015], [0.165, 0.080, 0.095], blend=0.06),
        _cone(neck_bone, [0.0, 1.36, -0.02], [0.0, 1.56, 0.005], 0.060, 0.050, blend=0.04),
        # Head: skull, jaw, nose, ears.
        _ell("head", [0.0, 1.598, 0.008], [0.077, 0.102, 0.096], blend=0.03),
        _ell("head", [0.0, 1.545, 0.035], [0.056, 0.050, 0.060], blend=0.035),
        _ell("head", [0.0, 1.582, 0.100], [0.013, 0.024, 0.020], blend=0.015),
    ]
    for side, s in (("L", 1.0), ("R", -1.0)):
        m = np.array([s, 1.0, 1.0])
        prims.append(_ell("head", m * [0.076, 1.592, -0.002], [0.012, 0.030, 0.018], blend=0.012))
        # Trapezius from the neck to the shoulder, deltoid on the shoulder joint.
        shoulder = j[f"upperarm01.{side}"]
        elbow = j[f"lowerarm01.{side}"]
        wrist = j[f"wrist.{side}"]
        prims.append(_cone(f"clavicle.{side}", m * [0.035, 1.405, -0.03], shoulder + [0, 0.01, -0.01], 0.050, 0.045,
                           blend=0.04))
        prims.append(_ell(f"upperarm01.{side}", shoulder + m * [0.012, -0.01, 0.0], [0.056, 0.062, 0.056],
                          axes=frame_along(elbow - shoulder), blend=0.04))
        # Upper arm, forearm (with its muscle bulge), hand and thumb.
        prims.append(_cone(f"upperarm01.{side}", shoulder, elbow, 0.047, 0.036, blend=0.03))
        fore = frame_along(wrist - elbow)
        prims.append(_cone(f"lowerarm01.{side}", elbow, wrist, 0.037, 0.026, blend=0.03))
        prims.append(_ell(f"lowerarm01.{side}", elbow + 0.08 * fore[:, 1], [0.040, 0.085, 0.036], axes=fore,
                          blend=0.03))
        hand_axes = frame_along(j[f"hand_tip.{side}"] - wrist)
        prims.append(_ell(f"wrist.{side}", wrist + 0.085 * hand_axes[:, 1], [0.021, 0.085, 0.043], axes=hand_axes,
                          blend=0.025))
        thumb_a = wrist + 0.025 * hand_axes[:, 1] + 0.028 * hand_axes[:, 2]
        thumb_b = wrist + 0.085 * hand_axes[:, 1] + 0.060 * hand_axes[:, 2]
        prims.append(_cone(f"wrist.{side}", thumb_a, thumb_b, 0.014, 0.010, blend=0.015))
        # Thigh, knee, calf (with its muscle), foot, toes.
        hip = j[f"upperleg01.{side}"]
        knee = j[f"lowerleg01.{side}"]
        ankle = j[f"foot.{side}"]
        prims.append(_cone(f"upperleg01.{side}", hip + m * [0.015, 0.0, 0.0], knee, 0.088, 0.054, blend=0.04))
        prims.append(_ell(f"upperleg01.{side}", hip + 0.45 * (knee - hip) + [0.0, 0.0, 0.02], [0.068, 0.150, 0.070],
                          axes=frame_along(knee - hip), blend=0.04))
        prims.append(_cone(f"lowerleg01.{side}", knee, ankle, 0.050, 0.032, blend=0.03))
        prims.append(_ell(f"lowerleg01.{side}", knee + 0.33 * (ankle - knee) + [0.0, 0.0, -0.022],
                          [0.046, 0.105, 0.046], axes=frame_along(ankle - knee), blend=0.03))
        ball = j[f"toe1-1.{side}"]
        heel = j[f"heel.{side}"]
        prims.append(_cone(f"foot.{side}", ankle, heel, 0.036, 0.036, blend=0.02))
        foot_axes = frame_along(ball - heel, forward=(0.0, 1.0, 0.0))
        prims.append(_ell(f"foot.{side}", 0.5 * (heel + ball) + [0.0, -0.002, 0.0], [0.043, 0.105, 0.032],
                          axes=foot_axes, blend=0.03))
        prims.append(_ell(f"toe1-1.{side}", ball + [0.0, 0.0, 0.028], [0.044, 0.045, 0.021],
                          axes=frame_along(j[f"toe_tip.{side}"] - ball, forward=(0.0, 1.0, 0.0)), blend=0.025))
    return tuple(prims)


#: Primitive kinds in the packed parameter table used by the compiled field kernel.
_KIND_CONE, _KIND_ELLIPSOID = 0, 1


@dataclass(frozen=True, eq=False)
class PackedPrimitives:
    """Primitives as flat arrays for `field_at` (P primitives).

    Attributes:
        kinds: (P,) int64, `_KIND_CONE` or `_KIND_ELLIPSOID`.
        params: (P, 15) float64; cone: a (3), b (3), radius_a, radius_b; ellipsoid: centre (3),
            model_from_local (9, row-major), semi (3).
        lo, hi: (P, 3) float64 bounding boxes grown by the evaluation margin.
        blends: (P,) float64 smooth-union radii.
    """

    kinds: np.ndarray
    params: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    blends: np.ndarray


def pack_primitives(prims: tuple[Primitive, ...], margin: float = 0.03) -> PackedPrimitives:
    """Pack `prims` for `field_at`; each box is grown by `margin` plus twice the primitive's blend radius.

    Farther from a primitive than that, it changes neither the sign of the smooth union nor its value
    near the surface.
    """
    kinds = np.zeros(len(prims), dtype=np.int64)
    params = np.zeros((len(prims), 15))
    lo = np.zeros((len(prims), 3))
    hi = np.zeros((len(prims), 3))
    blends = np.array([p.blend for p in prims], dtype=np.float64)
    for i, prim in enumerate(prims):
        if isinstance(prim, RoundCone):
            kinds[i] = _KIND_CONE
            params[i, :8] = np.concatenate([prim.a, prim.b, [prim.radius_a, prim.radius_b]])
        else:
            kinds[i] = _KIND_ELLIPSOID
            params[i] = np.concatenate([prim.centre, prim.model_from_local.ravel(), prim.semi])
        b_lo, b_hi = prim.bounds()
        grow = margin + 2.0 * prim.blend
        lo[i], hi[i] = b_lo - grow, b_hi + grow
    return PackedPrimitives(kinds, params, lo, hi, blends)


@numba.njit(cache=True)
def _cone_sdf_scalar(px, py, pz, q):
    bax, bay, baz = q[3] - q[0], q[4] - q[1], q[5] - q[2]
    l2 = bax * bax + bay * bay + baz * baz
    rr = q[6] - q[7]
    a2 = l2 - rr * rr
    pax, pay, paz = px - q[0], py - q[1], pz - q[2]
    y = pax * bax + pay * bay + paz * baz
    z = y - l2
    cx, cy, cz = pax * l2 - y * bax, pay * l2 - y * bay, paz * l2 - y * baz
    x2 = cx * cx + cy * cy + cz * cz
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    if np.sign(z) * a2 * z2 > k:
        return np.sqrt(x2 + z2) / l2 - q[7]
    if np.sign(y) * a2 * y2 < k:
        return np.sqrt(x2 + y2) / l2 - q[6]
    return (np.sqrt(x2 * a2 / l2) + y * rr) / l2 - q[6]


@numba.njit(cache=True)
def _ellipsoid_sdf_scalar(px, py, pz, q):
    dx, dy, dz = px - q[0], py - q[1], pz - q[2]
    k0 = 0.0
    k1 = 0.0
    for c in range(3):
        local = dx * q[3 + c] + dy * q[6 + c] + dz * q[9 + c]
        s = q[12 + c]
        k0 += (local / s) ** 2
        k1 += (local / (s * s)) ** 2
    k0 = np.sqrt(k0)
    k1 = np.sqrt(k1)
    return k0 * (k0 - 1.0) / max(k1, 1e-12)


@numba.njit(cache=True)
def _field_kernel(points, kinds, params, lo, hi, blends, far):
    n = points.shape[0]
    out = np.empty(n)
    for i in range(n):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        f = far
        for j in range(kinds.shape[0]):
            if px < lo[j, 0] or py < lo[j, 1] or pz < lo[j, 2] or px > hi[j, 0] or py > hi[j, 1] or pz > hi[j, 2]:
                continue
            if kinds[j] == 0:
                d = _cone_sdf_scalar(px, py, pz, params[j])
            else:
                d = _ellipsoid_sdf_scalar(px, py, pz, params[j])
            k = blends[j]
            h = max(k - abs(f - d), 0.0) / k
            f = min(f, d) - h * h * k * 0.25
        out[i] = f
    return out


def field_at(packed: PackedPrimitives, points: np.ndarray, far: float = 1.0) -> np.ndarray:
    """Smooth-union signed distance (N,) float64 at `points` (N, 3) float64, model frame (compiled).

    Points outside every primitive's grown box get `far`.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    return _field_kernel(pts, packed.kinds, packed.params, packed.lo, packed.hi, packed.blends, float(far))


def evaluate_field(prims: tuple[Primitive, ...], points: np.ndarray, far: float = 1.0,
                   margin: float = 0.03) -> np.ndarray:
    """Reference (pure numpy) implementation of `field_at` on unpacked primitives, for testing it."""
    field = np.full(points.shape[0], far)
    for prim in prims:
        idx = _inside_box(prim, points, margin + 2.0 * prim.blend)
        if idx.size:
            field[idx] = smooth_min(field[idx], prim.sdf(points[idx]), prim.blend)
    return field


def bone_distances(prims: tuple[Primitive, ...], bone_names: tuple[str, ...], points: np.ndarray,
                   reach: float) -> np.ndarray:
    """(N, B) float64: for each point and bone, the smallest signed distance to that bone's primitives.

    Points (N, 3) float64, model frame. Distances beyond `reach` (metres) are not computed: +inf.
    """
    out = np.full((points.shape[0], len(bone_names)), np.inf)
    for prim in prims:
        b = bone_names.index(prim.bone)
        idx = _inside_box(prim, points, reach)
        if idx.size:
            out[idx, b] = np.minimum(out[idx, b], prim.sdf(points[idx]))
    return out


def _inside_box(prim: Primitive, points: np.ndarray, margin: float) -> np.ndarray:
    lo, hi = prim.bounds()
    inside = np.all((points >= lo - margin) & (points <= hi + margin), axis=1)
    return np.flatnonzero(inside)
