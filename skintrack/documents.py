"""Reading the text documents users give (JSON, TOML, YAML, XML) with limits, so that a hostile file
ends in one `InputError` line naming the file, never a traceback, a hang or a memory blow-up.

- The file must be a regular file (not a device or a FIFO: an init.json linked to /dev/urandom is
  refused) of at most `MAX_DOCUMENT_BYTES`, in strict UTF-8.
- Parse errors name the line (and column where the parser gives one).
- Nesting is bounded: past the interpreter's recursion limit the parser's RecursionError becomes
  an InputError, and the parsed value may be at most `MAX_DEPTH` containers deep (the readers walk
  it recursively).
- YAML: aliases are followed when counting the document's nodes, which may be at most
  `MAX_YAML_NODES` (an alias bomb of 9 levels expands to 387 million); a node that contains itself
  is refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from skintrack.errors import InputError, require_file

#: Largest document read (a calibration of hundreds of cameras is well under 1 MB).
MAX_DOCUMENT_BYTES = 16 * 1024 * 1024
#: Deepest nesting of lists and mappings accepted in a parsed document.
MAX_DEPTH = 32
#: Most nodes a YAML document may expand to, aliases followed.
MAX_YAML_NODES = 200_000


def read_bytes(path: str | Path, what: str = "file", limit: int = MAX_DOCUMENT_BYTES) -> bytes:
    """The bytes of a regular file of at most `limit` bytes."""
    p = require_file(path, what)
    size = p.stat().st_size
    if size > limit:
        raise InputError(f"{what} is {size / 1e6:.1f} MB, more than the {limit / 1e6:.0f} MB accepted", p)
    try:
        with open(p, "rb") as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise InputError(f"cannot read {what}: {e.strerror or e}", p) from None
    if len(data) > limit:
        raise InputError(f"{what} is larger than the {limit / 1e6:.0f} MB accepted", p)
    return data


def read_text(path: str | Path, what: str = "file", limit: int = MAX_DOCUMENT_BYTES) -> str:
    """The UTF-8 text of a regular file of at most `limit` bytes."""
    data = read_bytes(path, what, limit)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise InputError(f"{what} is not UTF-8 text (byte {e.start}, line {line})", path) from None


def check_depth(value: Any, path: str | Path, limit: int = MAX_DEPTH) -> Any:
    """`value` if its lists and mappings nest at most `limit` deep, else InputError."""
    stack = [(value, 1)]
    while stack:
        v, depth = stack.pop()
        if isinstance(v, dict):
            children = v.values()
        elif isinstance(v, (list, tuple)):
            children = v
        else:
            continue
        if depth > limit:
            raise InputError(f"nested more than {limit} levels deep", path)
        stack.extend((c, depth + 1) for c in children)
    return value


def _parsed(path: str | Path, what: str, kind: str, parse, decode_error: type, where) -> Any:
    """`parse(text)` of the file, its syntax errors (`decode_error`, described by `where(e)`), deep
    nesting and values Python cannot convert (an integer of thousands of digits) as InputErrors."""
    text = read_text(path, what)
    try:
        data = parse(text)
    except decode_error as e:
        raise InputError(f"not valid {kind} ({where(e)})", path) from None
    except RecursionError:
        raise InputError(f"not valid {kind} here: nested too deeply", path) from None
    except ValueError as e:
        raise InputError(f"not valid {kind} here ({_short(e)})", path) from None
    return check_depth(data, path)


def load_json(path: str | Path, what: str = "JSON file") -> Any:
    """The parsed JSON document (see the module docstring for the limits)."""
    import json

    return _parsed(path, what, "JSON", json.loads, json.JSONDecodeError,
                   lambda e: f"{e.msg} at line {e.lineno}, column {e.colno}")


def load_toml(path: str | Path, what: str = "TOML file") -> dict:
    """The parsed TOML document (see the module docstring for the limits)."""
    import tomllib

    return _parsed(path, what, "TOML", tomllib.loads, tomllib.TOMLDecodeError, _short)


def yaml_loader():
    """The YAML loader class documents are read with (PyYAML's safe loader, C-accelerated if built)."""
    import yaml

    return getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def load_yaml(path: str | Path, what: str = "YAML file", text: str | None = None, loader=None) -> Any:
    """The parsed YAML document (see the module docstring for the limits).

    Args:
        text: the document's text if already read (then `path` only names it).
        loader: a PyYAML loader class (default `yaml_loader()`), e.g. with extra tag constructors.
    """
    import yaml

    text = read_text(path, what) if text is None else text
    cls = loader or yaml_loader()
    try:
        stream = cls(text)
        try:
            node = stream.get_single_node()
            if node is None:
                return None
            count_yaml_nodes(node, path)
            data = stream.construct_document(node)
        finally:
            stream.dispose()
    except InputError:
        raise
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise InputError(f"not valid YAML ({_short(e.problem or e.context or 'bad syntax')}{where})", path) from None
    except yaml.YAMLError as e:
        raise InputError(f"not valid YAML ({_short(e)})", path) from None
    except RecursionError:
        raise InputError("not valid YAML here: nested too deeply", path) from None
    except (ValueError, TypeError, OverflowError) as e:  # a constructor's refusal (a bad timestamp, ...)
        raise InputError(f"not valid YAML here ({_short(e)})", path) from None
    return check_depth(data, path)


def count_yaml_nodes(node, path: str | Path, limit: int = MAX_YAML_NODES) -> int:
    """Nodes of a composed YAML document with every alias expanded; InputError past `limit` or on a
    node that contains itself."""
    import yaml

    sizes: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[Any, bool]] = [(node, False)]
    while stack:
        n, done = stack.pop()
        key = id(n)
        if done:
            on_path.discard(key)
            if isinstance(n, yaml.MappingNode):
                children = [c for pair in n.value for c in pair]
            elif isinstance(n, yaml.SequenceNode):
                children = n.value
            else:
                children = []
            total = 1 + sum(sizes[id(c)] for c in children)
            if total > limit:
                raise InputError(f"the YAML document expands to more than {limit} nodes (aliases followed)", path)
            sizes[key] = total
            continue
        if key in sizes:
            continue
        if key in on_path:
            raise InputError("the YAML document refers to itself (a recursive alias)", path)
        on_path.add(key)
        stack.append((n, True))
        if isinstance(n, yaml.MappingNode):
            stack.extend((c, False) for pair in n.value for c in pair if id(c) not in sizes)
        elif isinstance(n, yaml.SequenceNode):
            stack.extend((c, False) for c in n.value if id(c) not in sizes)
    return sizes[id(node)]


def parse_xml(path: str | Path, what: str = "XML file"):
    """The root `xml.etree.ElementTree.Element` of an XML document of at most `MAX_DOCUMENT_BYTES`.

    Entity declarations (a DTD) are refused: they are how XML is made to expand (billion laughs).
    """
    import xml.etree.ElementTree as ET

    data = read_bytes(path, what)
    if b"<!DOCTYPE" in data or b"<!ENTITY" in data:
        raise InputError(f"{what} declares a DTD or entities, which are not accepted", path)
    try:
        return ET.fromstring(data)
    except ET.ParseError as e:
        line, column = e.position
        raise InputError(f"not valid XML ({_short(str(e).split(':')[0])} at line {line}, column {column + 1})",
                         path) from None
    except (LookupError, ValueError) as e:  # an unknown encoding declared, ...
        raise InputError(f"not valid XML here ({_short(e)})", path) from None


def open_npz(path: str | Path, what: str = "file"):
    """An opened numpy .npz archive (use as a context manager), no pickles; InputError on anything else
    (a text file given as a motion is named as such, not as numpy's "allow_pickle" message)."""
    import numpy as np

    p = require_file(path, what)
    with open(p, "rb") as f:
        magic = f.read(4)
    if magic != b"PK\x03\x04":
        raise InputError(f"{what} is not a numpy .npz archive", p)
    try:
        return np.load(p, allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise InputError(f"{what}: cannot read the .npz archive ({_short(e)})", p) from None


def _short(e: object, limit: int = 120) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."
