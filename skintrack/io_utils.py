"""Atomic file output: nothing already written is lost or half-written.

Every writer in skintrack writes to a temporary file in the destination directory and renames it
over the target only once the content is complete (`os.replace` is atomic on POSIX and Windows).
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np


def public_permissions(path: Path, directory: bool = False) -> None:
    """Give a file made by mkstemp (0600) or a folder made by mkdtemp (0700) the permissions of a
    normal new one (0666 or 0777 less the umask)."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, (0o777 if directory else 0o666) & ~umask)


def temp_prefix(target: Path) -> str:
    """The name prefix of this process's temporary files for `target`: ``.<name>.tmp<pid>.``."""
    return f".{target.name}.tmp{os.getpid()}."


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # another user's process
    return True


def remove_stale_temps(target: str | Path) -> list[Path]:
    """Delete the temporary files (and folders) left beside `target` by writers that were killed: those
    named by `temp_prefix` whose process no longer runs. Returns what was removed."""
    target = Path(target)
    removed = []
    try:
        entries = list(target.parent.glob(f".{glob.escape(target.name)}.tmp*"))
    except OSError:
        return removed
    for entry in entries:
        pid = entry.name[len(target.name) + 5:].split(".", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid() or _alive(int(pid)):
            continue
        with contextlib.suppress(OSError):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            removed.append(entry)
    return removed


@contextlib.contextmanager
def atomic_path(target: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `target`; on success rename it to `target`, on error delete it.

    The temporary name keeps `target`'s suffix (or `suffix`) so that writers choosing a format by
    extension (OpenCV, PyAV, numpy) behave as for the target. It carries the process id
    (`temp_prefix`), so that what a killed writer left is removed by the next writer of `target`.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(target)
    fd, tmp = tempfile.mkstemp(
        prefix=temp_prefix(target), suffix=suffix if suffix is not None else target.suffix, dir=target.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        public_permissions(tmp_path)
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def prepare_output_dir(path: str | Path, what: str = "output folder") -> Path:
    """Create the folder `path` (and its parents) if needed and check that files can be written in it,
    before any work is done; InputError (one line naming it) where it exists as a file, cannot be
    created, or is not writable (permissions, a read-only file system)."""
    from skintrack.errors import InputError

    p = Path(path)
    try:
        if p.exists() and not p.is_dir():
            raise InputError(f"{what} exists and is not a folder", p)
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=temp_prefix(p / "write-check"), dir=p)
        os.close(fd)
        os.unlink(probe)
    except InputError:
        raise
    except OSError as e:
        raise InputError(f"{what} cannot be created or written in ({e.strerror or e})", p) from None
    return p


def prepare_output_file(path: str | Path, what: str = "output file") -> Path:
    """`prepare_output_dir` for the folder of the file `path`; InputError where `path` is a folder."""
    from skintrack.errors import InputError

    p = Path(path)
    if p.is_dir():
        raise InputError(f"{what} is a folder", p)
    prepare_output_dir(p.parent if str(p.parent) else Path("."), f"folder of the {what}")
    return p


def write_text_atomic(target: str | Path, text: str) -> None:
    """Write `text` (UTF-8) to `target` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(target: str | Path, obj: Any) -> None:
    """Write `obj` as indented JSON to `target` atomically (numpy scalars and arrays converted)."""

    def default(o: Any) -> Any:
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        raise TypeError(f"cannot serialise {type(o).__name__}")

    write_text_atomic(target, json.dumps(obj, indent=2, default=default) + "\n")


def save_npz_atomic(target: str | Path, **arrays: Any) -> None:
    """Save arrays to an uncompressed .npz at `target` atomically (no pickles)."""
    with atomic_path(target, suffix=".npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)


def save_npz_streamed(target: str | Path, arrays: dict[str, Any],
                      streamed: dict[str, tuple[tuple[int, ...], Any, Iterable[np.ndarray]]]) -> None:
    """Save `arrays` and the `streamed` ones to an uncompressed .npz at `target` atomically (no pickles).

    A streamed array is {name: (shape, dtype, chunks)}: it is written from `chunks` (consecutive slices
    along its first axis) as they come, never whole in memory (a take's posed vertices, F x V x 3).
    """
    import zipfile

    with atomic_path(target, suffix=".npz") as tmp, zipfile.ZipFile(tmp, "w", allowZip64=True) as zout:
        for name, value in arrays.items():
            with zout.open(f"{name}.npy", "w", force_zip64=True) as dst:
                np.lib.format.write_array(dst, np.asanyarray(value), allow_pickle=False)
        for name, (shape, dtype, chunks) in streamed.items():
            dtype = np.dtype(dtype)
            with zout.open(f"{name}.npy", "w", force_zip64=True) as dst:
                header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": tuple(shape)}
                np.lib.format.write_array_header_2_0(dst, header)
                rows = 0
                for chunk in chunks:
                    chunk = np.ascontiguousarray(chunk, dtype=dtype)
                    if chunk.shape[1:] != tuple(shape[1:]):
                        raise ValueError(f"chunk of shape {chunk.shape} for an array of shape {shape}")
                    dst.write(chunk.tobytes())
                    rows += chunk.shape[0]
                if rows != shape[0]:
                    raise ValueError(f"{rows} rows written for an array of {shape[0]}")


def dataclass_from_dict(cls, data: Any):
    """An instance of the dataclass `cls` from `data` (as `dataclasses.asdict` wrote it, e.g. in a
    run's config.json): nested dataclass fields are built likewise, lists become tuples where the
    field is a tuple, keys the class does not have are ignored and missing ones keep their defaults.

    Raises:
        InputError: `data` is not a mapping, or a value is refused by the class's own checks.
    """
    import dataclasses
    import typing

    from skintrack.errors import InputError

    if not isinstance(data, dict):
        raise InputError(f"expected an object for {cls.__name__}, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value, hint = data[f.name], hints.get(f.name)
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            value = dataclass_from_dict(hint, value)
        elif typing.get_origin(hint) is tuple and isinstance(value, list):
            value = tuple(value)
        values[f.name] = value
    try:
        return cls(**values)
    except (TypeError, ValueError) as e:
        raise InputError(f"bad {cls.__name__} ({' '.join(str(e).split())[:200]})") from None
