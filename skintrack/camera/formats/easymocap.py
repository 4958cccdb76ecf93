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


#: Largest matrix a file may declare (rows x cols); calibration matrices are 3x3 at most.
MAX_MATRIX_ELEMENTS = 4096


def _opencv_loader():
    """A YAML loader that builds OpenCV's ``!!opencv-matrix`` mappings as plain dicts."""
    from skintrack.documents import yaml_loader

    class Loader(yaml_loader()):
        pass

    def matrix(loader, node):
        import yaml

        if not isinstance(node, yaml.MappingNode):
            raise ValueError("an !!opencv-matrix must be a mapping (rows, cols, dt, data)")
        return dict(loader.construct_mapping(node, deep=True))

    Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", matrix)
    return Loader


def _open(path: Path) -> dict:
    """The top-level mapping of an OpenCV FileStorage YAML file, read by skintrack's own YAML reader
    (OpenCV's parser can be made to corrupt memory by a malformed matrix: the file is never given to it)."""
    from skintrack.documents import load_yaml, read_text

    text = read_text(path, "OpenCV FileStorage file")
    lines = text.split("\n", 1)
    if lines[0].strip().startswith("%YAML"):  # "%YAML:1.0", OpenCV's own directive, is not YAML 1.1
        text = "\n" + (lines[1] if len(lines) > 1 else "")
    data = load_yaml(path, "OpenCV FileStorage file", text=text, loader=_opencv_loader())
    if not isinstance(data, dict):
        raise InputError("unreadable OpenCV FileStorage file (not a mapping of keys)", path)
    return data


def _names(fs: dict, path: Path) -> list[str]:
    node = fs.get("names")
    if not isinstance(node, list):
        raise InputError("missing 'names' list", path)
    out = []
    for i, item in enumerate(node):
        if isinstance(item, str):
            out.append(item)
        elif isinstance(item, int) and not isinstance(item, bool):
            out.append(str(item))
        elif isinstance(item, float) and np.isfinite(item) and item == int(item):
            out.append(str(int(item)))
        else:
            raise InputError(f"entry {i} of 'names' is not a string", path)
    return out


def _matrix(fs: dict, key: str, path: Path, required: bool = True) -> np.ndarray | None:
    node = fs.get(key)
    if node is None:
        if required:
            raise InputError(f"missing '{key}'", path)
        return None
    if not isinstance(node, dict) or not {"rows", "cols", "data"} <= node.keys():
        raise InputError(f"'{key}' is not an OpenCV matrix (rows, cols, dt, data)", path)
    rows, cols, data = node["rows"], node["cols"], node["data"]
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in (rows, cols)) or rows < 1 or cols < 1:
        raise InputError(f"'{key}': rows and cols must be positive integers", path)
    if rows * cols > MAX_MATRIX_ELEMENTS:
        raise InputError(f"'{key}': {rows}x{cols} is larger than a calibration matrix can be", path)
    if not isinstance(data, list) or len(data) != rows * cols:
        raise InputError(f"'{key}': data must list rows x cols = {rows * cols} numbers", path)
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in data):
        raise InputError(f"'{key}': data must be numbers", path)
    return np.asarray(data, dtype=np.float64).reshape(rows, cols)


def _int(fs: dict, key: str, path: Path) -> int | None:
    node = fs.get(key)
    if node is None:
        return None
    if isinstance(node, dict):
        node = _matrix(fs, key, path).reshape(-1)[0]
    if isinstance(node, bool) or not isinstance(node, (int, float, np.floating)):
        raise InputError(f"'{key}' must be an integer", path)
    if not abs(node) <= 2**31:  # NaN and inf fail too; an int is compared exactly, however large
        raise InputError(f"'{key}' is out of range", path)
    return int(round(float(node)))


def read_easymocap_names(intri_path: str | Path) -> list[str]:
    """Camera names listed in an EasyMocap intri.yml."""
    intri_path = require_file(intri_path, "intrinsics file")
    return _names(_open(intri_path), intri_path)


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
        W, H = _int(fi, f"W_{name}", intri_path), _int(fi, f"H_{name}", intri_path)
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
