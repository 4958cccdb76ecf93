"""One take of a batch, as a worker runs it: track (resuming a checkpoint), evaluate, record.

`run_job` is the task a Dask worker executes. It never raises for a take's own failure: a bad take
comes back as a `JobOutcome` with status "failed" and its error, so that the other takes go on. Each
take's log goes to OUT/<name>/batch.log, not to the worker's console. OUT/<name>/batch.json records
the arguments and the outcome: a take whose batch.json says "done" with the same arguments is skipped
by the next batch.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import socket
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.batch.manifest import BatchJob
from skintrack.errors import InputError

RECORD_FILE = "batch.json"
LOG_FILE = "batch.log"
#: Statuses of a take in the catalogue.
DONE, FAILED, SKIPPED = "done", "failed", "skipped"


@dataclass(frozen=True)
class EvalOptions:
    """How each finished take is evaluated (`skintrack eval`): off, or every `stride`-th frame."""

    enabled: bool = True
    stride: int = 1


@dataclass(frozen=True)
class JobOutcome:
    """What became of one take.

    Attributes:
        name: its output folder's name; output: that folder.
        status: "done", "failed" or "skipped" (done by an earlier batch with the same arguments).
        frames: frames tracked; fps: the tracker's frames per second (its own count).
        pde_mean: mean PDE over frames and cameras, percent (the evaluation's, else the tracker's).
        iou_mean: mean IoU of the model against the observed silhouettes (None without evaluation).
        mpjpe_mm: against the manifest's ground truth (None without).
        lost_frames, recovered_frames: counts (`skintrack.evaluate.run_frames`).
        seconds: wall time of the take's task (tracking and evaluation).
        error: one line, for a failed take.
        worker: host and process that ran it; report: its report.html, or None.
    """

    name: str
    output: str
    status: str
    frames: int = 0
    fps: float | None = None
    pde_mean: float | None = None
    iou_mean: float | None = None
    mpjpe_mm: float | None = None
    lost_frames: int | None = None
    recovered_frames: int | None = None
    seconds: float | None = None
    error: str = ""
    worker: str = ""
    report: str | None = None


def _record(out_dir: Path, job: BatchJob, outcome: JobOutcome | None, **extra) -> None:
    from skintrack.io_utils import write_json_atomic

    data = {"argv": list(job.argv), "gt": job.gt, "source": job.source, **extra}
    if outcome is not None:
        data["outcome"] = dataclasses.asdict(outcome)
    write_json_atomic(out_dir / RECORD_FILE, data)


def finished_outcome(job: BatchJob, out_root: str | Path) -> JobOutcome | None:
    """The outcome an earlier batch recorded for `job`, when it finished it with the same arguments
    (and its motion.npz is still there); else None."""
    out_dir = Path(out_root) / job.name
    try:
        data = json.loads((out_dir / RECORD_FILE).read_text(encoding="utf-8"))
        same = data.get("argv") == list(job.argv) and data.get("gt") == job.gt
        outcome = JobOutcome(**data["outcome"]) if same else None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if outcome is None or outcome.status != DONE or not (out_dir / "motion.npz").is_file():
        return None
    return dataclasses.replace(outcome, status=SKIPPED)


@contextlib.contextmanager
def _take_log(path: Path):
    """The skintrack loggers' INFO lines into `path` for the duration, not to the worker's console."""
    logger = logging.getLogger("skintrack")
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    old = (logger.level, logger.propagate)
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(handler)
        handler.close()
        logger.setLevel(old[0])
        logger.propagate = old[1]


def _finite(v) -> float | None:
    return None if v is None or not np.isfinite(v) else round(float(v), 4)


def _evaluate(out_dir: Path, job: BatchJob, options: EvalOptions) -> dict:
    """Figures of the take's evaluation (report.html and metrics.json written), or of its diagnostics."""
    if not options.enabled:
        diag = json.loads((out_dir / "diagnostics.json").read_text(encoding="utf-8"))
        return {"pde_mean": _finite(diag.get("pde_mean")), "report": None}
    from skintrack.evaluate.report import REPORT_FILE, run_eval

    ev = run_eval(out_dir, gt=job.gt, stride=options.stride, progress=False)
    overall = next((s for s in ev.summaries if s.name == "all"), ev.summaries[-1] if ev.summaries else None)
    return {
        "pde_mean": None if overall is None else _finite(overall.mean),
        "iou_mean": None if overall is None else _finite(overall.mean_iou),
        "mpjpe_mm": None if ev.joints is None else _finite(1000.0 * ev.joints.mpjpe),
        "report": str(out_dir / REPORT_FILE),
    }


def run_job(job: BatchJob, out_root: str, options: EvalOptions = EvalOptions()) -> JobOutcome:
    """Track and evaluate one take into `out_root`/`job.name` (resuming its checkpoint if a killed worker
    left one); a failure comes back as a failed outcome, never as an exception."""
    from skintrack.batch.manifest import track_parser
    from skintrack.commands.track import track_from_args
    from skintrack.evaluate.run_frames import read_run_frames
    from skintrack.track.checkpoint import frames_per_second

    t0 = time.perf_counter()
    out_dir = Path(out_root) / job.name
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        return JobOutcome(job.name, str(out_dir), FAILED, error=f"{out_dir}: {e.strerror or e}", worker=worker)
    try:
        _record(out_dir, job, None, status="running", worker=worker, pid=os.getpid())
        with _take_log(out_dir / LOG_FILE):
            logging.getLogger("skintrack.batch").info("take %s on %s: skintrack track %s", job.name, worker,
                                                      " ".join(job.track_argv(out_dir)))
            try:
                result = track_from_args(track_parser().parse_args(job.track_argv(out_dir)))
                figures = _evaluate(out_dir, job, options)
            except InputError as e:
                raise _Failed(str(e)) from None
            except Exception as e:  # a bug of ours on this take: its traceback in the take's log, not the others'
                logging.getLogger("skintrack.batch").error("%s", traceback.format_exc())
                raise _Failed(f"{type(e).__name__}: {' '.join(str(e).split())[:300]}") from None
        flags = read_run_frames(out_dir)
        outcome = JobOutcome(
            job.name, str(out_dir), DONE, frames=len(result.frames),
            fps=_finite(frames_per_second(result.frames.seconds)),
            lost_frames=None if flags is None else flags.n_lost,
            recovered_frames=None if flags is None else flags.n_recovered,
            seconds=round(time.perf_counter() - t0, 3), worker=worker, **figures,
        )
    except _Failed as e:
        outcome = JobOutcome(job.name, str(out_dir), FAILED, seconds=round(time.perf_counter() - t0, 3),
                             error=str(e), worker=worker)
    except OSError as e:  # the take's own folder cannot be written: the record too may fail
        return JobOutcome(job.name, str(out_dir), FAILED, error=f"{e.filename or out_dir}: {e.strerror or e}",
                          worker=worker)
    _record(out_dir, job, outcome, status=outcome.status, worker=worker)
    return outcome


class _Failed(Exception):
    """A take's failure, as the one line its outcome reports."""
