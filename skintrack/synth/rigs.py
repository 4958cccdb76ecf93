"""Virtual camera rigs for synthetic takes, and the room they stand in.

World frame as in the sample takes: +Z up, floor at z = 0, origin at the room centre, metres.

* ``paper``: the rig of Ballan & Cortelazzo (2008): 4 cameras, 1034 x 778 pixels (4.65 um), three
  4.5 mm lenses (f = 968 px) and one 3.5 mm lens (f = 753 px), at the corners of a room of about
  24 m^2, 2.3-2.4 m high, looking at the room centre 1 m above the floor.
* ``ring:N``: N cameras on a circle around the centre at the same height, all looking at the centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from skintrack.camera.camera import Camera
from skintrack.errors import InputError

#: Image size of the paper's cameras (pixels).
PAPER_SIZE = (1034, 778)
#: Focal lengths in pixels: 4.5 mm and 3.5 mm lenses on 4.65 um pixels.
FOCAL_45MM = 968.0
FOCAL_35MM = 753.0
#: The point all cameras look at: room centre, 1 m above the floor (world frame, metres).
LOOK_AT_WORLD = np.array([0.0, 0.0, 1.0])
#: Camera centres of the paper rig (world, metres): the corners of the room.
PAPER_CENTERS = np.array([[2.85, 1.9, 2.3], [-2.85, 1.9, 2.4], [-2.85, -1.9, 2.3], [2.85, -1.9, 2.4]])
#: Principal point offsets from the image centre (pixels), as real lenses have.
PAPER_PP_OFFSETS = np.array([[-4.0, 3.5], [-1.0, 1.5], [2.0, -0.5], [5.0, -2.5]])
#: Ring rig: radius and height of the camera circle (metres).
RING_RADIUS = 3.0
RING_HEIGHT = 2.3


@dataclass(frozen=True)
class Room:
    """An axis-aligned box room centred on the world origin.

    Attributes:
        half_x, half_y: half extents of the floor along world X and Y (metres).
        height: ceiling height (metres); the floor is z = 0.
    """

    half_x: float = 3.0
    half_y: float = 2.05
    height: float = 2.8

    @property
    def area(self) -> float:
        return 4.0 * self.half_x * self.half_y


def look_at(center_world: np.ndarray, target_world: np.ndarray, up_world: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """cam_from_world (4, 4) float64 of a camera at `center_world` (3,) looking at `target_world` (3,).

    The image's +Y (down) is the world's -`up_world` projected on the image plane; the camera must
    not look along `up_world`.
    """
    c = np.asarray(center_world, dtype=np.float64)
    z = np.asarray(target_world, dtype=np.float64) - c
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_world, dtype=np.float64))
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to up")
    x = x / nx
    y = np.cross(z, x)
    M = np.eye(4)
    M[:3, :3] = np.stack([x, y, z])
    M[:3, 3] = -M[:3, :3] @ c
    return M


def _intrinsics(focal: float, width: int, height: int, pp_offset=(0.0, 0.0)) -> np.ndarray:
    return np.array(
        [
            [focal, 0.0, (width - 1) / 2.0 + pp_offset[0]],
            [0.0, focal, (height - 1) / 2.0 + pp_offset[1]],
            [0.0, 0.0, 1.0],
        ]
    )


def paper_rig(scale: float = 1.0) -> tuple[Camera, ...]:
    """The paper's 4 cameras (names "01".."04"); `scale` resizes the images (e.g. 0.25 for tests)."""
    w, h = PAPER_SIZE
    focals = (FOCAL_45MM, FOCAL_45MM, FOCAL_45MM, FOCAL_35MM)
    cams = tuple(
        Camera(f"{i + 1:02d}", w, h, _intrinsics(f, w, h, PAPER_PP_OFFSETS[i]), np.zeros(5), look_at(c, LOOK_AT_WORLD))
        for i, (f, c) in enumerate(zip(focals, PAPER_CENTERS))
    )
    return tuple(c.scaled(scale) for c in cams) if scale != 1.0 else cams


def ring_rig(n: int, radius: float = RING_RADIUS, height: float = RING_HEIGHT, scale: float = 1.0) -> tuple[Camera, ...]:
    """`n` cameras evenly on a circle of `radius` at `height` (metres), 1034 x 778, f = 968 px."""
    if n < 1:
        raise InputError(f"a ring rig needs at least one camera, got {n}")
    w, h = PAPER_SIZE
    out = []
    for i in range(n):
        a = np.pi / 4.0 + 2.0 * np.pi * i / n
        c = np.array([radius * np.cos(a), radius * np.sin(a), height])
        cam = Camera(f"{i + 1:02d}", w, h, _intrinsics(FOCAL_45MM, w, h), np.zeros(5), look_at(c, LOOK_AT_WORLD))
        out.append(cam.scaled(scale) if scale != 1.0 else cam)
    return tuple(out)


def parse_rig(spec: str, scale: float = 1.0) -> tuple[Camera, ...]:
    """Cameras for a rig name: ``paper`` or ``ring:N``."""
    s = spec.strip().lower()
    if s == "paper":
        return paper_rig(scale)
    if s.startswith("ring:"):
        try:
            n = int(s[5:])
        except ValueError:
            raise InputError(f"bad rig '{spec}': expected ring:N with an integer N") from None
        return ring_rig(n, scale=scale)
    raise InputError(f"unknown rig '{spec}': expected 'paper' or 'ring:N'")


def room_for(cameras: tuple[Camera, ...], margin: float = 0.15) -> Room:
    """The default room, enlarged where needed so that every camera is inside it by `margin` metres."""
    base = Room()
    c = np.array([cam.center_world for cam in cameras]).reshape(-1, 3)
    return Room(
        half_x=max(base.half_x, float(np.abs(c[:, 0]).max()) + margin),
        half_y=max(base.half_y, float(np.abs(c[:, 1]).max()) + margin),
        height=max(base.height, float(c[:, 2].max()) + margin),
    )
