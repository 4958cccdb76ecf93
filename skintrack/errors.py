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
        self.problem = shorten(" ".join(_excerpt(word) for word in str(message).split()), MAX_PROBLEM)
        where = None if self.path is None else shorten(str(self.path), MAX_PROBLEM)
        super().__init__(f"{where}: {self.problem}" if where is not None else self.problem)


#: Longest problem an InputError states (a list of what is missing may be long, a file's content is
#: not), and longest single word (a quoted value) in it: a message quotes at most an excerpt of a bad
#: value, however long the value in the file.
MAX_PROBLEM = 1000
MAX_WORD = 100


def shorten(text: str, limit: int) -> str:
    """`text` cut in the middle to at most `limit` characters (its start and end kept)."""
    if len(text) <= limit:
        return text
    head = (limit - 5) * 3 // 4
    return f"{text[:head]} ... {text[len(text) - (limit - 5 - head):]}"


def _excerpt(word: str) -> str:
    return word if len(word) <= MAX_WORD else f"{word[:60]}...{word[-20:]} ({len(word)} characters)"


def require_file(path: str | Path, what: str = "file") -> Path:
    """Return `path` as a Path if it is an existing regular file, else raise InputError."""
    p = Path(path)
    if not _exists(p, what):
        raise InputError(f"{what} does not exist", p)
    if not p.is_file():
        raise InputError(f"{what} is not a file", p)
    return p


def require_dir(path: str | Path, what: str = "directory") -> Path:
    """Return `path` as a Path if it is an existing directory, else raise InputError."""
    p = Path(path)
    if not _exists(p, what):
        raise InputError(f"{what} does not exist", p)
    if not p.is_dir():
        raise InputError(f"{what} is not a directory", p)
    return p


def _exists(p: Path, what: str) -> bool:
    """Whether `p` exists; a path the system cannot even look up (a name too long) is an InputError."""
    try:
        return p.exists()
    except OSError as e:
        raise InputError(f"{what} cannot be looked up ({e.strerror or e})", p) from None
