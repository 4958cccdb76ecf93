"""Atomic file output: nothing already written is lost or half-written.

Every writer in skintrack writes to a temporary file in the destination directory and renames it
over the target only once the content is complete (`os.replace` is atomic on POSIX and Windows).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np


@contextlib.contextmanager
def atomic_path(target: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `target`; on success rename it to `target`, on error delete it.

    The temporary name keeps `target`'s suffix (or `suffix`) so that writers choosing a format by
    extension (OpenCV, PyAV, numpy) behave as for the target.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=suffix if suffix is not None else target.suffix, dir=target.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates the file private (0600); give it the permissions of a normal new file.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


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
