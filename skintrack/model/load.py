"""`load_model`: a BodyModel from a glTF file (with a DoF spec) or from the built-in procedural subject."""

from __future__ import annotations

import importlib
from pathlib import Path

from skintrack.errors import InputError, require_file
from skintrack.model.body import BodyModel
from skintrack.model.spec import default_spec_path, read_spec

#: The name that selects the built-in procedural subject instead of a file.
BUILTIN = "builtin"


def _packaged_spec(name: str) -> Path:
    """Path of the DoF spec that ships with skintrack as ``skintrack/data/<name>.yaml``."""
    return Path(__file__).resolve().parents[1] / "data" / f"{name}.yaml"


def builtin_spec_path() -> Path:
    """Path of the built-in subject's packaged DoF spec (``skintrack/data/builtin_46dof.yaml``)."""
    return _packaged_spec("builtin_46dof")


def packaged_spec_path(path_or_builtin: str | Path) -> Path:
    """The packaged DoF spec `load_model` uses without a spec_path: the built-in subject's own, or
    ``anny_59dof.yaml`` for a file."""
    return builtin_spec_path() if str(path_or_builtin) == BUILTIN else default_spec_path()


def papers_spec_path(path_or_builtin: str | Path) -> Path:
    """The paper's 46-DoF reduction for a model: ``builtin_46dof.yaml`` for the built-in subject,
    ``anny_46dof.yaml`` for a file (the default adds a turn of each foot and the whole trunk:
    `packaged_spec_path`)."""
    return builtin_spec_path() if str(path_or_builtin) == BUILTIN else _packaged_spec("anny_46dof")


#: DoF specs that ship with skintrack, by name (``--rig NAME``): the defaults (anny_59dof for a glTF file,
#: builtin_46dof for the built-in subject), the paper's own reduction of the Anny rig and it with the feet's
#: turn.
PACKAGED_SPECS = ("anny_59dof", "anny_48dof", "anny_46dof", "builtin_46dof")


def resolve_spec_path(spec: str | Path | None) -> Path | None:
    """`spec` as a path: a packaged spec's name (`PACKAGED_SPECS`, e.g. "anny_59dof") where no file of
    that name exists, else the path itself."""
    if spec is None:
        return None
    if str(spec) in PACKAGED_SPECS and not Path(spec).exists():
        return _packaged_spec(str(spec))
    return Path(spec)


def load_model(path_or_builtin: str | Path, spec_path: str | Path | None = None) -> BodyModel:
    """Load a body model.

    Args:
        path_or_builtin: a .glb/.gltf file, or ``"builtin"`` for the procedural built-in subject.
        spec_path: DoF spec YAML, or a packaged spec's name (`PACKAGED_SPECS`); default: the packaged
            ``anny_59dof.yaml`` for a file, ``builtin_46dof.yaml`` for the built-in subject.
    Returns:
        The BodyModel (rig reduced to the spec's tracked bones).
    Raises:
        InputError: bad model file or spec, or the built-in subject is not available.
    """
    spec_path = resolve_spec_path(spec_path)
    if str(path_or_builtin) == BUILTIN:
        try:
            builtin = importlib.import_module("skintrack.model.builtin")
        except ModuleNotFoundError as e:
            if e.name != "skintrack.model.builtin":
                raise
            raise InputError("the built-in subject is not available in this installation (no skintrack.model.builtin)") from None
        rig = builtin.build_builtin_rig()
        spec = read_spec(spec_path if spec_path is not None else require_file(packaged_spec_path(BUILTIN),
                                                                              "built-in DoF spec"))
    else:
        from skintrack.model.gltf import read_gltf

        p = require_file(path_or_builtin, "model")
        if p.suffix.lower() not in (".glb", ".gltf"):
            raise InputError("unsupported model format: expected a .glb or .gltf file (or 'builtin')", p)
        rig = read_gltf(p)
        spec = read_spec(spec_path if spec_path is not None else packaged_spec_path(p))
    return BodyModel.from_rig(rig, spec)
