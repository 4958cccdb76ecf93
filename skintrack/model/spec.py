"""DoF spec: which bones of a rig are tracked, their degrees of freedom and limits, how the rest merge.

The spec is a human-edited YAML file. The package default for the Anny/MakeHuman rig is
``skintrack/data/anny_59dof.yaml`` (`default_spec_path()`); read one with `read_spec(path)`.

YAML format (version 1)
-----------------------
::

    format: 1                   # required, the format version
    up: +y                      # optional: the model's up axis at rest ("+x", "-z", ... or [0, 1, 0]);
                                # used for the subject's height; default +y (glTF)
    tracked:                    # required: mapping bone name -> list of its DoFs (may be empty: [])
      root:
        - {name: tx, kind: trans, axis: x,  limits: [-10, 10]}     # metres
        - {name: rx, kind: rot,   axis: x,  limits: [-200, 200]}   # degrees
        ...
      lowerleg01.L:
        - {name: flex, kind: rot, axis: [1, 0, 0.05], limits: [0, 150]}
      head: []                  # tracked (gets its own joint and skin weights) but rigid on its parent
    merge:                      # optional: explicit merge rules for untracked bones, first match wins
      - {bones: ["toe*.L"], into: toe1-1.L}      # fnmatch patterns (a string or a list of strings)
      - {bones: "finger*.R", into: wrist.R}

Meaning:

* ``tracked`` bones keep their own frame and skin weights in the reduced rig; every other rig bone is
  merged (its skin weights summed into a tracked bone): by the first ``merge`` rule whose pattern
  matches its name, otherwise into its nearest tracked ancestor (an untracked bone with no tracked
  ancestor and no rule is an error). A rule's ``into`` must be a tracked bone. Tracked bones never merge.
* Each DoF has ``name`` (unique within its bone; the model's DoF name is ``"<bone>.<name>"``, e.g.
  ``lowerleg01.L.flex``, ``root.tx``), ``kind`` ``rot`` or ``trans``, an ``axis`` and ``limits``
  ``[min, max]`` (the box Omega; ``min <= max``): DEGREES for ``rot``, METRES for ``trans``.
* ``axis`` is ``x``, ``-y``, ``+z`` ... or a 3-vector (normalised on reading), ALWAYS expressed in the
  MODEL frame at rest (for Anny: +x the subject's left, +y up, +z forward). On building the model a
  rotational axis is converted to the bone's rest frame (``a_bone = R_model_from_bone_rest^T a``) and a
  translational one to the parent bone's rest frame (the model frame for a root).
* Rotations: a bone's rotational DoFs r (0 to 3, linearly independent axes) form an exponential map
  restricted to those axes, ``Rot_b = exp(hat(sum_r theta_r a_r))`` (1 = hinge, 2 = two axes, 3 = full
  exp map); limits bound each component. Translations (0 to 3, independent): ``Trans(sum_t theta_t e_t)``
  applied before the bone's rest offset from its parent (see docs/design.md for the full kinematics).
* DoF order in the model: tracked bones in the rig's topological order, within a bone as listed.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.errors import InputError, require_file

#: The spec format version this module reads.
FORMAT_VERSION = 1

_NAMED_AXES = {
    "x": (1.0, 0.0, 0.0),
    "y": (0.0, 1.0, 0.0),
    "z": (0.0, 0.0, 1.0),
}


def default_spec_path() -> Path:
    """Path of the packaged default spec for the Anny rig (``skintrack/data/anny_59dof.yaml``: the paper's
    limbs with a turn of each foot about its shank, and the whole trunk and neck)."""
    return Path(__file__).resolve().parents[1] / "data" / "anny_59dof.yaml"


@dataclass(frozen=True, eq=False)
class DofEntry:
    """One degree of freedom as written in the spec.

    Attributes:
        name: short name, unique within its bone (the model's DoF name is ``"<bone>.<name>"``).
        kind: ``"rot"`` or ``"trans"``.
        axis_model: (3,) float64 unit axis in the MODEL frame at rest.
        lower, upper: limits in radians (rot) or metres (trans), lower <= upper.
    """

    name: str
    kind: str
    axis_model: np.ndarray
    lower: float
    upper: float


@dataclass(frozen=True)
class BoneSpec:
    """A tracked bone and its DoFs (possibly none)."""

    bone: str
    dofs: tuple[DofEntry, ...]


@dataclass(frozen=True)
class MergeRule:
    """Untracked bones whose names match any of `patterns` (fnmatch) merge into tracked bone `into`."""

    patterns: tuple[str, ...]
    into: str

    def matches(self, bone_name: str) -> bool:
        return any(fnmatch.fnmatchcase(bone_name, p) for p in self.patterns)


@dataclass(frozen=True, eq=False)
class DofSpec:
    """A parsed DoF spec (see the module docstring for the YAML format).

    Attributes:
        bones: tracked bones, in file order.
        merges: explicit merge rules, first match wins.
        up_axis: (3,) float64 unit up axis of the model frame at rest.
        source: the file it was read from (for messages), or a description.
    """

    bones: tuple[BoneSpec, ...]
    merges: tuple[MergeRule, ...]
    up_axis: np.ndarray
    source: str = ""

    @property
    def tracked_bones(self) -> tuple[str, ...]:
        return tuple(b.bone for b in self.bones)

    @property
    def n_dofs(self) -> int:
        return sum(len(b.dofs) for b in self.bones)

    def bone_spec(self, name: str) -> BoneSpec:
        """The BoneSpec of tracked bone `name` (KeyError if it is not tracked)."""
        for b in self.bones:
            if b.bone == name:
                return b
        raise KeyError(name)


def read_spec(path: str | Path) -> DofSpec:
    """Read and validate a DoF spec YAML file; bad content raises a one-line InputError naming `path`."""
    from skintrack.documents import load_yaml

    p = require_file(path, "DoF spec")
    return parse_spec(load_yaml(p, "DoF spec"), p)


def parse_spec(data: object, source: str | Path) -> DofSpec:
    """Validate an already-loaded YAML mapping `data` into a DofSpec; errors name `source`."""
    if not isinstance(data, dict):
        raise InputError("a DoF spec must be a YAML mapping with keys format, tracked[, up, merge]", source)
    unknown = set(data) - {"format", "up", "tracked", "merge"}
    if unknown:
        raise InputError(f"unknown top-level key(s) {sorted(map(str, unknown))}; expected format, up, tracked, merge", source)
    if data.get("format") != FORMAT_VERSION:
        raise InputError(f"'format: {FORMAT_VERSION}' is required (found {data.get('format')!r})", source)
    up = _parse_axis(data.get("up", "+y"), source, "up")
    tracked = data.get("tracked")
    if not isinstance(tracked, dict) or not tracked:
        raise InputError("'tracked' must be a non-empty mapping of bone name -> list of DoFs", source)
    bones = tuple(_parse_bone(str(name), dofs, source) for name, dofs in tracked.items())
    merges_raw = data.get("merge") or []
    if not isinstance(merges_raw, list):
        raise InputError("'merge' must be a list of {bones: PATTERN(S), into: BONE}", source)
    merges = tuple(_parse_merge(i, m, source) for i, m in enumerate(merges_raw))
    tracked_names = {b.bone for b in bones}
    for m in merges:
        if m.into not in tracked_names:
            raise InputError(f"merge rule into '{m.into}': that bone is not tracked", source)
    return DofSpec(bones=bones, merges=merges, up_axis=up, source=str(source))


def _parse_axis(value: object, source: str | Path, where: str) -> np.ndarray:
    if isinstance(value, str):
        s = value.strip().lower()
        sign = -1.0 if s.startswith("-") else 1.0
        key = s.lstrip("+-")
        if key not in _NAMED_AXES:
            raise InputError(f"{where}: axis '{value}' is not one of x, y, z (optionally signed) or a 3-vector", source)
        return sign * np.array(_NAMED_AXES[key])
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
        raise InputError(f"{where}: axis {value!r} must be x/y/z (optionally signed) or a non-zero 3-vector", source)
    return a / np.linalg.norm(a)


def _parse_limits(value: object, kind: str, source: str | Path, where: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise InputError(f"{where}: limits must be [min, max] numbers, got {value!r}", source) from None
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise InputError(f"{where}: limits must be finite, got {value!r}", source)
    if lo > hi:
        raise InputError(f"{where}: limits have min {lo:g} > max {hi:g}", source)
    if kind == "rot":
        return float(np.deg2rad(lo)), float(np.deg2rad(hi))
    return lo, hi


def _parse_bone(bone: str, dofs: object, source: str | Path) -> BoneSpec:
    if dofs is None:
        dofs = []
    if not isinstance(dofs, list):
        raise InputError(f"tracked bone '{bone}': expected a list of DoFs (or [])", source)
    entries: list[DofEntry] = []
    for i, d in enumerate(dofs):
        where = f"bone '{bone}' DoF #{i + 1}"
        if not isinstance(d, dict):
            raise InputError(f"{where}: expected a mapping {{name, kind, axis, limits}}", source)
        missing = {"name", "kind", "axis", "limits"} - set(d)
        if missing:
            raise InputError(f"{where}: missing key(s) {sorted(missing)}", source)
        extra = set(d) - {"name", "kind", "axis", "limits"}
        if extra:
            raise InputError(f"{where}: unknown key(s) {sorted(map(str, extra))}", source)
        name = str(d["name"])
        where = f"DoF '{bone}.{name}'"
        kind = str(d["kind"])
        if kind not in ("rot", "trans"):
            raise InputError(f"{where}: kind must be 'rot' or 'trans', got '{kind}'", source)
        axis = _parse_axis(d["axis"], source, where)
        lo, hi = _parse_limits(d["limits"], kind, source, where)
        entries.append(DofEntry(name=name, kind=kind, axis_model=axis, lower=lo, upper=hi))
    names = [e.name for e in entries]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"tracked bone '{bone}': duplicate DoF name(s) {dup}", source)
    for kind in ("rot", "trans"):
        axes = np.array([e.axis_model for e in entries if e.kind == kind]).reshape(-1, 3)
        if len(axes) > 3:
            raise InputError(f"tracked bone '{bone}': {len(axes)} '{kind}' DoFs, at most 3 allowed", source)
        if len(axes) and np.linalg.matrix_rank(axes, tol=1e-6) < len(axes):
            raise InputError(f"tracked bone '{bone}': its '{kind}' axes are linearly dependent", source)
    return BoneSpec(bone=bone, dofs=tuple(entries))


def _parse_merge(i: int, m: object, source: str | Path) -> MergeRule:
    where = f"merge rule #{i + 1}"
    if not isinstance(m, dict) or set(m) != {"bones", "into"}:
        raise InputError(f"{where}: expected {{bones: PATTERN or [PATTERNS], into: BONE}}", source)
    pats = m["bones"]
    pats = [pats] if isinstance(pats, str) else pats
    if not isinstance(pats, list) or not pats or not all(isinstance(p, str) and p for p in pats):
        raise InputError(f"{where}: 'bones' must be a pattern or a non-empty list of patterns", source)
    return MergeRule(patterns=tuple(pats), into=str(m["into"]))
