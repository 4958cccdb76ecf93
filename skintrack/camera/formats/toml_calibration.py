"""Anipose / Pose2Sim / FreeMoCap `calibration.toml`.

One table per camera (``[cam_0]``, ``[cam_1]``, ... any name) with
``name``, ``size = [width, height]``, ``matrix`` (3x3), ``distortions`` (4, 5 or 8 OpenCV coefficients),
``rotation`` (Rodrigues vector, cam_from_world) and ``translation``; Pose2Sim adds ``fisheye = false``.
A table with none of the camera keys (`CAMERA_KEYS`) is not a camera and is skipped: ``[metadata]``,
and Pose2Sim's ``[charuco]``, ``[checkerboard]`` and the like.

Units: Anipose and FreeMoCap usually calibrate in millimetres (their board square size), Pose2Sim in
metres. The units are taken, in this order, from the `units` argument, from ``[metadata] units``
("m" or "mm", a skintrack extension the other tools ignore), or detected from the magnitude of the
translations (median norm above `MM_DETECTION_THRESHOLD` means millimetres), saying so in a log line.
Cameras are always returned in metres.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import tomli_w

from skintrack.camera.camera import Camera
from skintrack.camera.formats.common import check_unique_names, make_camera, rigid_from_rt
from skintrack.documents import load_toml
from skintrack.errors import InputError, require_file
from skintrack.geometry import so3
from skintrack.io_utils import write_text_atomic

log = logging.getLogger(__name__)

#: Median camera translation norm (file units) above which undeclared units are taken as millimetres:
#: no studio camera is 50 m from the origin, and none is 50 mm from it.
MM_DETECTION_THRESHOLD = 50.0

_UNIT_SCALE = {"m": 1.0, "mm": 1e-3}

#: Keys of which a camera table has at least one (and a settings table such as [charuco] none).
CAMERA_KEYS = frozenset({"matrix", "distortions", "rotation", "translation"})


def _array(table: dict, key: str, shape: tuple[int, ...] | None, what: str, path: Path) -> np.ndarray:
    if key not in table:
        raise InputError(f"{what}: missing '{key}'", path)
    try:
        a = np.asarray(table[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what}: '{key}' is not numeric", path) from None
    if shape is not None and a.shape != shape:
        raise InputError(f"{what}: '{key}' must have shape {list(shape)}, got {list(a.shape)}", path)
    return a


def read_toml_calibration(path: str | Path, units: str | None = None) -> tuple[Camera, ...]:
    """Read cameras (in metres) from an Anipose / Pose2Sim / FreeMoCap calibration.toml.

    Args:
        path: the .toml file.
        units: "m" or "mm" to override the declared or detected units.

    Returns:
        Cameras in file order.
    """
    path = require_file(path, "calibration file")
    data = load_toml(path, "calibration file")
    tables = [(key, value) for key, value in data.items() if isinstance(value, dict) and CAMERA_KEYS & value.keys()]
    skipped = [key for key, value in data.items() if isinstance(value, dict) and not CAMERA_KEYS & value.keys()]
    if skipped:
        log.debug("%s: tables that are not cameras, skipped: %s", path, ", ".join(skipped))
    if not tables:
        raise InputError(f"no camera tables (a table with one of {', '.join(sorted(CAMERA_KEYS))})", path)
    raw = []
    for key, t in tables:
        what = f"[{key}]"
        if t.get("fisheye", False):
            raise InputError(f"{what}: fisheye cameras are not supported", path)
        size = _array(t, "size", (2,), what, path)
        K = _array(t, "matrix", (3, 3), what, path)
        dist = _array(t, "distortions", None, what, path).reshape(-1)
        rvec = _array(t, "rotation", None, what, path)
        if rvec.shape == (3, 3):
            R = rvec
        elif rvec.size == 3:
            R = so3.exp(rvec.reshape(3))
        else:
            raise InputError(f"{what}: 'rotation' must be a Rodrigues 3-vector", path)
        T = _array(t, "translation", (3,), what, path)
        raw.append((str(t.get("name", key)), size, K, dist, R, T, what))

    metadata = data.get("metadata", {})
    declared = units if units is not None else metadata.get("units") if isinstance(metadata, dict) else None
    if declared is not None:
        if declared not in _UNIT_SCALE:
            raise InputError(f"units must be 'm' or 'mm', got {declared!r}", path)
        scale = _UNIT_SCALE[declared]
    else:
        median = float(np.median([np.linalg.norm(r[5]) for r in raw]))
        mm = median > MM_DETECTION_THRESHOLD
        scale = 1e-3 if mm else 1.0
        log.info(
            "%s: no units declared; median translation norm %.4g, so assuming %s%s",
            path, median, "millimetres" if mm else "metres", " (converted to metres)" if mm else "",
        )
    cameras = [
        make_camera(path, name, size[0], size[1], K, dist, rigid_from_rt(R, T * scale, what, path))
        for name, size, K, dist, R, T, what in raw
    ]
    check_unique_names(cameras, path)
    return tuple(cameras)


def write_toml_calibration(path: str | Path, cameras: Sequence[Camera], units: str = "m") -> Path:
    """Write `cameras` as calibration.toml (atomically), translations in `units` ("m" or "mm").

    The units are declared in ``[metadata] units``; Pose2Sim's ``fisheye = false`` is included.
    """
    if units not in _UNIT_SCALE:
        raise InputError(f"units must be 'm' or 'mm', got {units!r}")
    path = Path(path)
    check_unique_names(cameras, path)
    scale = 1.0 / _UNIT_SCALE[units]
    data: dict = {}
    for i, c in enumerate(cameras):
        data[f"cam_{i}"] = {
            "name": c.name,
            "size": [int(c.width), int(c.height)],
            "matrix": c.K.tolist(),
            "distortions": (c.dist if c.dist.size else np.zeros(5)).tolist(),
            "rotation": so3.log(c.R).tolist(),
            "translation": (c.T * scale).tolist(),
            "fisheye": False,
        }
    data["metadata"] = {"units": units}
    write_text_atomic(path, tomli_w.dumps(data))
    return path
