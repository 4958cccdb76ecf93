"""Silhouettes of a tracked motion against its take: PDE and IoU per frame and camera, report images
and overlay videos, in one streaming pass over the take.

For each frame: the observed silhouette of each camera (`skintrack.cues.silhouette`, against a
background model prepared from sample frames of that camera), the model silhouette (the posed mesh
rasterised in that camera), their PDE and IoU; on chosen frames the comparison image (the paper's
Fig. 7) and the model drawn over the input (outline + skeleton); optionally the overlay of every
frame into one video per camera.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.evaluate.images import crop_box, draw_overlay, silhouette_comparison
from skintrack.evaluate.silhouette import iou, pde
from skintrack.export.motion import Motion

log = logging.getLogger(__name__)

#: Sample frames per camera used to prepare its background model.
BACKGROUND_SAMPLES = 8


def model_silhouette(vertices_world: np.ndarray, triangles: np.ndarray, camera) -> np.ndarray:
    """(H, W) bool silhouette of the mesh (vertices (V, 3) float64 world, triangles (T, 3)) in `camera`."""
    from skintrack.render.raster import rasterize
    from skintrack.render.visibility import silhouette_mask

    cam_from_world = camera.cam_from_world
    z = vertices_world @ cam_from_world[2, :3] + cam_from_world[2, 3]
    verts_px = np.column_stack([camera.project(vertices_world), z])
    return silhouette_mask(rasterize(verts_px, triangles, camera.width, camera.height))


def project_joints(joints_world: np.ndarray, camera) -> np.ndarray:
    """(B, 2) pixels of joints (B, 3) world in `camera`; NaN for joints not in front of it."""
    cam_from_world = camera.cam_from_world
    z = joints_world @ cam_from_world[2, :3] + cam_from_world[2, 3]
    uv = camera.project(joints_world)
    return np.where((z > 1e-3)[:, None], uv, np.nan)


@dataclass(frozen=True, eq=False)
class FrameImages:
    """Report images of one frame.

    Attributes:
        frame: frame index.
        comparison: per camera (h, w, 3) uint8 BGR silhouette comparison, cropped to the subject.
        overlay: per camera (h, w, 3) uint8 BGR input frame with the model's outline and skeleton,
            the same crop.
        boxes: per camera the crop (x0, y0, x1, y1) in image pixels.
        pde: (C,) float64 PDE of this frame per camera, percent.
    """

    frame: int
    comparison: tuple[np.ndarray, ...]
    overlay: tuple[np.ndarray, ...]
    boxes: tuple[tuple[int, int, int, int], ...]
    pde: np.ndarray


@dataclass(frozen=True, eq=False)
class SilhouetteMeasurement:
    """PDE and IoU of a motion measured against its take.

    Attributes:
        camera_names: (C,) the take's cameras.
        pde: (F, C) float64 percent, NaN on frames not measured (stride) or with an empty observation.
        iou: (F, C) float64, NaN likewise.
        images: report images of the chosen frames.
        videos: overlay videos written (one per camera), possibly empty.
    """

    camera_names: tuple[str, ...]
    pde: np.ndarray
    iou: np.ndarray
    images: tuple[FrameImages, ...]
    videos: tuple[Path, ...]


def _backgrounds(take, config, n: int) -> list:
    """Each camera's background model, from BACKGROUND_SAMPLES frames spread over frames [0, n).

    The samples are gathered in one sequential pass (seeking in long-GOP H.264 decodes from the
    last key frame each time, which costs far more than decoding straight through).
    """
    from skintrack.cues.silhouette import prepare_background

    picks = set(np.unique(np.linspace(0, n - 1, min(BACKGROUND_SAMPLES, n)).round().astype(int)).tolist())
    samples: list[list[np.ndarray]] = [[] for _ in take.cameras]
    for frame in take.frames(0, max(picks) + 1, masks=False):
        if frame.index in picks:
            for c, image in enumerate(frame.images):
                samples[c].append(image)
    method = config.method
    if method == "auto":
        method = "take" if take.has_masks else "chroma"
    return [prepare_background(s, config, method=method) for s in samples]


class ObservedSilhouettes:
    """Each camera's observed silhouettes, frame after frame: keyed against a background model, or
    from a person segmentation that follows the subject through the frames it is given.

    What `measure_silhouettes` (and `skintrack view`) extract the observed silhouettes with.

    Args:
        take: the opened take.
        config: `SilhouetteConfig` (the run's own: `report.run_silhouette_config`).
        n: the background models are prepared from sample frames of take frames [0, n).
    """

    def __init__(self, take, config, n: int):
        self.config = config
        self.people = None
        if config.method == "person" and not take.has_masks:
            from skintrack.cues.person import PersonSegmenter

            self.people = [PersonSegmenter(config.person) for _ in take.cameras]
            self.views = [None] * len(take.cameras)  # the last frame's PersonView per camera
            self.backgrounds = None
        else:
            self.backgrounds = _backgrounds(take, config, n)

    def mask(self, c: int, image: np.ndarray, given: np.ndarray | None) -> np.ndarray:
        """(H, W) bool observed silhouette of camera `c` in `image` ((H, W, 3) uint8 BGR), with the
        take's own mask of that frame `given` ((H, W), or None)."""
        from skintrack.cues.silhouette import silhouette

        if self.people is not None:
            self.views[c] = self.people[c](image)
            return self.views[c].mask > 0
        return silhouette(image, self.backgrounds[c], self.config, given) > 0


def measure_silhouettes(
    motion: Motion,
    model,
    take,
    image_frames: Sequence[int] = (),
    stride: int = 1,
    video_dir: Path | None = None,
    silhouette_config=None,
    on_person=None,
    progress: bool = True,
) -> SilhouetteMeasurement:
    """Measure PDE/IoU of every `stride`-th frame of `motion` against `take` (motion frame f = take frame f).

    Args:
        motion: the tracked motion.
        model: its `BodyModel` (for the mesh; motion.vertices are used when present).
        take: the opened take (`skintrack.take.take.open_take`).
        image_frames: frames to keep report images of (measured whatever the stride).
        stride: measure every stride-th frame (1: all).
        video_dir: if given, write overlay_<camera>.mp4 there for every frame.
        silhouette_config: `SilhouetteConfig` for the observed silhouettes (default: its defaults;
            `evaluate_output` gives the run's own, from its config.json).
        on_person: with person silhouettes, called with (frame index, the C `PersonView`s) for every
            measured frame (`keypoints.KeypointCollector.add`), or None.
        progress: show a progress bar (tqdm, on stderr) over the frames of the pass.
    """
    from tqdm import tqdm

    from skintrack.cues.silhouette import SilhouetteConfig

    config = silhouette_config if silhouette_config is not None else SilhouetteConfig()
    n = min(motion.n_frames, take.n_frames)
    if n < motion.n_frames:
        log.warning("the take has %d frames, the motion %d: measuring the first %d", take.n_frames,
                    motion.n_frames, n)
    cams = take.cameras
    C = len(cams)
    observed = ObservedSilhouettes(take, config, n)
    tris = np.asarray(model.rig.triangles)
    wfm = motion.world_from_model
    parents = np.asarray(model.parents)
    table = np.full((motion.n_frames, C), np.nan)
    ious = np.full((motion.n_frames, C), np.nan)
    keep = {int(f) for f in image_frames if 0 <= f < n}
    kept: list[FrameImages] = []
    videos = [Path(video_dir) / f"overlay_{cam.name}.mp4" for cam in cams] if video_dir is not None else []
    with contextlib.ExitStack() as stack:
        writers = []
        if videos:
            from skintrack.take.video import VideoWriter

            writers = [stack.enter_context(VideoWriter(v, motion.fps)) for v in videos]
        frames = stack.enter_context(tqdm(take.frames(0, n), total=n, desc="eval", unit="frame",
                                          disable=not progress, dynamic_ncols=True))
        for frame in frames:
            f = frame.index
            measure = f % stride == 0 or f in keep
            if not (measure or writers):
                continue
            verts_model = (motion.vertices[f].astype(np.float64) if motion.vertices is not None
                           else model.pose(motion.theta[f]).vertices)
            verts = verts_model @ wfm[:3, :3].T + wfm[:3, 3]
            comparisons, overlays, boxes = [], [], []
            for c, cam in enumerate(cams):
                shot = _camera_pass(frame, c, cam, verts, tris, motion.bone_heads_world[f], parents, observed,
                                    measure, f in keep, writers[c] if writers else None)
                table[f, c], ious[f, c] = shot.pde, shot.iou
                if f in keep:
                    comparisons.append(shot.comparison)
                    overlays.append(shot.overlay)
                    boxes.append(shot.box)
            if measure and on_person is not None and observed.people is not None:
                on_person(f, list(observed.views))
            if f in keep:
                kept.append(FrameImages(f, tuple(comparisons), tuple(overlays), tuple(boxes), table[f].copy()))
    return SilhouetteMeasurement(tuple(c.name for c in cams), table, ious, tuple(kept), tuple(videos))


@dataclass(frozen=True, eq=False)
class _CameraShot:
    """One camera's share of a frame's pass: PDE and IoU (NaN when not measured), and for a report
    frame the silhouette comparison, the overlay, both cropped to `box` (x0, y0, x1, y1)."""

    pde: float
    iou: float
    comparison: np.ndarray | None
    overlay: np.ndarray | None
    box: tuple | None


def _camera_pass(frame, c: int, cam, verts_world: np.ndarray, tris: np.ndarray, heads_world: np.ndarray,
                 parents: np.ndarray, observed, measure: bool, keep: bool, writer) -> _CameraShot:
    """Camera c of a take frame: the model silhouette of verts_world (V, 3) float64 against the observed
    one (when `measure`), the report images (when `keep`), the overlay written to `writer` (or None); the
    skeleton from heads_world (B, 3) float64 and parents (B,)."""
    mod = model_silhouette(verts_world, tris, cam)
    pde_c = iou_c = float("nan")
    comparison = overlay = box = None
    if measure:
        given = frame.masks[c] if frame.masks is not None else None
        obs = observed.mask(c, frame.images[c], given)
        pde_c, iou_c = pde(obs, mod), iou(obs, mod)
        if keep:
            box = crop_box(obs | mod)
            x0, y0, x1, y1 = box
            comparison = silhouette_comparison(obs[y0:y1, x0:x1], mod[y0:y1, x0:x1])
    if keep or writer is not None:
        over = draw_overlay(frame.images[c], mod, project_joints(heads_world, cam), parents)
        if keep:
            x0, y0, x1, y1 = box
            overlay = over[y0:y1, x0:x1].copy()
        if writer is not None:
            writer.write(over)
    return _CameraShot(pde_c, iou_c, comparison, overlay, box)
