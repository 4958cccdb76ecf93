"""Resumable tracking state: the finished frames, saved atomically after every frame (every second,
once a run has more than `tracker.CHECKPOINT_EVERY_FRAME_UP_TO`).

A run is identified by a fingerprint of everything that determines its finished frames (the resolved
configuration, the take, model, spec, first frame and initial placement; not the last frame). Re-running with the same arguments
finds `OUT/checkpoint.npz` with the same fingerprint and continues after its last finished frame;
a different fingerprint is refused rather than mixed in. The file is replaced atomically, so a run
killed at any point leaves either the previous or the new checkpoint, never a half-written one.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.errors import InputError
from skintrack.io_utils import save_npz_atomic

CHECKPOINT_NAME = "checkpoint.npz"
#: Where a frame's time goes (`Checkpoint.stage_seconds`' columns). decode and cues run in the prefetch
#: thread, a frame ahead of the rest, on the other core; wait is the solving thread's wait for them.
STAGES = ("decode", "cues", "wait", "flow_match", "solve", "render", "recovery")


def frames_per_second(seconds: np.ndarray, skip: int = 0) -> float:
    """Frames per second of per-frame wall times `seconds` (F,) float64 (`Checkpoint.seconds`), leaving
    out the first `skip` frames; NaN when none is left."""
    kept = np.asarray(seconds, dtype=np.float64)[skip:]
    return float(len(kept) / max(float(np.sum(kept)), 1e-9)) if len(kept) else float("nan")


def finished_frames(out_dir: str | Path) -> int:
    """Frames finished in `out_dir`'s checkpoint, read without checking its fingerprint; 0 where there
    is none yet or it cannot be read (a monitor of a running or killed run: the batch, its tests)."""
    try:
        with np.load(Path(out_dir) / CHECKPOINT_NAME, allow_pickle=False) as z:
            return int(z["frame_indices"].shape[0])
    except (OSError, KeyError, ValueError, EOFError):
        return 0


def fingerprint(resolved: dict) -> str:
    """sha256 of the JSON of `resolved` (keys sorted)."""
    return hashlib.sha256(json.dumps(resolved, sort_keys=True, default=str).encode()).hexdigest()


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """Finished frames of a run.

    Attributes:
        fingerprint: the run's fingerprint.
        frame_indices: (k,) int64 take frame index of each finished frame, consecutive.
        theta: (k, D) float64 poses; pde: (k, C) float64 percent.
        iterations: (k,) int64; cost: (k,) float64; n_flow, n_silhouette: (k, C) int64.
        seconds: (k,) float64 wall time per frame.
        recovered: (k,) bool, the frame looked lost and the recovery search replaced its estimate.
        stage_seconds: (k, len(STAGES)) float64 each frame's seconds per stage (`STAGES`), NaN where not
            measured (a checkpoint written before they were).
        flow_points: per camera, (K_c, 2) float32 the KLT points live after the last finished frame, or
            None (flow off, or a checkpoint written before they were kept): with them a resumed run
            tracks the next frame as the uninterrupted run did.
        person_states: (C, S) float64 each camera's person segmenter state after the last finished frame
            (`PersonSegmenter.state`), or None (no person silhouettes, or an older checkpoint).
        missed: (k, C) float64 each frame's missed parts (percent, `views.missed_parts`), NaN where not
            measured (a checkpoint written before they were).
    """

    fingerprint: str
    frame_indices: np.ndarray
    theta: np.ndarray
    pde: np.ndarray
    iterations: np.ndarray
    cost: np.ndarray
    n_flow: np.ndarray
    n_silhouette: np.ndarray
    seconds: np.ndarray
    recovered: np.ndarray
    flow_points: tuple[np.ndarray, ...] | None = None
    stage_seconds: np.ndarray | None = None
    person_states: np.ndarray | None = None
    missed: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.stage_seconds is None:
            object.__setattr__(self, "stage_seconds", np.full((len(self.frame_indices), len(STAGES)), np.nan))
        if self.missed is None:
            object.__setattr__(self, "missed", np.full(np.shape(self.pde), np.nan))

    @staticmethod
    def empty(fp: str, n_dofs: int, n_cameras: int) -> "Checkpoint":
        return Checkpoint(fp, np.zeros(0, np.int64), np.zeros((0, n_dofs)), np.zeros((0, n_cameras)),
                          np.zeros(0, np.int64), np.zeros(0), np.zeros((0, n_cameras), np.int64),
                          np.zeros((0, n_cameras), np.int64), np.zeros(0), np.zeros(0, bool))

    def __len__(self) -> int:
        return int(self.frame_indices.shape[0])

    def appended(self, frame_index: int, theta, pde, iterations, cost, n_flow, n_silhouette, seconds,
                 recovered: bool = False, flow_points=None, stages: dict | None = None, person_states=None,
                 missed=None):
        """A new checkpoint with one more finished frame (`flow_points`: its cameras' KLT points after it;
        `stages`: its seconds by stage name, `STAGES`; `person_states`: its cameras' person segmenter
        states after it; `missed`: (C,) its missed parts, or None: not measured)."""
        missed_row = np.full(self.pde.shape[1], np.nan) if missed is None else np.asarray(missed, dtype=np.float64)
        row = np.array([np.nan if stages is None else float(stages.get(name, 0.0)) for name in STAGES])
        return Checkpoint(
            self.fingerprint,
            np.append(self.frame_indices, frame_index),
            np.vstack([self.theta, np.asarray(theta)[None]]),
            np.vstack([self.pde, np.asarray(pde, dtype=np.float64)[None]]),
            np.append(self.iterations, iterations),
            np.append(self.cost, cost),
            np.vstack([self.n_flow, np.asarray(n_flow, dtype=np.int64)[None]]),
            np.vstack([self.n_silhouette, np.asarray(n_silhouette, dtype=np.int64)[None]]),
            np.append(self.seconds, seconds),
            np.append(self.recovered, bool(recovered)),
            None if flow_points is None else tuple(np.asarray(p, np.float32).reshape(-1, 2) for p in flow_points),
            np.vstack([self.stage_seconds, row[None]]),
            None if person_states is None else np.asarray(person_states, dtype=np.float64),
            np.vstack([self.missed, missed_row[None]]),
        )

    def first(self, n: int) -> "Checkpoint":
        """The checkpoint of the first `n` finished frames."""
        return Checkpoint(self.fingerprint, self.frame_indices[:n], self.theta[:n], self.pde[:n],
                          self.iterations[:n], self.cost[:n], self.n_flow[:n], self.n_silhouette[:n],
                          self.seconds[:n], self.recovered[:n],
                          self.flow_points if n >= len(self) else None,  # the points of frame n-1 are gone
                          self.stage_seconds[:n], self.person_states if n >= len(self) else None,
                          self.missed[:n])

    def save(self, out_dir: Path) -> None:
        flow = {}
        if self.flow_points is not None:
            k = max((len(p) for p in self.flow_points), default=0)
            padded = np.full((len(self.flow_points), k, 2), np.nan, np.float32)
            for c, p in enumerate(self.flow_points):
                padded[c, :len(p)] = p
            flow = {"flow_points": padded, "flow_counts": np.array([len(p) for p in self.flow_points], np.int64)}
        if self.person_states is not None:
            flow["person_states"] = self.person_states
        save_npz_atomic(
            Path(out_dir) / CHECKPOINT_NAME,
            fingerprint=np.array(self.fingerprint),
            frame_indices=self.frame_indices,
            theta=self.theta,
            pde=self.pde,
            iterations=self.iterations,
            cost=self.cost,
            n_flow=self.n_flow,
            n_silhouette=self.n_silhouette,
            seconds=self.seconds,
            recovered=self.recovered,
            stage_seconds=self.stage_seconds,
            missed=self.missed,
            **flow,
        )


def load_checkpoint(out_dir: Path, fp: str) -> Checkpoint | None:
    """The checkpoint in `out_dir` if there is one with fingerprint `fp`; None if there is none.

    Raises InputError when `out_dir` holds the checkpoint of a different run.
    """
    path = Path(out_dir) / CHECKPOINT_NAME
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            flow = None
            if "flow_points" in z.files:
                points, counts = z["flow_points"], z["flow_counts"]
                flow = tuple(points[c, :int(n)] for c, n in enumerate(counts))
            stages = z["stage_seconds"] if "stage_seconds" in z.files else None
            if stages is not None and stages.shape != (len(z["frame_indices"]), len(STAGES)):
                stages = None  # another version's stages
            people = z["person_states"] if "person_states" in z.files else None
            missed = z["missed"] if "missed" in z.files else None
            if missed is not None and missed.shape != z["pde"].shape:
                missed = None
            ck = Checkpoint(str(z["fingerprint"]), z["frame_indices"], z["theta"], z["pde"], z["iterations"],
                            z["cost"], z["n_flow"], z["n_silhouette"], z["seconds"], z["recovered"], flow, stages,
                            people, missed)
    except (OSError, KeyError, ValueError) as e:
        raise InputError(f"unreadable checkpoint ({e}); delete it to start over", path) from None
    if ck.fingerprint != fp:
        raise InputError(
            "holds a run with other arguments; use another output folder, or delete it to start over", path
        )
    return ck
