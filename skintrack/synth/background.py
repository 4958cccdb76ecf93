"""Room backgrounds: each camera's view of the empty room, ray-cast per pixel (vectorised).

The room is a box (`skintrack.synth.rigs.Room`): floor z = 0, ceiling, four walls. Each pixel's ray
from the camera centre is intersected with the box from inside; the hit point gets the surface's
colour (a paint texture in the surface's own coordinates, metres) under a few ceiling lights
(Lambert, 1/d^2) and an ambient term.

Styles:
* ``chroma``: the paper's blue chroma-key room; the floor a little darker than the walls; uneven
  paint (low-frequency colour noise) and a fine grain.
* ``textured``: an ordinary room (beige walls with blotches, a wooden plank floor): for testing
  background subtraction rather than chroma keying.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skintrack.camera.camera import Camera
from skintrack.errors import InputError
from skintrack.synth.noise import fractal_noise, sample_periodic
from skintrack.synth.rigs import Room

STYLES = ("chroma", "textured")
#: Ceiling lights (world, metres) as offsets in units of the room half extents, height below ceiling.
_LIGHTS = np.array([[0.5, 0.0], [-0.5, 0.0], [0.0, 0.6], [0.0, -0.6]])
#: Texels per metre of the fine and coarse paint textures, and their tile sizes in texels.
_FINE_PER_M, _FINE_SIZE = 400.0, 512
_COARSE_PER_M, _COARSE_SIZE = 24.0, 128


@dataclass(frozen=True)
class _Surface:
    base_bgr: np.ndarray  # (3,) float32 base colour 0-255
    coarse_bgr: np.ndarray  # (3,) float32 amplitude of the low-frequency colour variation
    grain: float  # amplitude of the fine grain (0-255)


def _surfaces(style: str) -> tuple[_Surface, _Surface, _Surface]:
    """(floor, walls, ceiling) for a style."""
    f = np.float32
    if style == "chroma":
        return (
            _Surface(np.array([128, 36, 19], f), np.array([9, 3, 2], f), 10.0),
            _Surface(np.array([152, 43, 23], f), np.array([10, 4, 2], f), 9.0),
            _Surface(np.array([160, 150, 145], f), np.array([4, 4, 4], f), 3.0),
        )
    return (
        _Surface(np.array([60, 95, 135], f), np.array([14, 16, 18], f), 16.0),
        _Surface(np.array([170, 190, 200], f), np.array([18, 16, 14], f), 7.0),
        _Surface(np.array([215, 215, 215], f), np.array([4, 4, 4], f), 2.0),
    )


def ray_box_hits(centers_world: np.ndarray, rays_world: np.ndarray, room: Room) -> tuple[np.ndarray, np.ndarray]:
    """Where rays from inside the room leave it.

    Args:
        centers_world: (3,) float64 ray origin inside the room (world, metres).
        rays_world: (N, 3) float64 unit directions (world).
        room: the box.

    Returns:
        points (N, 3) float64 hit points (world) and face (N,) int64: 0 floor, 1 ceiling,
        2 wall x = +half_x, 3 wall x = -half_x, 4 wall y = +half_y, 5 wall y = -half_y.
    """
    c = np.asarray(centers_world, dtype=np.float64)
    d = rays_world
    with np.errstate(divide="ignore", invalid="ignore"):
        tz = np.where(d[:, 2] < 0, (0.0 - c[2]) / d[:, 2], np.where(d[:, 2] > 0, (room.height - c[2]) / d[:, 2], np.inf))
        tx = np.where(d[:, 0] > 0, (room.half_x - c[0]) / d[:, 0], np.where(d[:, 0] < 0, (-room.half_x - c[0]) / d[:, 0], np.inf))
        ty = np.where(d[:, 1] > 0, (room.half_y - c[1]) / d[:, 1], np.where(d[:, 1] < 0, (-room.half_y - c[1]) / d[:, 1], np.inf))
    t = np.stack([tz, tx, ty], axis=1)
    axis = np.argmin(t, axis=1)
    tmin = t[np.arange(t.shape[0]), axis]
    points = c + tmin[:, None] * d
    face = np.where(
        axis == 0,
        np.where(d[:, 2] < 0, 0, 1),
        np.where(axis == 1, np.where(d[:, 0] > 0, 2, 3), np.where(d[:, 1] > 0, 4, 5)),
    ).astype(np.int64)
    return points, face


def _plane_coords(points: np.ndarray, face: np.ndarray) -> np.ndarray:
    """(N, 2) surface coordinates in metres of hit points on each face."""
    a = np.where(face <= 1, points[:, 0], np.where(face <= 3, points[:, 1], points[:, 0]))
    b = np.where(face <= 1, points[:, 1], points[:, 2])
    # Offsets per face so that walls do not repeat the same paint.
    return np.stack([a + 7.3 * face, b + 3.1 * face], axis=1)


def _normals(face: np.ndarray) -> np.ndarray:
    """(N, 3) inward unit normals of the faces."""
    table = np.array([[0, 0, 1], [0, 0, -1], [-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0]], dtype=np.float64)
    return table[face]


def _planks(coords: np.ndarray) -> np.ndarray:
    """(N,) float32 in [-1, 1]: a plank pattern (0.2 m wide boards with joints) for the textured floor."""
    board = np.floor(coords[:, 1] / 0.2)
    shift = np.mod(board * 0.37, 1.0) * 1.2
    along = np.mod(coords[:, 0] + shift, 1.2)
    joint = (np.mod(coords[:, 1], 0.2) < 0.006) | (along < 0.006)
    tone = np.sin(board * 12.9898) * 0.5
    return np.where(joint, -1.0, tone).astype(np.float32)


def render_room(camera: Camera, room: Room, style: str = "chroma", seed: int = 0) -> np.ndarray:
    """The empty room seen by `camera`.

    Args:
        camera: the camera (distortion honoured through `Camera.rays_world`).
        room: the box; the camera centre must lie inside it.
        style: "chroma" or "textured".
        seed: paint textures depend only on it (the same for every camera, so views agree).

    Returns:
        (H, W, 3) float32 BGR image, 0-255 (no sensor noise).
    """
    if style not in STYLES:
        raise InputError(f"unknown background '{style}': expected one of {', '.join(STYLES)}")
    rng = np.random.default_rng(seed)
    fine = fractal_noise(_FINE_SIZE, 64, 3, rng)
    # Uneven paint: mostly brightness, a little hue.
    lum = fractal_noise(_COARSE_SIZE, 3, 4, rng)
    coarse = np.stack([0.85 * lum + 0.3 * fractal_noise(_COARSE_SIZE, 3, 4, rng) for _ in range(3)], axis=-1)
    W, H = camera.width, camera.height
    uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
    rays = camera.rays_world(uv)
    points, face = ray_box_hits(camera.center_world, rays, room)
    coords = _plane_coords(points, face)
    n = _normals(face)
    light = np.full(points.shape[0], 0.45)
    for ox, oy in _LIGHTS:
        L = np.array([ox * room.half_x, oy * room.half_y, room.height - 0.05])
        to = L - points
        d2 = np.einsum("ni,ni->n", to, to)
        cos = np.clip(np.einsum("ni,ni->n", n, to) / np.sqrt(d2), 0.0, 1.0)
        light += 0.55 * cos * (4.0 / (d2 + 1.0))
    light /= 1.15
    out = np.empty((points.shape[0], 3), np.float32)
    fine_v = sample_periodic(fine, coords * _FINE_PER_M)
    coarse_v = sample_periodic(coarse, coords * _COARSE_PER_M)
    floor_s, wall_s, ceil_s = _surfaces(style)
    for mask, s in ((face == 0, floor_s), (face >= 2, wall_s), (face == 1, ceil_s)):
        if not mask.any():
            continue
        col = s.base_bgr + coarse_v[mask] * s.coarse_bgr + (s.grain * fine_v[mask])[:, None]
        if style == "textured" and s is floor_s:
            col = col + 25.0 * _planks(coords[mask])[:, None]
        out[mask] = col * light[mask, None].astype(np.float32)
    return np.clip(out, 0.0, 255.0).reshape(H, W, 3)
