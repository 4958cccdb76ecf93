"""The second pass: stretches the forward pass lost, tracked backwards from the next well-tracked frame.

The forward pass (`tracker.track`) can lose the subject in a fast movement and find it again some frames
later; the recovery re-searches each lost frame only near the poses before it. Where frames still look
lost on their final estimates (`recovery.loss_reasons`: the tracker's own loss test, no ground truth),
the second pass starts from the first well-tracked frame after the stretch and tracks backwards through
it and `SecondPassConfig.margin` frames before it, with the forward pass's frame step (`step_frame`:
flow from frame t+1 to t, the prediction from the two frames after, solve, recovery). The stretch then
keeps the forward poses up to one frame and the backward ones from it on, where that makes the summed
mean PDE of its frames lowest (`switch_frame`; the images judge, never the ground truth).

It depends only on the forward pass's frames and the images, so a resumed run repeats it exactly; the
checkpoint holds the forward pass, and the outputs the merged one.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass

import numpy as np

from skintrack.errors import InputError
from skintrack.track.checkpoint import Checkpoint
from skintrack.track.recovery import loss_reasons

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SecondPassConfig:
    """When and how far the second pass tracks backwards.

    Attributes:
        enabled: run it where the forward pass left frames that look lost (nothing is done otherwise).
        margin: frames tracked backwards before a stretch's first lost frame (where the forward pass
            may already have drifted before the loss test fired).
        max_frames: most frames one backward run holds decoded (memory: 4 cameras of 1034x778 are about
            10 MB a frame); a longer stretch is tracked back from its end that far only.
    """

    enabled: bool = True
    margin: int = 10
    max_frames: int = 60

    def __post_init__(self) -> None:
        if int(self.margin) < 0 or int(self.max_frames) < 2:
            raise InputError(f"second pass margin must be >= 0 and max_frames >= 2, got {self.margin}, "
                             f"{self.max_frames}")


@dataclass(frozen=True)
class Stretch:
    """Take frames `first`..`last` (inclusive) tracked backwards from frame `origin` (> last, well tracked)."""

    first: int
    last: int
    origin: int


@dataclass(frozen=True, eq=False)
class SecondPassResult:
    """The merged frames and what the pass did.

    Attributes:
        checkpoint: the forward pass's frames with the poses the second pass won (and its time added).
        stretches: the backward runs.
        replaced: (R,) int64 take frames whose pose now comes from the second pass.
        lost_before, lost_after: frames that look lost before and after it.
        seconds: wall time of the pass.
    """

    checkpoint: Checkpoint
    stretches: tuple[Stretch, ...]
    replaced: np.ndarray
    lost_before: int
    lost_after: int
    seconds: float

    def summary(self) -> dict:
        """The pass as diagnostics.json records it."""
        return {"stretches": [[s.first, s.last, s.origin] for s in self.stretches],
                "frames_replaced": self.replaced.tolist(), "lost_before": self.lost_before,
                "lost_after": self.lost_after, "seconds": round(self.seconds, 3)}


def lost_flags(ck: Checkpoint, loss) -> np.ndarray:
    """(k,) bool: each finished frame still looks lost on its final estimate (`LossConfig` `loss`)."""
    return np.array([r is not None for r in loss_reasons(ck.pde, ck.n_silhouette.sum(axis=1), loss, ck.missed)],
                    dtype=bool)


def lost_stretches(frame_indices: np.ndarray, lost: np.ndarray, margin: int, max_frames: int) -> list[Stretch]:
    """The backward runs for frames that look lost: each maximal run of lost frames, from the first
    frame after it that does not look lost, back through `margin` more frames (not before the run's
    first frame, nor into the previous stretch), at most `max_frames` frames held (origin included).

    Args:
        frame_indices: (k,) int64 consecutive take frames of the run; lost: (k,) bool.
    Returns:
        Stretches in frame order; none for lost frames at the end (no well-tracked frame after them).
    """
    lost = np.asarray(lost, dtype=bool)
    out: list[Stretch] = []
    floor = 0  # row before which a stretch may not reach (the previous stretch's origin)
    i = 0
    while i < len(lost):
        if not lost[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(lost) and lost[j + 1]:
            j += 1
        if j + 1 >= len(lost):
            break  # lost to the end: nothing to start from
        origin = j + 1
        first = max(i - int(margin), floor, origin - (int(max_frames) - 1))
        out.append(Stretch(int(frame_indices[first]), int(frame_indices[j]), int(frame_indices[origin])))
        floor = origin
        i = origin
    return out


def second_pass(take, run, ck: Checkpoint, extractor, lost: np.ndarray | None = None) -> SecondPassResult:
    """Track backwards over the stretches `ck` (the forward pass) lost and keep the better pose per frame.

    Args:
        take: the opened take; run: the forward pass's `tracker.FrameStep`; extractor: a `CueExtractor`
            for the run's cameras (its flow restarts where frames are not adjacent).
        lost: `lost_flags(ck, run.loss)` where the caller has them already.
    """
    t0 = time.perf_counter()
    lost = lost_flags(ck, run.loss) if lost is None else np.asarray(lost, dtype=bool)
    stretches = lost_stretches(ck.frame_indices, lost, run.config.second_pass.margin,
                               run.config.second_pass.max_frames)
    merged, replaced = ck, []
    for stretch in stretches:
        backward = _track_back(take, run, ck, stretch, extractor)
        merged, won = _merge(merged, backward)
        replaced.extend(won)
        log.info("second pass: frames %d-%d tracked back from frame %d: %d of %d poses kept (mean PDE %.1f%% -> "
                 "%.1f%% over them)", stretch.first, stretch.last, stretch.origin, len(won), len(backward),
                 _mean_pde(ck, backward), _mean_pde(merged, backward))
    lost_after = int(np.sum(lost_flags(merged, run.loss)))
    if stretches:
        log.info("second pass: %d frames looked lost before it, %d after (%.1f s)", int(np.sum(lost)), lost_after,
                 time.perf_counter() - t0)
    return SecondPassResult(merged, tuple(stretches), np.array(sorted(replaced), dtype=np.int64), int(np.sum(lost)),
                            lost_after, time.perf_counter() - t0)


def _rows(ck: Checkpoint, frames) -> np.ndarray:
    return np.searchsorted(ck.frame_indices, np.asarray(frames))


def _mean_pde(ck: Checkpoint, backward: Checkpoint) -> float:
    with np.errstate(all="ignore"):
        return float(np.nanmean(ck.pde[_rows(ck, backward.frame_indices)]))


def _track_back(take, run, ck: Checkpoint, stretch: Stretch, extractor) -> Checkpoint:
    """Frames stretch.last down to stretch.first stepped backwards from the forward pose at stretch.origin:
    a `Checkpoint` of those frames in the order stepped (its first rows, the forward frames from the
    origin on, reversed, are the history the prediction and the loss test read, and are dropped)."""
    from skintrack.cues.from_take import masks_are_silhouettes
    from skintrack.track.tracker import _box, _consistent, frame_cues, step_frame

    scene, config = run.scene, run.config
    frames = {tf.index: tf for tf in take.frames(stretch.first, stretch.origin + 1,
                                                    masks=masks_are_silhouettes(take, config.cues))}
    o = int(_rows(ck, [stretch.origin])[0])
    history_rows = list(range(min(len(ck) - 1, o + run.loss.window), o - 1, -1))  # ..., origin + 1, origin
    history = _subset(ck, history_rows)
    backward_run = dataclasses.replace(run, start=stretch.origin)  # no first-frame solve on the way
    theta = ck.theta[o]
    views = scene.views(theta)

    def cues_of(index: int, theta_guide: np.ndarray):
        cues = frame_cues(run, extractor, frames[index], theta_guide)
        if config.consistent_silhouettes:
            cues = _consistent(cues, scene.cameras, _box(scene, theta_guide), config)
        return cues

    cues_of(stretch.origin, theta)  # its image starts the flow
    for index in range(stretch.origin - 1, stretch.first - 1, -1):
        t = time.perf_counter()
        stages: dict = {}
        cues = cues_of(index, theta)
        record = step_frame(backward_run, history, index, cues, views, theta, stages)
        sol = record.solution
        history = history.appended(index, sol.theta, record.pde, sol.iterations, sol.cost, sol.n_flow,
                                   sol.n_silhouette, time.perf_counter() - t, record.recovered, stages=stages,
                                   missed=record.missed)
        views, theta = record.views, sol.theta
    return _subset(history, list(range(len(history_rows), len(history))))


def _subset(ck: Checkpoint, rows) -> Checkpoint:
    rows = np.asarray(rows, dtype=np.int64)
    return Checkpoint(ck.fingerprint, ck.frame_indices[rows], ck.theta[rows], ck.pde[rows], ck.iterations[rows],
                      ck.cost[rows], ck.n_flow[rows], ck.n_silhouette[rows], ck.seconds[rows], ck.recovered[rows],
                      None, ck.stage_seconds[rows], None, ck.missed[rows])


def switch_frame(forward_pde: np.ndarray, backward_pde: np.ndarray) -> int:
    """Where a stretch changes from the forward poses to the backward ones: the k (0 <= k <= n) that
    minimises the summed mean PDE of forward frames [0, k) and backward frames [k, n), the latest on a
    tie (the forward pose kept). One change, not a choice per frame: each pass is a continuous track,
    and poses taken alternately from the two would jump between them.

    Args:
        forward_pde, backward_pde: (n,) float64 mean PDE (percent) of the stretch's frames in frame order,
            +inf where a frame has none.
    """
    f = np.asarray(forward_pde, dtype=np.float64)
    b = np.asarray(backward_pde, dtype=np.float64)
    cost = np.concatenate([[0.0], np.cumsum(f)]) + np.concatenate([np.cumsum(b[::-1])[::-1], [0.0]])
    cost = np.where(np.isfinite(cost), cost, np.inf)
    return int(np.flatnonzero(cost == cost.min())[-1]) if np.any(np.isfinite(cost)) else len(f)


def _frame_means(pde: np.ndarray) -> np.ndarray:
    """(n,) mean over the cameras of (n, C) PDE, +inf for a frame no camera measured."""
    with np.errstate(all="ignore"):
        return np.array([np.nanmean(r) if np.any(np.isfinite(r)) else np.inf for r in pde])


def _merge(ck: Checkpoint, backward: Checkpoint) -> tuple[Checkpoint, list[int]]:
    """`ck` with the frames of `backward` from its `switch_frame` on taken from it, and every backward
    frame's seconds added (the pass's time counts); and the frames taken."""
    order = np.argsort(backward.frame_indices)
    backward = _subset(backward, order)  # frame order
    rows = _rows(ck, backward.frame_indices)
    win = np.arange(len(rows)) >= switch_frame(_frame_means(ck.pde[rows]), _frame_means(backward.pde))
    out = {f.name: getattr(ck, f.name) for f in dataclasses.fields(ck)}
    for name in ("theta", "pde", "iterations", "cost", "n_flow", "n_silhouette", "recovered", "missed"):
        column = np.array(out[name], copy=True)
        column[rows[win]] = getattr(backward, name)[win]
        out[name] = column
    seconds = np.array(ck.seconds, copy=True)
    seconds[rows] += backward.seconds
    out["seconds"] = seconds
    return Checkpoint(**out), [int(f) for f in backward.frame_indices[win]]
