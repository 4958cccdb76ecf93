"""Takes skintrack did not make, in the benchmark: tracked with the default settings and scored against
their own ground truth, reported in a section of their own beside the synthetic takes.

The manifest (`bench --independent CSV`) is a CSV with a header and the columns `take,model`, plus
optionally `gt` and `name`; paths are relative to the CSV's folder. `gt` defaults to
`<take>_gt.npz` beside the take folder (the layout of ../shared/data/takes), `name` to the take
folder's name. Every frame is scored (the takes' own rest and blend frames included), as
`skintrack eval OUT --gt GT` scores them. `benchmarks/independent_takes.csv` lists the shared takes.
"""

from __future__ import annotations

import csv
import logging
import time
from dataclasses import dataclass
from pathlib import Path

from skintrack.bench.results import VariantResult
from skintrack.errors import InputError, require_dir, require_file

log = logging.getLogger(__name__)

#: The rows' motion type and variant (they are not a variant of the synthetic takes).
INDEPENDENT = "independent"


@dataclass(frozen=True)
class IndependentTake:
    """One take of the manifest: its name, take folder, ground truth (.npz) and the model to track with
    (a .glb/.gltf path, or Path("builtin") for the built-in subject)."""

    name: str
    take: Path
    gt: Path
    model: Path


def read_independent(path: str | Path) -> tuple[IndependentTake, ...]:
    """The takes a manifest CSV lists (see the module docstring), checked to exist."""
    from skintrack.documents import read_text

    p = require_file(path, "independent-take manifest")
    rows = list(csv.DictReader(read_text(p, "independent-take manifest").splitlines()))
    if not rows or not {"take", "model"} <= set(rows[0]):
        raise InputError("needs a header with the columns take,model (and optionally gt, name)", p)
    out, names = [], set()
    for i, row in enumerate(rows, start=2):
        if not (row.get("take") or "").strip() or not (row.get("model") or "").strip():
            raise InputError(f"line {i}: take and model must both be given", p)
        take = require_dir((p.parent / row["take"].strip()).resolve(), f"take of line {i}")
        model_value = row["model"].strip()
        model = (Path("builtin") if model_value == "builtin"
                 else require_file((p.parent / model_value).resolve(), f"model of line {i}"))
        gt_value = (row.get("gt") or "").strip()
        gt = require_file(p.parent / gt_value if gt_value else take.parent / f"{take.name}_gt.npz",
                          f"ground truth of line {i}")
        name = (row.get("name") or "").strip() or take.name
        if name in names:
            raise InputError(f"line {i}: the name {name} is used twice", p)
        names.add(name)
        out.append(IndependentTake(name, take, gt, model))
    return tuple(out)


def track_independent(item: IndependentTake, out: Path, track_cfg, progress: bool = True,
                      warm_up=None) -> VariantResult:
    """Track `item` into `out`/independent/<name> (resumed when its settings did not change), score it
    against its ground truth and return its row."""
    from skintrack.bench.host import host_times, usage_between
    from skintrack.bench.runner import RUN_RECORD, _digest, _hash, _read_json, run_record, score
    from skintrack.track.checkpoint import finished_frames
    from skintrack.evaluate.report import run_eval
    from skintrack.io_utils import write_json_atomic
    from skintrack.track.run import run_track
    from skintrack.track.tracker import config_dict

    run_dir = Path(out) / "independent" / item.name
    fp = _hash({"take": str(item.take.resolve()), "gt": _digest(str(item.gt)), "model": _digest(str(item.model)),
                "track": config_dict(track_cfg)})
    record = run_record(run_dir, fp)
    wall, timed = float(record.get("wall_seconds", 0.0)), int(record.get("timed_frames", 0))
    run_dir.mkdir(parents=True, exist_ok=True)
    before = finished_frames(run_dir)
    if warm_up is not None and before == 0:
        warm_up.track(item.take, str(item.model), track_cfg)
    t0, h0 = time.perf_counter(), host_times()
    run_track(item.take, str(item.model), run_dir, config=track_cfg, exports=(), progress=progress)
    seconds, usage = time.perf_counter() - t0, usage_between(h0, host_times())
    done = finished_frames(run_dir) - before
    if done > 0:
        wall, timed = wall + seconds, timed + done
    write_json_atomic(run_dir / RUN_RECORD, {"fingerprint": fp, "wall_seconds": wall, "timed_frames": timed,
                                             "take": str(item.take)})
    ev = run_eval(run_dir, gt=item.gt, measure=False)
    diagnostics = _read_json(run_dir / "diagnostics.json")
    return score(ev, 0, diagnostics, wall, timed, item.name, INDEPENDENT, INDEPENDENT, str(run_dir),
                 usage if done == timed and done > 0 else None)
