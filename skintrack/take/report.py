"""Human-readable take summary (`skintrack take info`) and a full decoding check (`skintrack take check`)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.errors import InputError
from skintrack.take.take import Take, open_take

log = logging.getLogger(__name__)


def describe_take(take: Take) -> str:
    """Multi-line summary: cameras, resolution, fps, frames, focal lengths, camera centres in the world frame."""
    fps = "unknown" if take.fps is None else f"{take.fps:g}"
    duration = "" if take.fps is None else f" ({take.n_frames / take.fps:.2f} s)"
    if take.layout.manifest is not None:
        source = take.layout.manifest.name
    elif take.layout.calibration.is_file():
        source = f"Pose2Sim project, {take.layout.calibration.relative_to(take.path)}"
    else:
        source = "EasyMocap layout"
    lines = [
        f"take {take.path} ({source})",
        f"cameras {len(take.cameras)}, fps {fps}, frames {take.n_frames}{duration}, masks {'yes' if take.has_masks else 'no'}",
        "camera  size        fx       fy       cx       cy     dist  centre_world [m]        frames from",
    ]
    for cam, files in zip(take.cameras, take.layout.cameras):
        fx, fy = cam.focal
        c = cam.center_world
        where = files.video if files.video is not None else files.images
        rel = where.relative_to(take.path) if where.is_relative_to(take.path) else where
        offset = f" +{files.frame_offset}" if files.frame_offset else ""
        lines.append(
            f"{cam.name:7s} {cam.width:4d}x{cam.height:<5d} {fx:8.2f} {fy:8.2f} {cam.K[0, 2]:8.2f} {cam.K[1, 2]:8.2f} "
            f"{'yes' if np.any(cam.dist) else 'no':>5s}  [{c[0]:6.3f} {c[1]:6.3f} {c[2]:6.3f}]  {rel}{offset}"
        )
    if take.init is not None:
        t = take.init.world_from_model[:3, 3]
        lines.append(f"init: subject in {take.init.pose} pose at frame 0, model origin at [{t[0]:.3f} {t[1]:.3f} {t[2]:.3f}] m")
    else:
        lines.append("init: none (no init.json)")
    return "\n".join(lines)


@dataclass(frozen=True)
class CheckResult:
    """Outcome of `check_take`.

    Attributes:
        path: the take folder.
        problems: one line per problem found (empty when the take is fine).
        n_frames: frames the take should have (0 if it could not be opened).
        n_decoded: frames decoded (all cameras) before the check ended.
    """

    path: Path
    problems: tuple[str, ...]
    n_frames: int
    n_decoded: int

    @property
    def ok(self) -> bool:
        return not self.problems


def check_take(path: str | Path, truncate: bool = False) -> CheckResult:
    """Open the take and decode every frame of every camera, collecting problems instead of stopping at the first."""
    problems: list[str] = []
    try:
        take = open_take(path, truncate=truncate)
    except InputError as e:
        return CheckResult(Path(path), (str(e),), 0, 0)

    def report(message: str) -> None:
        log.warning("%s", message)
        problems.append(message)

    n_decoded = 0
    try:
        for frame in take.frames(on_problem=report):
            n_decoded += 1
    except InputError as e:
        problems.append(str(e))
    if n_decoded != take.n_frames and not problems:
        problems.append(f"{take.path}: decoded {n_decoded} of {take.n_frames} frames")
    return CheckResult(take.path, tuple(problems), take.n_frames, n_decoded)
