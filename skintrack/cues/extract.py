"""Per-frame cues of all cameras: silhouette, border map and KLT flow, cameras computed in parallel.

`CueExtractor` is fed a take's frames in order. OpenCV releases the GIL, so one thread per camera
runs the cameras concurrently. A jump in the frame index resets the flow (no tracks for that frame).
"""

from __future__ import annotations

import logging
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from skintrack.cues.border import BorderMap
from skintrack.cues.flow import FlowTracks, KltConfig, KltTracker
from skintrack.cues.person import PersonSegmenter, PersonView
from skintrack.cues.silhouette import CameraBackground, SilhouetteConfig, prepare_background, silhouette
from skintrack.errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CueConfig:
    """Configuration of all image cues.

    Attributes:
        silhouette: how silhouettes are obtained and cleaned.
        klt: KLT flow parameters.
        flow: compute KLT flow at all.
        normal_sigma_px: smoothing of the mask before the border normals, pixels.
        lookup_margin_px: margin of the nearest-border map around the silhouette, pixels (beyond it a
            query is answered from the map's closest pixel; the tracker rejects matches beyond 40 px).
        n_workers: threads running the cameras (0: min(cameras, CPUs)).
    """

    silhouette: SilhouetteConfig = field(default_factory=SilhouetteConfig)
    klt: KltConfig = field(default_factory=KltConfig)
    flow: bool = True
    normal_sigma_px: float = 1.5
    lookup_margin_px: int = 48
    n_workers: int = 0

    def __post_init__(self) -> None:
        if self.n_workers < 0:
            raise InputError(f"n_workers must be >= 0, got {self.n_workers}")


@dataclass(frozen=True, eq=False)
class CameraCues:
    """One camera's cues at one frame.

    Attributes:
        mask: (H, W) uint8 {0, 255} observed silhouette.
        border: its border map.
        flow: KLT tracks from the previous frame to this one, None on the first frame fed (or after a
            jump) or with flow off.
        person: the person segmentation's result (mask and body keypoints) with the "person" method,
            else None.
        klt_points: (K, 2) float32 the KLT points live after this frame (the next frame's tracks start
            there; a checkpoint keeps them), None with flow off.
        person_state: the person segmenter's state after this frame (`PersonSegmenter.state`; a checkpoint
            keeps it), None without the "person" method.
    """

    mask: np.ndarray
    border: BorderMap
    flow: FlowTracks | None
    person: PersonView | None = None
    klt_points: np.ndarray | None = None
    person_state: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class FrameCues:
    """All cameras' cues at take frame `index`, in the take's camera order."""

    index: int
    cameras: tuple[CameraCues, ...]


class CueExtractor:
    """Computes `FrameCues` for consecutive frames of a take with C cameras.

    Args:
        config: cue configuration.
        n_cameras: C.
        backgrounds: one `CameraBackground` per camera; None to call `prepare` (or to let the first
            frame fed estimate the chroma keys from itself).
    """

    def __init__(self, config: CueConfig, n_cameras: int, backgrounds: Sequence[CameraBackground] | None = None):
        if n_cameras < 1:
            raise InputError(f"n_cameras must be >= 1, got {n_cameras}")
        if backgrounds is not None and len(backgrounds) != n_cameras:
            raise InputError(f"got {len(backgrounds)} camera backgrounds for {n_cameras} cameras")
        self.config = config
        self.n_cameras = n_cameras
        self.backgrounds: tuple[CameraBackground, ...] | None = None if backgrounds is None else tuple(backgrounds)
        self._trackers = [KltTracker(config.klt) for _ in range(n_cameras)]
        self._people = ([PersonSegmenter(config.silhouette.person) for _ in range(n_cameras)]
                        if config.silhouette.method == "person" else None)
        self._last_index: int | None = None
        workers = config.n_workers or min(n_cameras, os.cpu_count() or 1)
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="cues")

    def prepare(
        self, samples_bgr: Sequence[Sequence[np.ndarray]], plates_bgr: Sequence[np.ndarray | None] | None = None
    ) -> tuple[CameraBackground, ...]:
        """Resolve every camera's background (chroma key, plate, static matte) from sample frames.

        Args:
            samples_bgr: per camera, (H, W, 3) uint8 BGR sample frames, best spread over the take.
            plates_bgr: per camera, an (H, W, 3) uint8 BGR image of the empty studio or None.
        """
        if len(samples_bgr) != self.n_cameras:
            raise InputError(f"got samples for {len(samples_bgr)} cameras, expected {self.n_cameras}")
        plates = [None] * self.n_cameras if plates_bgr is None else list(plates_bgr)
        if len(plates) != self.n_cameras:
            raise InputError(f"got {len(plates)} plates for {self.n_cameras} cameras")
        method = None if self.config.silhouette.method != "auto" else "chroma"
        jobs = [
            self._pool.submit(prepare_background, list(s), self.config.silhouette, p, method)
            for s, p in zip(samples_bgr, plates)
        ]
        self.backgrounds = tuple(j.result() for j in jobs)
        return self.backgrounds

    def restore_flow(self, points: Sequence[np.ndarray]) -> None:
        """Give every camera's KLT tracker the points it had after the frame just processed
        (`CameraCues.klt_points` of an earlier run at that frame): a resumed run then tracks the next
        frame exactly as the uninterrupted run did."""
        if len(points) != self.n_cameras:
            raise InputError(f"got KLT points for {len(points)} cameras, expected {self.n_cameras}")
        for tracker, p in zip(self._trackers, points):
            tracker.restore(p)

    def restore_people(self, states: Sequence[np.ndarray]) -> None:
        """Give every camera's person segmenter the state it had after the frame just processed
        (`CameraCues.person_state` of an earlier run at that frame), as `restore_flow` does for the tracks."""
        if self._people is None:
            return
        if len(states) != self.n_cameras:
            raise InputError(f"got person states for {len(states)} cameras, expected {self.n_cameras}")
        for person, st in zip(self._people, states):
            person.restore(st)

    def close(self) -> None:
        self._pool.shutdown(wait=True)

    def __enter__(self) -> "CueExtractor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def process(
        self, index: int, images_bgr: Sequence[np.ndarray], masks: Sequence[np.ndarray | None] | None = None,
        guides: Sequence | None = None,
    ) -> FrameCues:
        """Cues of one frame.

        Args:
            index: take frame index; flow is computed from the previous call's image when the two
                frames are adjacent (index one after it, or one before it).
            images_bgr: C images (H, W, 3) uint8 BGR, in camera order.
            masks: C take masks ((H, W) bool/uint8, or None per camera), or None.
            guides: with person silhouettes, where each camera should find the subject (C
                `person.PersonGuide`s, or None per camera), or None.
        """
        if len(images_bgr) != self.n_cameras:
            raise InputError(f"frame {index} has {len(images_bgr)} images, expected {self.n_cameras}")
        masks = [None] * self.n_cameras if masks is None else list(masks)
        if len(masks) != self.n_cameras:
            raise InputError(f"frame {index} has {len(masks)} masks, expected {self.n_cameras}")
        needs_background = self.config.silhouette.method not in ("take", "person") and any(m is None for m in masks)
        if self.backgrounds is None and needs_background:
            log.info("no sample frames given: estimating the chroma keys from frame %d alone", index)
            self.prepare([[im] for im in images_bgr])
        # Adjacent either way: the second pass (`track/second_pass.py`) steps backwards.
        consecutive = self._last_index is not None and abs(index - self._last_index) == 1
        if not consecutive and self._last_index is not None:
            log.debug("frame %d is not next to %d: flow restarts", index, self._last_index)
        if not consecutive:
            for t in self._trackers:
                t.reset()
            for p in self._people or ():
                p.reset()
        self._last_index = index
        backgrounds = self.backgrounds or tuple(CameraBackground(None, None, None) for _ in range(self.n_cameras))
        guides = [None] * self.n_cameras if guides is None else list(guides)
        jobs = [
            self._pool.submit(self._camera, c, images_bgr[c], backgrounds[c], masks[c], guides[c])
            for c in range(self.n_cameras)
        ]
        return FrameCues(index=index, cameras=tuple(j.result() for j in jobs))

    def _camera(
        self, c: int, image_bgr: np.ndarray, background: CameraBackground, given: np.ndarray | None, guide=None
    ) -> CameraCues:
        cfg = self.config
        person = state = None
        if self._people is not None and given is None:
            person = self._people[c](image_bgr, guide)
            state = self._people[c].state()
            mask = person.mask
        else:
            mask = silhouette(image_bgr, background, cfg.silhouette, given)
        border = BorderMap.from_mask(mask, cfg.normal_sigma_px, cfg.lookup_margin_px)
        flow = points = None
        if cfg.flow:
            flow = self._trackers[c].step(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY), mask)
            points = self._trackers[c].points
        return CameraCues(mask=mask, border=border, flow=flow, person=person, klt_points=points, person_state=state)
