"""Procedural clothing and skin texture on a model's UVs, with features a tracker can follow.

Each vertex gets a body region from the bone that carries most of its skin weight (and, for the
torso, its height relative to the waist): shoes, trousers, shirt, skin, hair. Each triangle takes its
vertices' most frequent region. The triangles are rasterized in UV space to give every texel a region
(gaps between UV charts take the nearest chart's region), and each region is painted with its own
pattern: stripes and patches on the shirt, a multi-scale mottled weave on the trousers, faint blotches
on the skin. Colours keep away from the blue of the chroma room.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from skintrack.model.rig import Rig
from skintrack.render.raster import rasterize
from skintrack.synth.noise import fractal_noise

SHOES, TROUSERS, SHIRT, SKIN, HAIR = range(5)
REGION_NAMES = ("shoes", "trousers", "shirt", "skin", "hair")

#: Bone name patterns (fnmatch, lower case) of each region; "torso" bones are split at the waist.
_BONE_REGIONS: tuple[tuple[str, int | str], ...] = (
    ("*foot*", SHOES),
    ("*toe*", SHOES),
    ("*upperleg*", TROUSERS),
    ("*lowerleg*", TROUSERS),
    ("*thigh*", TROUSERS),
    ("*shin*", TROUSERS),
    ("*calf*", TROUSERS),
    ("*pelvis*", "torso"),
    ("root", "torso"),
    ("*hip*", "torso"),
    ("*spine*", "torso"),
    ("*chest*", SHIRT),
    ("*clavicle*", SHIRT),
    ("*shoulder*", SHIRT),
    ("*upperarm*", SHIRT),
    ("*lowerarm*", SKIN),
    ("*forearm*", SKIN),
    ("*wrist*", SKIN),
    ("*hand*", SKIN),
    ("*finger*", SKIN),
    ("*metacarpal*", SKIN),
    ("*thumb*", SKIN),
    ("*neck*", SKIN),
    ("*head*", "head"),
    ("*eye*", SKIN),
)


@dataclass(frozen=True, eq=False)
class BodyTexture:
    """A texture image and the regions it was painted from.

    Attributes:
        image: (S, S, 3) uint8 BGR texture (glTF UV convention: (0, 0) top-left, v down).
        vertex_region: (V,) int64 region of each vertex (SHOES ... HAIR).
        triangle_region: (T,) int64 region of each triangle.
    """

    image: np.ndarray
    vertex_region: np.ndarray
    triangle_region: np.ndarray


def _bone_kind(name: str) -> int | str | None:
    low = name.lower()
    for pattern, kind in _BONE_REGIONS:
        if fnmatch.fnmatchcase(low, pattern):
            return kind
    return None


def vertex_regions(rig: Rig, up_axis: int = 1) -> np.ndarray:
    """(V,) int64 body region of each rest vertex of `rig` (model frame, `up_axis` up)."""
    verts = rig.vertices_rest
    height_coord = verts[:, up_axis]
    floor, top = float(height_coord.min()), float(height_coord.max())
    tall = max(top - floor, 1e-6)
    rel = (height_coord - floor) / tall
    dominant = rig.skin_bones[np.arange(rig.n_vertices), np.argmax(rig.skin_weights, axis=1)]
    kinds = [_bone_kind(n) for n in rig.bone_names]
    joints = rig.joints_rest()
    legs = [i for i, k in enumerate(kinds) if k == TROUSERS]
    hip_height = (float(np.max(joints[legs, up_axis]) - floor) / tall) if legs else 0.5
    waist = hip_height + 0.055
    # Fallback by height for bones no pattern names.
    by_height = np.where(rel < 0.04, SHOES, np.where(rel < waist, TROUSERS, np.where(rel < 0.83, SHIRT, SKIN)))
    region = by_height.copy()
    for b, kind in enumerate(kinds):
        sel = dominant == b
        if kind is None or not sel.any():
            continue
        if kind == "torso":
            region[sel] = np.where(rel[sel] < waist, TROUSERS, SHIRT)
        elif kind == "head":
            head_y = (joints[b, up_axis] - floor) / tall
            forward = 2 if up_axis == 1 else 1
            face = verts[sel, forward] > joints[b, forward] + 0.02
            cap = rel[sel] > head_y + 0.55 * (1.0 - head_y)
            back = (rel[sel] > head_y + 0.25 * (1.0 - head_y)) & ~face
            region[sel] = np.where(cap | back, HAIR, SKIN)
        else:
            region[sel] = kind
    return region.astype(np.int64)


def triangle_regions(triangles: np.ndarray, vertex_region: np.ndarray) -> np.ndarray:
    """(T,) int64: each triangle's most frequent vertex region (ties: the first vertex's)."""
    r = vertex_region[triangles]
    same12 = r[:, 1] == r[:, 2]
    return np.where(same12 & (r[:, 0] != r[:, 1]), r[:, 1], r[:, 0]).astype(np.int64)


def _palette(rng: np.random.Generator) -> dict[int, np.ndarray]:
    """Base colours (BGR 0-255) per region, varied a little by the seed; none close to chroma blue."""
    jitter = lambda c: np.clip(np.asarray(c, np.float32) * rng.uniform(0.9, 1.1, 3), 0, 255)  # noqa: E731
    return {
        SHOES: jitter([32, 36, 44]),
        TROUSERS: jitter([62, 84, 92]),
        SHIRT: jitter([40, 45, 175]),
        SKIN: jitter([118, 148, 196]),
        HAIR: jitter([24, 34, 52]),
    }


def _paint(region: int, size: int, rng: np.random.Generator, base: np.ndarray) -> np.ndarray:
    """(S, S, 3) float32 pattern of one region over the whole UV square."""
    v, u = np.mgrid[0:size, 0:size].astype(np.float32) / size
    n_lo = fractal_noise(size, 4, 3, rng)
    n_mid = fractal_noise(size, 32, 3, rng)
    n_hi = fractal_noise(size, 128, 2, rng)
    if region == SHIRT:
        warp = 0.6 * fractal_noise(size, 8, 2, rng)
        phase = 2.0 * np.pi * 38.0 * (0.8 * u + 0.6 * v) + 2.0 * warp
        stripe = 0.5 + 0.5 * np.tanh(3.0 * np.sin(phase))
        second = np.array([40, 170, 210], np.float32)  # ochre stripes on the base red
        col = base[None, None] * (1 - stripe[..., None]) + second[None, None] * stripe[..., None]
        patches = (n_mid > 1.1).astype(np.float32)
        col = col * (1.0 - 0.35 * patches[..., None]) + 0.1 * col * n_hi[..., None]
        return col * (1.0 + 0.12 * n_lo[..., None])
    if region == TROUSERS:
        weave = 0.5 + 0.5 * np.sin(2.0 * np.pi * 160.0 * (u + v)) * np.sin(2.0 * np.pi * 160.0 * (u - v))
        shade = 1.0 + 0.28 * n_mid + 0.15 * n_hi + 0.12 * n_lo + 0.08 * weave
        dots = (n_hi > 1.8).astype(np.float32)
        col = base[None, None] * shade[..., None]
        return col * (1.0 - 0.4 * dots[..., None]) + dots[..., None] * np.array([20, 40, 60], np.float32)
    if region == SKIN:
        shade = 1.0 + 0.07 * n_lo + 0.06 * n_mid + 0.03 * n_hi
        freckles = (n_mid > 1.9).astype(np.float32) * 0.12
        return base[None, None] * (shade - freckles)[..., None]
    if region == HAIR:
        streak = fractal_noise(size, 64, 2, rng)
        return base[None, None] * (1.0 + 0.35 * streak + 0.15 * n_lo)[..., None]
    return base[None, None] * (1.0 + 0.25 * n_mid + 0.1 * n_hi)[..., None]


def body_texture(rig: Rig, size: int = 1024, seed: int = 0, up_axis: int = 1) -> BodyTexture:
    """Paint the procedural texture of `rig` (which must have UVs).

    Args:
        rig: the (reduced or full) rig; its `uvs` (V, 2) in glTF convention are used.
        size: texture side S in texels.
        seed: patterns and colour jitter depend only on it.
        up_axis: the model's up axis at rest (1 for glTF +Y).

    Returns:
        BodyTexture with a (S, S, 3) uint8 BGR image.
    """
    if rig.uvs is None:
        raise ValueError(f"model {rig.source} has no texture coordinates")
    rng = np.random.default_rng(seed)
    vreg = vertex_regions(rig, up_axis)
    treg = triangle_regions(rig.triangles, vreg)
    px = np.empty((rig.n_vertices, 3))
    px[:, :2] = rig.uvs * size - 0.5
    px[:, 2] = 1.0
    tri_id = rasterize(px, rig.triangles, size, size).tri_id
    texel_region = np.where(tri_id >= 0, treg[np.maximum(tri_id, 0)], -1)
    empty = texel_region < 0
    if empty.all():
        texel_region[:] = SKIN
    elif empty.any():
        idx = ndimage.distance_transform_edt(empty, return_distances=False, return_indices=True)
        texel_region = texel_region[idx[0], idx[1]]
    palette = _palette(rng)
    image = np.zeros((size, size, 3), np.float32)
    for region in range(len(REGION_NAMES)):
        sel = texel_region == region
        if sel.any():
            image[sel] = _paint(region, size, rng, palette[region])[sel]
    return BodyTexture(
        image=np.clip(image + 0.5, 0, 255).astype(np.uint8),
        vertex_region=vreg,
        triangle_region=treg,
    )
