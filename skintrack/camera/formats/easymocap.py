"""EasyMocap calibration: `intri.yml` and `extri.yml` (OpenCV FileStorage YAML).

intri.yml: ``names`` (list of camera names), ``K_<cam>`` (3x3), ``dist_<cam>`` (1x5 or 5x1, any of the
accepted OpenCV lengths), optionally ``H_<cam>`` / ``W_<cam>`` (image size; often absent).
extri.yml: ``names``, ``R_<cam>`` (3x1 Rodrigues vector), ``Rot_<cam>`` (3x3 matrix), ``T_<cam>`` (3x1),
x_cam = Rot X_world + T in metres. Either rotation may be missing; when both are present, ``Rot_`` is used
and a disagreement above 1e-6 is logged. The writer writes both, plus H_/W_, as EasyMocap tools do.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from skintrack.camera.camera import Camera
from skintrack.camera.formats.common import check_unique_names, make_camera, rigid_from_rt
from skintrack.errors import InputError, require_file
from skintrack.geometry import so3
from skintrack.io_utils import atomic_path

log = logging.getLogger(__name__)


def _open(path: Path) -> cv2.FileStorage:
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:
        # OpenCV's Python binding reports YAML parse errors as SystemError chained to a cv2.error.
        cause = e.__cause__ if isinstance(e, SystemError) and e.__cause__ is not None else e
        detail = " ".join(str(cause).split())
        raise InputError(f"unreadable OpenCV FileStorage file ({detail[-160:]})", path) from None
    if not fs.isOpened():
        raise InputError("unreadable OpenCV FileStorage file", path)
    return fs


def _names(fs: cv2.FileStorage, path: Path) -> list[str]:
    node = fs.getNode("names")
    if node.empty() or not node.isSeq():
        raise InputError("missing 'names' list", path)
    out = []
    for i in range(node.size()):
        item = node.at(i)
        if item.isString():
            out.append(item.string())
        elif item.isInt() or item.isReal():
            out.append(str(int(item.real())))
        else:
            raise InputError(f"entry {i} of 'names' is not a string", path)
    return out


def _matrix(fs: cv2.FileStorage, key: str, path: Path, required: bool = True) -> np.ndarray | None:
    node = fs.getNode(key)
    if node.empty():
        if required:
            raise InputError(f"missing '{key}'", path)
        return None
    m = node.mat()
    if m is None:
        raise InputError(f"'{key}' is not an OpenCV matrix", path)
    return np.asarray(m, dtype=np.float64)


def _int(fs: cv2.FileStorage, key: str) -> int | None:
    node = fs.getNode(key)
    if node.empty():
        return None
    if node.isInt() or node.isReal():
        return int(round(node.real()))
    m = node.mat()
    return None if m is None else int(round(float(np.asarray(m).reshape(-1)[0])))


def read_easymocap_names(intri_path: str | Path) -> list[str]:
    """Camera names listed in an EasyMocap intri.yml."""
    intri_path = require_file(intri_path, "intrinsics file")
    fs = _open(intri_path)
    try:
        return _names(fs, intri_path)
    finally:
        fs.release()


def read_easymocap_calibration(
    intri_path: str | Path,
    extri_path: str | Path | None = None,
    image_sizes: Mapping[str, tuple[int, int]] | None = None,
) -> tuple[Camera, ...]:
    """Read cameras from EasyMocap intri.yml / extri.yml.

    Args:
        intri_path: intri.yml.
        extri_path: extri.yml; default: extri.yml beside intri.yml.
        image_sizes: camera name -> (width, height), used where the file has no H_/W_ (typically taken
            from the take's videos). A camera with no size from either raises InputError.

    Returns:
        Cameras in the order of intri.yml's ``names``.
    """
    intri_path = require_file(intri_path, "intrinsics file")
    extri_path = require_file(intri_path.with_name("extri.yml") if extri_path is None else extri_path,
                              "extrinsics file")
    fi, fe = _open(intri_path), _open(extri_path)
    try:
        names = _names(fi, intri_path)
        extri_names = _names(fe, extri_path)
        missing = [n for n in names if n not in extri_names]
        if missing:
            raise InputError(f"cameras {', '.join(missing)} of {intri_path.name} are not in 'names'", extri_path)
        cameras = []
        for name in names:
            K = _matrix(fi, f"K_{name}", intri_path)
            dist = _matrix(fi, f"dist_{name}", intri_path, required=False)
            dist = np.zeros(5) if dist is None else dist.reshape(-1)
            W, H = _int(fi, f"W_{name}"), _int(fi, f"H_{name}")
            if W is None or H is None:
                if image_sizes is None or name not in image_sizes:
                    raise InputError(f"no image size for camera {name} (no H_/W_ and none given)", intri_path)
                W, H = image_sizes[name]
            Rot = _matrix(fe, f"Rot_{name}", extri_path, required=False)
            Rvec = _matrix(fe, f"R_{name}", extri_path, required=False)
            if Rvec is not None and Rvec.size == 9:  # some tools write R_ as a matrix
                Rot = Rvec.reshape(3, 3) if Rot is None else Rot
                Rvec = None
            if Rot is None and Rvec is None:
                raise InputError(f"missing 'Rot_{name}' and 'R_{name}'", extri_path)
            if Rvec is not None and Rvec.size != 3:
                raise InputError(f"'R_{name}' must be a 3-vector (Rodrigues) or 3x3", extri_path)
            if Rot is None:
                Rot = so3.exp(Rvec.reshape(3))
            elif Rot.size != 9:
                raise InputError(f"'Rot_{name}' must be 3x3", extri_path)
            elif Rvec is not None:
                gap = float(np.max(np.abs(so3.exp(Rvec.reshape(3)) - Rot.reshape(3, 3))))
                if gap > 1e-6:
                    log.warning("%s: R_%s and Rot_%s disagree by %.2e; using Rot_%s", extri_path, name, name, gap, name)
            T = _matrix(fe, f"T_{name}", extri_path)
            if T.size != 3:
                raise InputError(f"'T_{name}' must be a 3-vector", extri_path)
            if K.shape != (3, 3):
                raise InputError(f"'K_{name}' must be 3x3", intri_path)
            M = rigid_from_rt(Rot, T, f"camera {name}", extri_path)
            cameras.append(make_camera(intri_path, name, W, H, K, dist, M))
    finally:
        fi.release()
        fe.release()
    check_unique_names(cameras, intri_path)
    return tuple(cameras)


def _write_names(fs: cv2.FileStorage, names: Sequence[str]) -> None:
    fs.startWriteStruct("names", cv2.FileNode_SEQ)
    for n in names:
        fs.write("", n)
    fs.endWriteStruct()


def write_easymocap_calibration(directory: str | Path, cameras: Sequence[Camera]) -> tuple[Path, Path]:
    """Write `directory`/intri.yml and extri.yml for `cameras` (atomically). Returns the two paths.

    Writes K_, dist_ (1 x n), H_, W_ in intri.yml and R_ (Rodrigues), Rot_, T_ in extri.yml.
    """
    directory = Path(directory)
    check_unique_names(cameras, directory)
    names = [c.name for c in cameras]
    intri, extri = directory / "intri.yml", directory / "extri.yml"
    with atomic_path(intri) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        _write_names(fs, names)
        for c in cameras:
            fs.write(f"K_{c.name}", np.ascontiguousarray(c.K))
            fs.write(f"dist_{c.name}", np.asarray(c.dist if c.dist.size else np.zeros(5)).reshape(1, -1).copy())
            fs.write(f"H_{c.name}", int(c.height))
            fs.write(f"W_{c.name}", int(c.width))
        fs.release()
    with atomic_path(extri) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        _write_names(fs, names)
        for c in cameras:
            fs.write(f"R_{c.name}", so3.log(c.R).reshape(3, 1).copy())
            fs.write(f"Rot_{c.name}", np.ascontiguousarray(c.R))
            fs.write(f"T_{c.name}", c.T.reshape(3, 1).copy())
        fs.release()
    return intri, extri
