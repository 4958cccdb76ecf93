"""Where a take's files are: skintrack's `take.json` manifest, or the EasyMocap folder layout.

EasyMocap layout (no take.json): ``intri.yml`` + ``extri.yml``; for each calibrated camera either
``videos/<cam>.mp4`` (or .avi/.mov/.mkv/.webm) or ``images/<cam>/<frame>.jpg|png``; optional
``mask/<cam>/<frame>.png`` (or ``masks/``); optional ``init.json``.

take.json (all paths relative to the take folder; see docs/take_format.md):

    {"format": "skintrack-take", "version": 1,
     "calibration": "calibration.toml",            # default: intri.yml/extri.yml in the take folder
     "fps": 30.0,                                   # optional; required for image sequences
     "init": "init.json",                           # optional; default: init.json if present
     "cameras": {"01": {"video": "videos/01.mp4", "frame_offset": 0, "masks": "mask/01"},
                 "02": {"images": "images/02", "frame_offset": 2}}}

Pose2Sim project folder (no take.json, no intri.yml): ``calibration/*.toml`` (Pose2Sim's) or
``calibration/*.qca.txt`` (Qualisys) and ``videos/<cam>.mp4``; a camera's video is the one named after it,
else (when no video has a camera's name and the counts agree) the videos in natural name order are the
cameras in theirs, as Pose2Sim pairs them.

``frame_offset`` (int >= 0) is the index, in that camera's own file, of the take's frame 0 (for
synchronisation). Without "cameras", each calibrated camera's files are found as in the EasyMocap layout.
Every camera of the calibration must have files and every camera with files a calibration.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from skintrack.camera.calibration import is_qualisys, read_calibration, read_easymocap_names
from skintrack.camera.formats.qualisys import natural_key
from skintrack.documents import load_json
from skintrack.errors import InputError, require_dir
from skintrack.take.video import VIDEO_EXTENSIONS

MANIFEST = "take.json"
FORMAT = "skintrack-take"
VERSION = 1
MASK_FOLDERS = ("mask", "masks")
#: A Pose2Sim project's calibration folder.
POSE2SIM_CALIBRATION = "calibration"

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CameraFiles:
    """One camera's frames: a video or an image folder, optional masks, and its synchronisation offset."""

    name: str
    video: Path | None
    images: Path | None
    masks: Path | None
    frame_offset: int = 0


@dataclass(frozen=True)
class TakeLayout:
    """A take's files.

    Attributes:
        root: the take folder.
        calibration: the calibration (a folder with intri.yml/extri.yml, or a .yml/.toml/.json file).
        cameras: per-camera files, in the calibration's camera order.
        fps: frame rate from take.json, or None (then the videos' own rate is used).
        init: init.json path, or None when the take has none.
        manifest: the take.json read, or None for the EasyMocap layout.
    """

    root: Path
    calibration: Path
    cameras: tuple[CameraFiles, ...]
    fps: float | None
    init: Path | None
    manifest: Path | None


def calibration_names(calibration: Path) -> list[str]:
    """Camera names of a calibration, in order (EasyMocap: without needing image sizes)."""
    if calibration.is_dir():
        return read_easymocap_names(calibration / "intri.yml")
    if calibration.suffix.lower() in (".yml", ".yaml"):
        return read_easymocap_names(calibration.with_name("intri.yml"))
    return [c.name for c in read_calibration(calibration)]


def _find_files(root: Path, name: str, where: Path) -> CameraFiles:
    videos = [root / "videos" / f"{name}{ext}" for ext in VIDEO_EXTENSIONS]
    found = [v for v in videos if v.is_file()]
    images = root / "images" / name
    masks = next((root / m / name for m in MASK_FOLDERS if (root / m / name).is_dir()), None)
    if found:
        return CameraFiles(name, found[0], None, masks)
    if images.is_dir():
        return CameraFiles(name, None, images, masks)
    raise InputError(f"camera {name} of the calibration has no video (videos/{name}.mp4) or images (images/{name}/)",
                     where)


def pose2sim_calibration(root: Path) -> Path | None:
    """The calibration file of a Pose2Sim project folder `root`, or None when it has no calibration folder.

    A ``.toml`` (what Pose2Sim's calibration step writes) is preferred to a Qualisys ``.qca.txt``; two
    candidates of the same kind are refused as ambiguous.
    """
    folder = root / POSE2SIM_CALIBRATION
    if not folder.is_dir():
        return None
    files = sorted(p for p in folder.iterdir() if p.is_file())
    for kind, found in (("toml", [p for p in files if p.suffix.lower() == ".toml"]),
                        ("qca.txt", [p for p in files if is_qualisys(p)])):
        if len(found) > 1:
            raise InputError(f"{len(found)} .{kind} calibrations ({', '.join(p.name for p in found)}): "
                             "keep one, or name it in a take.json", folder)
        if found:
            return found[0]
    raise InputError("no calibration in it (a Pose2Sim .toml or a Qualisys .qca.txt)", folder)


def _pose2sim_cameras(root: Path, names: list[str], calib: Path) -> tuple[CameraFiles, ...]:
    """Each calibrated camera's video in a Pose2Sim project: by name, else by natural order."""
    folder = root / "videos"
    videos = sorted((v for v in folder.iterdir() if v.is_file() and v.suffix.lower() in VIDEO_EXTENSIONS),
                    key=lambda v: natural_key(v.name)) if folder.is_dir() else []
    by_name = {v.stem: v for v in videos}
    if any(n in by_name for n in names):
        _unexpected_files(root, names, calib)
        return tuple(_find_files(root, n, calib) for n in names)
    if len(videos) != len(names):
        raise InputError(f"{len(videos)} videos in videos/ for {len(names)} calibrated cameras "
                         f"({', '.join(names)}), and none is named after a camera", root)
    ordered = sorted(names, key=natural_key)
    log.warning("%s: no video is named after a camera; paired in natural order as Pose2Sim does: %s", root,
                ", ".join(f"{n} = {v.name}" for n, v in zip(ordered, videos)))
    paired = dict(zip(ordered, videos))
    return tuple(CameraFiles(n, paired[n], None, None) for n in names)


def _unexpected_files(root: Path, names: list[str], where: Path) -> None:
    videos = root / "videos"
    if videos.is_dir():
        for v in sorted(videos.iterdir()):
            if v.suffix.lower() in VIDEO_EXTENSIONS and v.stem not in names:
                raise InputError(f"video has no camera in the calibration {where.name} ({', '.join(names)})", v)
    images = root / "images"
    if images.is_dir():
        for d in sorted(images.iterdir()):
            if d.is_dir() and d.name not in names:
                raise InputError(f"image folder has no camera in the calibration {where.name} ({', '.join(names)})", d)


#: Longest path and path component a take.json may name (Linux's PATH_MAX and NAME_MAX).
MAX_PATH, MAX_NAME = 4096, 255


def _optional_init(init: Path) -> Path | None:
    """The take's init.json if it has one; one that exists but is not a regular file (a link to a device,
    a folder) is refused rather than silently ignored."""
    if not init.exists() and not init.is_symlink():
        return None
    if not init.is_file():
        raise InputError("init.json is not a regular file", init)
    return init


def _rel(root: Path, value, key: str, manifest: Path) -> Path:
    if not isinstance(value, str) or not value:
        raise InputError(f"'{key}' must be a relative path string", manifest)
    if "\0" in value or len(value) > MAX_PATH or any(len(part) > MAX_NAME for part in value.split("/")):
        raise InputError(f"'{key}' is not a usable path (too long, or a NUL character)", manifest)
    return root / value


def read_layout(root: str | Path) -> TakeLayout:
    """The files of the take in folder `root` (take.json if present, else the EasyMocap layout)."""
    root = require_dir(root, "take folder")
    manifest = root / MANIFEST
    if not manifest.is_file() and not (root / "intri.yml").is_file():
        calib = pose2sim_calibration(root)
        if calib is None:
            raise InputError(f"no {MANIFEST}, no intri.yml and no calibration/ folder: not a take folder", root)
        cameras = _pose2sim_cameras(root, calibration_names(calib), calib)
        init = root / "init.json"
        return TakeLayout(root, calib, cameras, None, _optional_init(init), None)
    if not manifest.is_file():
        calib = root
        names = calibration_names(calib)
        cameras = tuple(_find_files(root, n, root / "intri.yml") for n in names)
        _unexpected_files(root, names, root / "intri.yml")
        init = root / "init.json"
        return TakeLayout(root, calib, cameras, None, _optional_init(init), None)
    data = load_json(manifest, "take manifest")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"not a take manifest (expected \"format\": \"{FORMAT}\")", manifest)
    if data.get("version") != VERSION:
        raise InputError(f"unsupported version {data.get('version')!r} (expected {VERSION})", manifest)
    calib = _rel(root, data["calibration"], "calibration", manifest) if "calibration" in data else root
    if not calib.exists():
        raise InputError(f"calibration {data.get('calibration', 'intri.yml')} does not exist", manifest)
    fps = data.get("fps")
    if fps is not None and (not isinstance(fps, (int, float)) or isinstance(fps, bool) or not fps > 0):
        raise InputError(f"'fps' must be a positive number, got {fps!r}", manifest)
    names = calibration_names(calib)
    entries = data.get("cameras")
    if entries is None:
        cameras = tuple(_find_files(root, n, manifest) for n in names)
    else:
        if not isinstance(entries, dict):
            raise InputError("'cameras' must be an object mapping camera names to their files", manifest)
        extra = [n for n in entries if n not in names]
        if extra:
            raise InputError(f"cameras {', '.join(extra)} are not in the calibration ({', '.join(names)})", manifest)
        missing = [n for n in names if n not in entries]
        if missing:
            raise InputError(f"calibrated cameras {', '.join(missing)} have no files in 'cameras'", manifest)
        cams = []
        for n in names:
            e = entries[n]
            if not isinstance(e, dict) or ("video" in e) == ("images" in e):
                raise InputError(f"camera {n}: give exactly one of 'video' or 'images'", manifest)
            offset = e.get("frame_offset", 0)
            if not isinstance(offset, int) or isinstance(offset, bool) or offset < 0:
                raise InputError(f"camera {n}: 'frame_offset' must be an integer >= 0, got {offset!r}", manifest)
            cams.append(
                CameraFiles(
                    n,
                    _rel(root, e["video"], f"cameras.{n}.video", manifest) if "video" in e else None,
                    _rel(root, e["images"], f"cameras.{n}.images", manifest) if "images" in e else None,
                    _rel(root, e["masks"], f"cameras.{n}.masks", manifest) if "masks" in e else None,
                    offset,
                )
            )
        cameras = tuple(cams)
    if "init" in data:
        init = _rel(root, data["init"], "init", manifest)
        if not init.is_file():
            raise InputError(f"init file {data['init']} does not exist or is not a regular file", manifest)
    else:
        init = _optional_init(root / "init.json")
    return TakeLayout(root, calib, cameras, None if fps is None else float(fps), init, manifest)
