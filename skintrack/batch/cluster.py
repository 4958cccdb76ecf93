"""Run a batch's takes on Dask distributed: a `LocalCluster` on this machine, or a running scheduler.

One task per take (`skintrack.batch.job.run_job`). Dask reschedules the task of a worker that dies
(up to `distributed.scheduler.allowed-failures` times, 3 by default), and the retried task resumes
the take from its checkpoint. Takes an earlier batch finished with the same arguments are skipped.
The catalogue and index.html are rewritten as each take ends, so a batch stopped midway leaves them
up to date.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from skintrack.batch.catalogue import write_catalogue
from skintrack.batch.job import (
    FAILED,
    EvalOptions,
    JobOutcome,
    finished_outcome,
    run_job,
)
from skintrack.batch.manifest import BatchJob
from skintrack.errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchResult:
    """A finished batch: each take's outcome (in the manifest's order), the wall time, the files."""

    outcomes: tuple[JobOutcome, ...]
    seconds: float
    catalogue: Path
    index: Path

    @property
    def failed(self) -> tuple[JobOutcome, ...]:
        return tuple(o for o in self.outcomes if o.status == FAILED)


def _client(workers: int, scheduler: str | None):
    """A Dask client: of the cluster at `scheduler`, else of a new LocalCluster of `workers` processes
    of one thread each (one take at a time per process; a take has its own cue and solve threads)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise InputError("skintrack batch needs Dask: pip install 'skintrack[batch]'") from None
    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as e:
            raise InputError(f"cannot reach the Dask scheduler at {scheduler} ({' '.join(str(e).split())[:200]})") \
                from None
    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    if not log.isEnabledFor(logging.DEBUG):  # the scheduler's and nannies' INFO lines only with -v
        logging.getLogger("distributed").setLevel(logging.WARNING)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _failed_outcome(job: BatchJob, out_root: Path, error: BaseException) -> JobOutcome:
    """The outcome of a task Dask itself gave up on (its workers died too often, a lost scheduler)."""
    text = " ".join(str(error).split())[:300] or type(error).__name__
    return JobOutcome(job.name, str(out_root / job.name), FAILED, error=f"{type(error).__name__}: {text}")


def run_batch(
    jobs: Sequence[BatchJob],
    out_root: str | Path,
    workers: int = 2,
    scheduler: str | None = None,
    options: EvalOptions = EvalOptions(),
    progress: bool = True,
    on_outcome: Callable[[JobOutcome], None] | None = None,
) -> BatchResult:
    """Track and evaluate every job into `out_root`/<name>, one Dask task per take.

    Args:
        jobs: the takes (`skintrack.batch.manifest.read_jobs`).
        out_root: the batch's output folder (catalogue.csv and index.html in it).
        workers: processes of the LocalCluster started when no `scheduler` is given.
        scheduler: address of a running Dask scheduler ("tcp://host:8786"), or None.
        options: the evaluation of each take.
        progress: show a progress bar (takes done and failed, with an ETA).
        on_outcome: called with each take's outcome as it ends.
    """
    from skintrack.io_utils import prepare_output_dir

    out_root = prepare_output_dir(out_root, "batch output folder").resolve()
    t0 = time.perf_counter()
    outcomes: dict[str, JobOutcome] = {}
    pending = []
    for job in jobs:
        done = finished_outcome(job, out_root)
        if done is not None:
            outcomes[job.name] = done
            log.info("take %s: finished by an earlier batch with the same arguments, skipped", job.name)
        else:
            pending.append(job)
    ordered = lambda: [outcomes[j.name] for j in jobs if j.name in outcomes]
    write_catalogue(out_root, ordered(), [j.name for j in jobs])
    if pending:
        client, cluster = _client(workers, scheduler)
        try:
            _run_on(client, pending, out_root, options, progress, outcomes, lambda: write_catalogue(
                out_root, ordered(), [j.name for j in jobs]), on_outcome)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    catalogue, index = write_catalogue(out_root, ordered(), [j.name for j in jobs])
    return BatchResult(tuple(ordered()), time.perf_counter() - t0, catalogue, index)


def _run_on(client, pending: Sequence[BatchJob], out_root: Path, options: EvalOptions, progress: bool,
            outcomes: dict, rewrite: Callable[[], object], on_outcome) -> None:
    from distributed import as_completed
    from tqdm import tqdm

    log.info("%d takes on %d Dask workers (%s)", len(pending), len(client.scheduler_info().get("workers", {})),
             client.scheduler.address)
    futures = {client.submit(run_job, job, str(out_root), options, key=f"skintrack-take-{job.name}", pure=False): job
               for job in pending}
    n_failed = 0
    with tqdm(total=len(pending), unit="take", desc="batch", disable=not progress) as bar:
        for future in as_completed(futures):
            job = futures[future]
            try:
                outcome = future.result()
            except Exception as e:  # the task itself failed: its workers were killed too often
                outcome = _failed_outcome(job, out_root, e)
            outcomes[job.name] = outcome
            if outcome.status == FAILED:
                n_failed += 1
                log.warning("take %s failed: %s", job.name, outcome.error)
            else:
                log.info("take %s: %d frames, %.1f s", job.name, outcome.frames, outcome.seconds or 0.0)
            rewrite()
            if on_outcome is not None:
                on_outcome(outcome)
            bar.set_postfix(done=bar.n + 1 - n_failed, failed=n_failed)
            bar.update(1)
