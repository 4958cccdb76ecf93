"""The one exception type for bad user input.

Every problem with a file, an argument or a configuration that a user can fix raises `InputError`
with a one-line message naming the file (when there is one) and the problem. The CLI prints it as
``skintrack: error: <message>`` and exits with code 2, without a traceback. Programming errors are
left as ordinary exceptions.
"""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad user input: a file, argument or configuration the user can fix.

    Args:
        message: what is wrong, one line, no trailing full stop needed.
        path: the file concerned, if any; it is prefixed to the message.
    """

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = None if path is None else Path(path)
        self.problem = " ".join(str(message).split())
        super().__init__(f"{self.path}: {self.problem}" if self.path is not None else self.problem)


def require_file(path: str | Path, what: str = "file") -> Path:
    """Return `path` as a Path if it is an existing regular file, else raise InputError."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{what} does not exist", p)
    if not p.is_file():
        raise InputError(f"{what} is not a file", p)
    return p


def require_dir(path: str | Path, what: str = "directory") -> Path:
    """Return `path` as a Path if it is an existing directory, else raise InputError."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{what} does not exist", p)
    if not p.is_dir():
        raise InputError(f"{what} is not a directory", p)
    return p
