"""`run_demo`: the whole pipeline on the built-in subject, with no input files.

1. A procedural motion (`synth.procedural.stepping_motion`) of the built-in subject is filmed by the
   paper's 4-camera rig (reduced image size for speed) into OUT/take, with ground truth.
2. The take is tracked from its init.json into OUT/track (motion.npz, BVH, CSV, diagnostics).
3. The result is evaluated against the ground truth (OUT/track/metrics.json, report.html).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.track.checkpoint import CHECKPOINT_NAME, frames_per_second

log = logging.getLogger(__name__)

#: Frames left out of `DemoResult.fps_steady`: on a fresh install the first frames compile the numba
#: kernels (about 6 s on 2 cores, once: they are cached on disk), which the overall figure counts.
STEADY_FROM = 3


@dataclass(frozen=True)
class DemoResult:
    """What the demo measured.

    Attributes:
        out_dir: the demo folder; frames: tracked frames; pde_mean: mean PDE (percent);
        mpjpe_mm: mean joint position error against ground truth; fps: tracking frames per second
        (the tracker's own time per frame); fps_steady: the same after the first `STEADY_FROM` frames
        (NaN for a take that short); lost_frames: frames with MPJPE > 100 mm.
    """

    out_dir: Path
    frames: int
    pde_mean: float
    mpjpe_mm: float
    lost_frames: int
    fps: float
    seconds_total: float
    fps_steady: float = float("nan")

    def speed_line(self) -> str:
        """The demo's speed figure; the steady rate beside it where the first frames were much slower
        (a fresh install compiling its kernels)."""
        line = f"tracking {self.fps:.2f} frames/s"
        if np.isfinite(self.fps_steady) and self.fps_steady > 1.2 * self.fps:
            line += (f" ({self.fps_steady:.2f} after the first {STEADY_FROM} frames, which compiled the numba "
                     "kernels: once per install)")
        return line


def run_demo(out_dir: str | Path = "skintrack_demo", seconds: float = 3.0, image_scale: float = 0.75,
             progress: bool = True) -> DemoResult:
    """Synthesise, track and evaluate a short take of the built-in subject (see the module docstring)."""
    from skintrack.evaluate.report import run_eval
    from skintrack.model.load import load_model
    from skintrack.synth.procedural import stepping_motion
    from skintrack.synth.take_writer import SynthConfig, render_take
    from skintrack.track.run import run_track

    t0 = time.perf_counter()
    out = Path(out_dir)
    take_dir, track_dir = out / "take", out / "track"
    model = load_model("builtin")
    fps = 21.0
    theta = stepping_motion(model, seconds, fps)
    config = SynthConfig(model="builtin", motion="procedural:stepping", output=str(take_dir), fps=fps,
                         image_scale=image_scale, rest_frames=5, blend_frames=10)
    log.info("filming %d frames of the built-in subject into %s", theta.shape[0], take_dir)
    synth = render_take(model, theta, config, progress=progress)
    # The demo measures: a rerun tracks again rather than resuming its own finished run (whose
    # figures, speed included, would be the earlier run's).
    previous = track_dir / CHECKPOINT_NAME
    if previous.exists():
        log.info("tracking %s again (the demo does not resume %s)", take_dir, previous)
        previous.unlink()
    else:
        log.info("tracking %s", take_dir)
    result = run_track(take_dir, "builtin", track_dir, progress=progress)
    ev = run_eval(track_dir, gt=synth.gt, measure=False)
    ck = result.frames
    joints = ev.joints
    return DemoResult(
        out_dir=out,
        frames=len(ck),
        pde_mean=float(np.nanmean(ck.pde)),
        mpjpe_mm=float(joints.per_frame.mean() * 1000.0) if joints is not None else float("nan"),
        lost_frames=int(np.sum(joints.per_frame > joints.lost_threshold)) if joints is not None else 0,
        fps=frames_per_second(ck.seconds),
        seconds_total=time.perf_counter() - t0,
        fps_steady=frames_per_second(ck.seconds, STEADY_FROM),
    )
