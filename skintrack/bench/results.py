"""Results of `skintrack bench`: one row per motion and variant, the machine, the whole run."""

from __future__ import annotations

import datetime
import os
import platform
from dataclasses import dataclass, field

import numpy as np

from skintrack import __version__


@dataclass(frozen=True)
class VariantResult:
    """Figures of one motion tracked one way, over the scored frames (the clip, after rest and blend).

    Attributes:
        motion: motion name (BVH file stem); motion_type: its paper motion type; variant: variant name.
        frames: scored frames; tracked_frames: all tracked frames (rest and blend frames included).
        pde_mean, pde_std: PDE of the scored frames, percent (a frame's PDE: mean over its cameras).
        mpjpe_mean_mm, mpjpe_p95_mm: mean and 95th percentile of the per-frame MPJPE (mm).
        pa_mpjpe_mm: mean PA-MPJPE (mm).
        lost_frames: scored frames with MPJPE above `lost_threshold_mm`.
        fps_end_to_end: tracked frames / wall time of the track step (take and model loading, decoding,
            cues, solving and writing included).
        fps_tracker: the tracker's own figure (diagnostics.json fps_tracking: per-frame work only).
        iterations_per_frame: mean LM iterations per tracked frame (diagnostics.json).
        track_seconds: wall time of the track step (seconds).
        run_dir: where the run's outputs are.
        cpu_seconds_per_frame: CPU time of the track step (all threads) per tracked frame (seconds).
        host_steal_percent: share of the machine's CPU time the hypervisor stole during the track step
            (percent, `bench.host`; NaN where unknown). With the CPU time, it tells a slow hour of a
            shared machine from slower code.
        stage_ms: milliseconds a frame per tracker stage (diagnostics.json `stage_ms_mean`,
            `skintrack.track.checkpoint.STAGES`), None where not measured.
    """

    motion: str
    motion_type: str
    variant: str
    frames: int
    tracked_frames: int
    pde_mean: float
    pde_std: float
    mpjpe_mean_mm: float
    mpjpe_p95_mm: float
    pa_mpjpe_mm: float
    lost_frames: int
    lost_threshold_mm: float
    fps_end_to_end: float
    fps_tracker: float
    iterations_per_frame: float
    track_seconds: float
    run_dir: str
    cpu_seconds_per_frame: float = float("nan")
    host_steal_percent: float = float("nan")
    stage_ms: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RunFailure:
    """A run that stopped with an InputError (the benchmark goes on with the others)."""

    motion: str
    variant: str
    message: str


@dataclass(frozen=True)
class Machine:
    """Where the benchmark ran: CPU count, platform, Python, skintrack version, load and time at the start."""

    cpu_count: int
    platform: str
    processor: str
    python: str
    skintrack_version: str
    load_average: tuple[float, float, float] | None
    started: str

    @staticmethod
    def current() -> "Machine":
        try:
            load = tuple(round(x, 2) for x in os.getloadavg())
        except OSError:
            load = None
        return Machine(os.cpu_count() or 0, platform.platform(), platform.processor() or platform.machine(),
                       platform.python_version(), __version__, load,
                       datetime.datetime.now().isoformat(timespec="seconds"))


@dataclass(frozen=True)
class BenchResult:
    """A whole benchmark run.

    Attributes:
        results: one row per motion and variant, in run order.
        machine: where it ran.
        settings: the resolved settings (model paths, rig, image scale, fps, rest/blend frames, quick, ...).
        variant_descriptions: variant name -> one-line description, for the variants run.
        seconds_total: wall time of the whole run (seconds).
        failures: runs that stopped with an error.
        warmup_seconds: wall time of the untimed warm-up before the first timed run (`runner.WarmUp`), NaN
            when the run timed nothing (every run reused).
    """

    results: tuple[VariantResult, ...]
    machine: Machine
    settings: dict
    variant_descriptions: dict
    seconds_total: float
    failures: tuple[RunFailure, ...] = ()
    warmup_seconds: float = float("nan")

    def rows(self, variant: str) -> tuple[VariantResult, ...]:
        """The rows of one variant, in run order."""
        return tuple(r for r in self.results if r.variant == variant)


def percentile(values: np.ndarray, q: float) -> float:
    """q-th percentile of the finite values of a 1-D array (NaN when there are none)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(np.percentile(v, q)) if v.size else float("nan")
