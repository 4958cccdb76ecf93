"""Calibration files: read and write any supported format, chosen by file name.

Formats (one module each under `skintrack.camera.formats`):
    * EasyMocap ``intri.yml`` + ``extri.yml`` (a directory holding them, or either file);
    * Anipose / Pose2Sim / FreeMoCap ``*.toml`` (units declared or detected, returned in metres);
    * skintrack ``*.json``;
    * Qualisys QTM ``*.qca.txt`` (Pose2Sim's projects; read only).
Every reader returns ``tuple[Camera, ...]`` in file order, extrinsics cam_from_world in metres.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from skintrack.camera.camera import Camera
from skintrack.camera.formats.easymocap import (
    read_easymocap_calibration,
    read_easymocap_names,
    write_easymocap_calibration,
)
from skintrack.camera.formats.qualisys import read_qualisys_calibration
from skintrack.camera.formats.skintrack_json import read_json_calibration, write_json_calibration
from skintrack.camera.formats.toml_calibration import read_toml_calibration, write_toml_calibration
from skintrack.errors import InputError

__all__ = [
    "read_calibration",
    "write_calibration",
    "read_easymocap_calibration",
    "read_easymocap_names",
    "write_easymocap_calibration",
    "read_toml_calibration",
    "write_toml_calibration",
    "read_json_calibration",
    "write_json_calibration",
    "read_qualisys_calibration",
    "is_qualisys",
]

#: File name ending of a Qualisys QTM calibration exported as XML text.
QUALISYS_SUFFIX = ".qca.txt"


def is_qualisys(path: str | Path) -> bool:
    """Whether `path` is named as a Qualisys calibration (``*.qca.txt``)."""
    return Path(path).name.lower().endswith(QUALISYS_SUFFIX)


def read_calibration(
    path: str | Path,
    image_sizes: Mapping[str, tuple[int, int]] | None = None,
    units: str | None = None,
) -> tuple[Camera, ...]:
    """Read cameras from `path`, choosing the format by name.

    Args:
        path: a directory with intri.yml/extri.yml, intri.yml or extri.yml, a .toml, .json or .qca.txt file.
        image_sizes: camera name -> (width, height) for EasyMocap files without H_/W_.
        units: "m" or "mm" to override a .toml file's declared or detected units.
    """
    path = Path(path)
    if path.is_dir():
        return read_easymocap_calibration(path / "intri.yml", path / "extri.yml", image_sizes)
    suffix = path.suffix.lower()
    if suffix in (".yml", ".yaml"):
        if path.stem == "extri":
            return read_easymocap_calibration(path.with_name("intri.yml"), path, image_sizes)
        return read_easymocap_calibration(path, path.with_name("extri.yml"), image_sizes)
    if suffix == ".toml":
        return read_toml_calibration(path, units=units)
    if suffix == ".json":
        return read_json_calibration(path)
    if is_qualisys(path):
        return read_qualisys_calibration(path)
    raise InputError(
        "unknown calibration format (expected a directory with intri.yml, .yml, .toml, .json or .qca.txt)", path
    )


def write_calibration(path: str | Path, cameras: Sequence[Camera]) -> Path:
    """Write `cameras` to `path` in the format its name implies (a directory: EasyMocap). Returns `path`."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return write_toml_calibration(path, cameras)
    if suffix == ".json":
        return write_json_calibration(path, cameras)
    if suffix in (".yml", ".yaml"):
        write_easymocap_calibration(path.parent, cameras)
        return path.parent
    if suffix == "":
        write_easymocap_calibration(path, cameras)
        return path
    raise InputError("unknown calibration format (expected a directory, .yml, .toml or .json)", path)
