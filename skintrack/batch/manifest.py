"""A batch's takes: a CSV manifest, or every take in a folder, as `BatchJob`s checked before any runs.

Manifest: a CSV file with a header. Columns `take` and `model` (the model may instead come from
`skintrack batch --model`); optional `name` (the take's output folder under OUT, default the take
folder's name), `gt` (ground truth .npz for `skintrack eval --gt`) and any option of `skintrack track`,
named without its dashes (`init`, `cameras`, `start`, `stop`, `rig`, `fit_shape` or `fit-shape`, ...).
An empty cell leaves the option at its default; a flag's cell is true/yes/1 or false/no/0. Relative
paths are taken from the manifest's folder. Every row is parsed by `skintrack track`'s own parser, so
a bad option is reported, with its row, before any take runs.
"""

from __future__ import annotations

import argparse
import csv
import io
from dataclasses import dataclass
from pathlib import Path

from skintrack.errors import InputError

#: Manifest columns that are not `skintrack track` options.
OWN_COLUMNS = ("take", "model", "name", "gt")
#: `skintrack track` options a batch sets itself (per take), which a manifest may not name.
RESERVED = ("out", "o", "no-progress", "help", "h")
#: Columns whose value is a file or folder, resolved against the manifest's folder when it exists there.
PATH_COLUMNS = ("take", "model", "gt", "init", "rig")
_TRUE, _FALSE = ("1", "true", "yes", "y", "on"), ("0", "false", "no", "n", "off")


@dataclass(frozen=True)
class BatchJob:
    """One take of a batch.

    Attributes:
        name: its output folder's name under the batch's OUT.
        take: the take's folder (absolute).
        argv: `skintrack track`'s arguments for it, without `-o` (added per output folder).
        gt: ground truth .npz for the evaluation, or None.
        source: where it came from ("manifest.csv row 3", or the folder).
    """

    name: str
    take: str
    argv: tuple[str, ...]
    gt: str | None
    source: str

    def track_argv(self, out_dir: str | Path) -> list[str]:
        """The full `skintrack track` argument list, writing to `out_dir`, without a progress bar."""
        return [*self.argv, "-o", str(out_dir), "--no-progress"]


class _Parser(argparse.ArgumentParser):
    """`skintrack track`'s parser raising `InputError` instead of printing usage and exiting."""

    def error(self, message: str):
        raise InputError(message)


def track_parser() -> argparse.ArgumentParser:
    """A parser of `skintrack track`'s arguments that raises InputError on a bad one."""
    from skintrack.commands.track import DESCRIPTION, add_track_arguments

    p = _Parser(prog="skintrack track", description=DESCRIPTION, add_help=False)
    add_track_arguments(p)
    return p


def _flag_value(text: str, column: str, where: str) -> bool:
    v = text.strip().lower()
    if v in _TRUE:
        return True
    if v in _FALSE:
        return False
    raise InputError(f"{where}: column {column!r} is a flag: true/yes/1 or false/no/0, got {text!r}")


def _resolved(value: str, base: Path) -> str:
    """`value` as an absolute path when it names a file or folder relative to `base`; else unchanged
    (an absolute path, 'builtin', 'auto', a packaged rig's name)."""
    try:
        p = Path(value).expanduser()
        if p.is_absolute():
            return str(p)
        candidate = base / p
        return str(candidate.resolve()) if candidate.exists() else value
    except (OSError, ValueError, RuntimeError):  # a name too long, a NUL byte, a symlink loop: not a file here
        return value


def _check_name(name: str, where: str) -> str:
    if not name or name in (".", "..") or "/" in name or "\\" in name or name.startswith("."):
        raise InputError(f"{where}: {name!r} is not a folder name for the take's output (column 'name')")
    return name


def job_from_fields(fields: dict[str, str], base: Path, where: str, default_model: str | None) -> BatchJob:
    """A `BatchJob` from a manifest row's non-empty `fields` {column: text}, paths relative to `base`."""
    parser = track_parser()
    by_flag = {s.lstrip("-"): a for a in parser._actions for s in a.option_strings}
    fields = {k.strip().lower().replace("_", "-"): (v or "").strip() for k, v in fields.items() if k and k.strip()}
    for column in fields:
        if column in RESERVED:
            raise InputError(f"{where}: column {column!r} is set by skintrack batch itself")
        if column not in OWN_COLUMNS and column not in by_flag:
            raise InputError(f"{where}: column {column!r} is not an option of skintrack track "
                             "(skintrack track --help lists them)")
    fields = {k: v for k, v in fields.items() if v}
    take = fields.pop("take", None)
    model = fields.pop("model", None) or default_model
    if take is None:
        raise InputError(f"{where}: no take (column 'take')")
    if model is None:
        raise InputError(f"{where}: no model (column 'model', or skintrack batch --model)")
    take, model = _resolved(take, base), _resolved(model, base)
    gt = fields.pop("gt", None)
    gt = None if gt is None else _resolved(gt, base)
    name = _check_name(fields.pop("name", None) or Path(take).name, where)
    argv = [take, "--model", model]
    for column, text in fields.items():
        action = by_flag[column]
        flag = max(action.option_strings, key=len)
        if action.nargs == 0:
            if _flag_value(text, column, where):
                argv.append(flag)
            continue
        argv += [flag, _resolved(text, base) if column in PATH_COLUMNS else text]
    try:
        parser.parse_args([*argv, "-o", "OUT"])
    except InputError as e:
        raise InputError(f"{where}: {e}") from None
    return BatchJob(name, take, tuple(argv), gt, where)


def read_manifest(path: str | Path, default_model: str | None = None) -> tuple[BatchJob, ...]:
    """The jobs of a CSV manifest (see the module docstring).

    Raises:
        InputError: naming the manifest and row: no header, missing take or model, an unknown column,
            a bad option value, two takes with one output name.
    """
    from skintrack.documents import read_text

    path = Path(path)
    text = read_text(path, "batch manifest")
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as e:
        raise InputError(f"not a CSV file ({e})", path) from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise InputError("the manifest is empty (a header with take,model then a row per take)", path)
    header = [c.strip() for c in rows[0]]
    if "take" not in [h.lower() for h in header]:
        raise InputError(f"the manifest's header has no 'take' column (got {','.join(header)[:200]})", path)
    jobs = []
    for k, row in enumerate(rows[1:], start=2):
        if len(row) > len(header):
            raise InputError(f"row {k} has {len(row)} cells for {len(header)} columns", path)
        fields = dict(zip(header, row))
        jobs.append(job_from_fields(fields, path.resolve().parent, f"{path} row {k}", default_model))
    if not jobs:
        raise InputError("the manifest lists no take", path)
    return _unique(jobs, path)


def jobs_in_folder(folder: str | Path, model: str | None) -> tuple[BatchJob, ...]:
    """A job for every take folder directly inside `folder` (sorted by name), tracked with `model`.

    A sub-folder that is not a take (no take.json, EasyMocap calibration or Pose2Sim project) is left
    out; none at all is an InputError.
    """
    from skintrack.take.layout import read_layout

    folder = Path(folder)
    if model is None:
        raise InputError("a folder of takes needs --model", folder)
    jobs = []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        try:
            read_layout(sub)
        except InputError:
            continue
        jobs.append(job_from_fields({"take": str(sub.resolve())}, folder.resolve(), str(sub), model))
    if not jobs:
        raise InputError("no take folder inside (each take is a sub-folder)", folder)
    return _unique(jobs, folder)


def read_jobs(source: str | Path, model: str | None = None) -> tuple[BatchJob, ...]:
    """The jobs of a manifest file or of a folder of takes."""
    source = Path(source)
    if source.is_dir():
        return jobs_in_folder(source, model)
    return read_manifest(source, model)


def _unique(jobs: list[BatchJob], where: Path) -> tuple[BatchJob, ...]:
    seen: dict[str, str] = {}
    for j in jobs:
        if j.name in seen:
            raise InputError(f"{j.source} and {seen[j.name]} write to the same output folder {j.name!r}; "
                             "give one of them another 'name'", where)
        seen[j.name] = j.source
    return tuple(jobs)
