"""Which frames of a finished run were recovered and which still look lost, from its own records.

A tracking run writes, per frame, its PDE, correspondence counts and whether the recovery search
replaced the estimate (OUT/diagnostics.json), and the settings it ran with (OUT/config.json). A frame
*looks lost* when the tracker's own loss test (`skintrack.track.recovery.loss_reason`, with the run's
`LossConfig` for its silhouette method) still fires on its final estimate: the recovery did not find a
better pose, or the frame was never re-searched. No ground truth is used; the report and the batch
catalogue both read these flags.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

DIAGNOSTICS_FILE = "diagnostics.json"
CONFIG_FILE = "config.json"


@dataclass(frozen=True, eq=False)
class RunFrames:
    """Per-frame flags of a run.

    Attributes:
        frame_indices: (F,) int64 take frame index of each tracked frame.
        recovered: (F,) bool, the recovery search replaced the frame's estimate.
        lost: (F,) bool, the tracker's loss test still fires on the final estimate.
        reasons: (F,) why each lost frame looks lost (None where it does not).
        seconds: (F,) float64 wall time per frame.
        tracked_back: (F,) bool, the frame's pose came from the second pass (tracked backwards from a
            later well-tracked frame; diagnostics.json "second_pass"), all False where none ran.
    """

    frame_indices: np.ndarray
    recovered: np.ndarray
    lost: np.ndarray
    reasons: tuple[str | None, ...]
    seconds: np.ndarray
    tracked_back: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.tracked_back is None:
            object.__setattr__(self, "tracked_back", np.zeros(len(self.frame_indices), dtype=bool))

    def first(self, n: int) -> RunFrames:
        """The flags of the first `n` frames."""
        return RunFrames(self.frame_indices[:n], self.recovered[:n], self.lost[:n], self.reasons[:n],
                         self.seconds[:n], self.tracked_back[:n])

    @property
    def n_tracked_back(self) -> int:
        return int(np.sum(self.tracked_back))

    @property
    def n_recovered(self) -> int:
        return int(np.sum(self.recovered))

    @property
    def n_lost(self) -> int:
        return int(np.sum(self.lost))


def run_settings(out_dir: str | Path, cls, keys: tuple[str, ...], what: str):
    """The settings `cls` (a config dataclass) the run in `out_dir` tracked with, from its config.json at
    ["config"][keys...]; None, with a log line saying `what` is done instead, where the file or the
    entry is missing or unreadable."""
    from skintrack.io_utils import dataclass_from_dict

    path = Path(out_dir) / CONFIG_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))["config"]
        for key in keys:
            data = data[key]
        return dataclass_from_dict(cls, data)
    except (OSError, ValueError, KeyError, TypeError) as e:
        log.info("%s: no %s settings of the run (%s): %s", path, ".".join(keys), " ".join(str(e).split())[:120],
                 what)
        return None


def _loss_config(out_dir: Path):
    """The run's `LossConfig` for its silhouette method (config.json), or the defaults."""
    from skintrack.cues.silhouette import SilhouetteConfig
    from skintrack.track.recovery import LossConfig

    what = "judging lost frames with the defaults"
    config = run_settings(out_dir, LossConfig, ("loss",), what)
    silhouettes = run_settings(out_dir, SilhouetteConfig, ("cues", "silhouette"), what)
    if config is None or silhouettes is None:
        return LossConfig()
    return config.for_silhouettes(silhouettes.method)


def read_run_frames(out_dir: str | Path) -> RunFrames | None:
    """The recovered and lost frames of the run in `out_dir`, or None when it has no readable
    diagnostics.json (a run written by another tool, or not finished)."""
    from skintrack.track.recovery import loss_reasons

    out_dir = Path(out_dir)
    try:
        diagnostics = json.loads((out_dir / DIAGNOSTICS_FILE).read_text(encoding="utf-8"))
        per_frame = diagnostics["per_frame"]
        frames = np.array([int(r["frame"]) for r in per_frame], dtype=np.int64)
        pde = np.array([[np.nan if v is None else float(v) for v in r["pde"]] for r in per_frame], dtype=np.float64)
        n_sil = np.array([np.sum(r["n_silhouette"]) for r in per_frame], dtype=np.float64)
        recovered = np.array([bool(r.get("recovered", False)) for r in per_frame], dtype=bool)
        # (runs written before the missed parts were measured have none: NaN, never a loss)
        missed = np.array([[np.nan if v is None else float(v) for v in r.get("missed") or [None] * pde.shape[1]]
                           for r in per_frame], dtype=np.float64).reshape(pde.shape)
        seconds = np.array([float(r.get("seconds", np.nan)) for r in per_frame], dtype=np.float64)
        second = diagnostics.get("second_pass") or {}
        tracked_back = np.isin(frames, np.asarray(second.get("frames_replaced", []), dtype=np.int64))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        log.info("%s: no per-frame diagnostics (%s)", out_dir / DIAGNOSTICS_FILE, " ".join(str(e).split())[:120])
        return None
    n = len(frames)
    if n == 0:
        return RunFrames(frames, recovered, np.zeros(0, bool), (), seconds, tracked_back)
    if pde.ndim != 2:
        pde = pde.reshape(n, -1)
    reasons = loss_reasons(pde, n_sil, _loss_config(out_dir), missed)
    lost = np.array([r is not None for r in reasons], dtype=bool)
    return RunFrames(frames, recovered, lost, reasons, seconds, tracked_back)
