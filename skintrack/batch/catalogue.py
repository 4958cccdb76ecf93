"""A batch's catalogue: OUT/catalogue.csv (a row per take) and OUT/index.html (linking each report).

catalogue.csv columns: name, status (done, failed, skipped, pending), frames, fps (the tracker's
frames per second), pde_mean_percent, iou_mean, mpjpe_mm (with ground truth), lost_frames,
recovered_frames (`skintrack.evaluate.run_frames`), seconds (the take's task, tracking and
evaluation), output (its folder), error (one line, for a failed take), worker.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

CATALOGUE_FILE = "catalogue.csv"
INDEX_FILE = "index.html"
COLUMNS = ("name", "status", "frames", "fps", "pde_mean_percent", "iou_mean", "mpjpe_mm", "lost_frames",
           "recovered_frames", "seconds", "output", "error", "worker")


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def catalogue_rows(outcomes: Sequence, names: Sequence[str]) -> list[dict[str, str]]:
    """One row of text per take in `names` order; a take without an outcome yet is "pending"."""
    by_name = {o.name: o for o in outcomes}
    rows = []
    for name in names:
        o = by_name.get(name)
        if o is None:
            rows.append({c: "" for c in COLUMNS} | {"name": name, "status": "pending"})
            continue
        values = {"name": o.name, "status": o.status, "frames": o.frames if o.status != "failed" else None,
                  "fps": o.fps, "pde_mean_percent": o.pde_mean, "iou_mean": o.iou_mean, "mpjpe_mm": o.mpjpe_mm,
                  "lost_frames": o.lost_frames, "recovered_frames": o.recovered_frames, "seconds": o.seconds,
                  "output": o.output, "error": o.error, "worker": o.worker}
        rows.append({c: _cell(values[c]) for c in COLUMNS})
    return rows


def catalogue_csv(rows: Sequence[dict[str, str]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def index_html(rows: Sequence[dict[str, str]], out_root: Path, outcomes: Sequence) -> str:
    """The batch's index page: a table of the takes, each linking its report.html (relative links)."""
    import datetime

    import jinja2

    from skintrack import __version__

    reports = {o.name: o.report for o in outcomes if getattr(o, "report", None)}
    links = {}
    for name, report in reports.items():
        try:
            links[name] = Path(report).resolve().relative_to(out_root).as_posix()
        except ValueError:
            links[name] = Path(report).resolve().as_uri()
    env = jinja2.Environment(loader=jinja2.PackageLoader("skintrack", "data"), autoescape=True)
    counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "skipped", "failed", "pending")}
    return env.get_template("batch_index.html.j2").render(
        rows=rows, links=links, counts=counts, out_root=str(out_root), version=__version__,
        written=datetime.datetime.now().strftime("%Y-%m-%d %H:%M"))


def write_catalogue(out_root: str | Path, outcomes: Sequence, names: Sequence[str]) -> tuple[Path, Path]:
    """Write OUT/catalogue.csv and OUT/index.html atomically; returns their paths."""
    from skintrack.io_utils import write_text_atomic

    out_root = Path(out_root).resolve()
    rows = catalogue_rows(outcomes, names)
    write_text_atomic(out_root / CATALOGUE_FILE, catalogue_csv(rows))
    write_text_atomic(out_root / INDEX_FILE, index_html(rows, out_root, outcomes))
    return out_root / CATALOGUE_FILE, out_root / INDEX_FILE
