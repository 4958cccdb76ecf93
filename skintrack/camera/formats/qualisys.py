"""Qualisys QTM calibration exported as XML text (``*.qca.txt``), as Pose2Sim's projects hold it.

Read as Pose2Sim's own converter reads it (``calib_qca_fun`` in Pose2Sim's calibration module), which
is the reference for these conventions:

* one ``<camera>`` under ``<cameras>`` per camera, named by its ``serial``; the cameras are returned in
  the natural order of their names (cam2 before cam10), as Pose2Sim orders them;
* image size: ``(right - left + 1, bottom - top + 1) / binning`` of ``<fov_video>``;
* ``<intrinsic>``: focal lengths and principal point are in sensor units of 1/64 pixel:
  ``f = focalLengthU|V / 64 / binning``, ``c = centerPointU|V / 64 / binning - fov_video left|top``, no skew;
* distortion, OpenCV order: ``[radialDistortion1, radialDistortion2, tangentalDistortion1,
  tangentalDistortion2] / 64 / binning`` (Pose2Sim divides these by 64 too; radialDistortion3 is unused);
* ``<transform>``: ``x, y, z`` is the camera centre in the world in millimetres, and ``r11 .. r33`` the
  rows of M; the OpenCV camera (x right, y down, z forward) is M's frame turned by pi about its x axis:
  ``R = diag(1, -1, -1) M``, ``T = -R centre``, so that x_cam = R X + T.

The world is the Qualisys lab frame (Z up), returned in metres.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from skintrack.camera.camera import Camera
from skintrack.camera.formats.common import check_unique_names, make_camera, rigid_from_rt
from skintrack.documents import parse_xml
from skintrack.errors import InputError, require_file

#: Qualisys sensor units per pixel.
SUBPIXELS = 64.0
#: Largest calibration file read (a real one is a few kB a camera).
MAX_BYTES = 16 * 1024 * 1024

_FLIP_YZ = np.diag([1.0, -1.0, -1.0])


def natural_key(name: str) -> list:
    """Sort key putting 'cam2' before 'cam10' (digits compared as numbers)."""
    return [(0, int(part)) if part.isdigit() else (1, part.lower()) for part in re.split(r"(\d+)", name)]


def _number(element: ET.Element, key: str, what: str, path: Path) -> float:
    value = element.get(key)
    if value is None:
        raise InputError(f"{what}: <{element.tag}> has no '{key}'", path)
    try:
        number = float(value)
    except ValueError:
        raise InputError(f"{what}: <{element.tag}> '{key}' is not a number: {value[:40]!r}", path) from None
    if not np.isfinite(number):
        raise InputError(f"{what}: <{element.tag}> '{key}' is not finite", path)
    return number


def _child(camera: ET.Element, tag: str, what: str, path: Path) -> ET.Element:
    found = camera.find(tag)
    if found is None:
        raise InputError(f"{what}: no <{tag}>", path)
    return found


def _camera(element: ET.Element, binning: float, path: Path) -> Camera:
    name = element.get("serial") or element.get("id")
    if not name:
        raise InputError("a <camera> has no 'serial'", path)
    what = f"camera {name[:40]}"
    fov = _child(element, "fov_video", what, path)
    left, top = _number(fov, "left", what, path), _number(fov, "top", what, path)
    right, bottom = _number(fov, "right", what, path), _number(fov, "bottom", what, path)
    width, height = (right - left + 1.0) / binning, (bottom - top + 1.0) / binning
    if not (1.0 <= width <= 65536.0 and 1.0 <= height <= 65536.0) or width != int(width) or height != int(height):
        raise InputError(f"{what}: <fov_video> gives an image size of {width:g} x {height:g}", path)
    intrinsic = _child(element, "intrinsic", what, path)
    scale = SUBPIXELS * binning

    def get(key: str) -> float:
        return _number(intrinsic, key, what, path)

    K = np.array([
        [get("focalLengthU") / scale, 0.0, get("centerPointU") / scale - left / binning],
        [0.0, get("focalLengthV") / scale, get("centerPointV") / scale - top / binning],
        [0.0, 0.0, 1.0],
    ])
    dist = np.array([get(k) for k in ("radialDistortion1", "radialDistortion2",
                                      "tangentalDistortion1", "tangentalDistortion2")]) / scale
    transform = _child(element, "transform", what, path)
    M = np.array([[_number(transform, f"r{i}{j}", what, path) for j in (1, 2, 3)] for i in (1, 2, 3)])
    centre = np.array([_number(transform, k, what, path) for k in "xyz"]) * 1e-3
    R = _FLIP_YZ @ M
    return make_camera(path, name, int(width), int(height), K, dist, rigid_from_rt(R, -R @ centre, what, path))


def read_qualisys_calibration(path: str | Path, binning: int = 1) -> tuple[Camera, ...]:
    """Read the cameras (metres, cam_from_world, natural order of their names) of a Qualisys .qca.txt.

    Args:
        path: the .qca.txt file.
        binning: the cameras' sensor binning factor during the recording (Pose2Sim's
            `binning_factor`; 1 for full-resolution video).

    Raises:
        InputError: not XML, no cameras, a missing or non-numeric field, a rotation that is not one.
    """
    path = require_file(path, "calibration file")
    if not isinstance(binning, int) or binning < 1:
        raise InputError(f"binning must be a positive integer, got {binning!r}", path)
    if path.stat().st_size > MAX_BYTES:
        raise InputError(f"larger than {MAX_BYTES // (1024 * 1024)} MiB: not a Qualisys calibration", path)
    root = parse_xml(path, "Qualisys calibration")
    if root.tag != "calibration":
        raise InputError(f"not a Qualisys calibration (root element <{root.tag[:40]}>, expected <calibration>)", path)
    cameras = [_camera(element, float(binning), path) for element in root.findall("cameras/camera")]
    if not cameras:
        raise InputError("no <cameras>/<camera> elements", path)
    check_unique_names(cameras, path)
    return tuple(sorted(cameras, key=lambda c: natural_key(c.name)))
