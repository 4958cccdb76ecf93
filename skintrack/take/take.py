"""`open_take`: a multi-view take as calibrated cameras plus synchronised, streamed frames.

`Take.frames(start, stop)` yields one `TakeFrame` per frame index with every camera's image (and mask),
decoding the cameras in parallel (one thread per camera; FFmpeg's own threads only when the cameras are
decoded in the calling thread) through bounded queues, so memory stays at a few frames per camera
whatever the take's length. `Take.sample_images` reads frames spread over the take (backgrounds).
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from skintrack.camera.calibration import read_calibration
from skintrack.camera.camera import Camera
from skintrack.errors import InputError
from skintrack.take.images import image_size, list_images, read_images, read_masks
from skintrack.take.init import Placement, read_init
from skintrack.take.layout import CameraFiles, TakeLayout, read_layout
from skintrack.take.video import VideoInfo, decode_nearest, decode_video, probe_video

log = logging.getLogger(__name__)

#: Frames buffered per camera between its decoding thread and the consumer.
QUEUE_DEPTH = 3
#: Relative disagreement between the cameras' frame rates that raises an error.
FPS_RTOL = 1e-3
#: Largest relative difference, per axis, between a camera's images and its calibration's image size
#: that is taken as the calibrated image resized (a warning) rather than refused: 1080 x 1920 videos
#: of a 1088 x 1920 calibration (Pose2Sim's demo) differ by 0.7 %.
SIZE_MISMATCH_RTOL = 0.03
#: Largest median grey level (0-255) of a padding bar (`padding_bars`); the demo's black bars: 1-4.
PAD_DARK = 16

Problem = Callable[[str], None]


@dataclass(frozen=True, eq=False)
class TakeFrame:
    """All cameras at one frame index.

    Attributes:
        index: take frame index (0-based, after per-camera offsets).
        images: per camera, (H, W, 3) uint8 BGR, in `Take.cameras` order.
        masks: per camera, (H, W) bool (True on the subject) or None for a camera without masks;
            None when no camera has masks.
    """

    index: int
    images: tuple[np.ndarray, ...]
    masks: tuple[np.ndarray | None, ...] | None


@dataclass(frozen=True)
class _Source:
    """One camera's frames: a probed video or a list of image files, optional mask files, and offset."""

    files: CameraFiles
    video: VideoInfo | None
    images: tuple[Path, ...] | None
    masks: tuple[Path, ...] | None
    width: int
    height: int
    n_file_frames: int
    #: (width, height) the images and masks are resized to (the take's working size), or None.
    out_size: tuple[int, int] | None = None

    @property
    def where(self) -> Path:
        return self.files.video if self.files.video is not None else self.files.images

    def first_image(self) -> np.ndarray:
        """The file's first frame, (H, W, 3) uint8 BGR at its own size (decoded on demand)."""
        if self.video is not None:
            return decode_nearest(self.video, [0])[0]
        return next(read_images(self.images, 0, 1))[1]

    def frames(self, start: int, stop: int, on_problem: Problem, threads: bool,
               with_masks: bool = True, only: frozenset[int] | None = None) -> Iterator[tuple]:
        """(image, mask|None) for take frames [start, stop) (masks read only when `with_masks`); with
        `only`, a video's frames outside it are decoded but not converted: (None, mask|None)."""
        off = self.files.frame_offset
        if self.video is not None:
            keep = None if only is None else frozenset(i + off for i in only)
            images = decode_video(self.video, start + off, stop + off, on_problem, threads, keep, self.out_size)
        else:
            images = read_images(self.images, start + off, stop + off, on_problem)
        masks = (read_masks(self.masks, start + off, stop + off, on_problem)
                 if self.masks is not None and with_masks else None)
        for _, image in images:
            if image is not None:
                image = self.fitted(image)
            mask = None
            if masks is not None:
                _, mask = next(masks)
                if mask.shape != (self.height, self.width):
                    raise InputError(f"mask is {mask.shape[1]}x{mask.shape[0]}, expected {self.width}x{self.height}",
                                     self.files.masks)
                if self.out_size is not None:
                    mask = cv2.resize(mask.astype(np.uint8), self.out_size, interpolation=cv2.INTER_AREA) > 0
            yield image, mask

    def fitted(self, image: np.ndarray) -> np.ndarray:
        """`image` ((H, W, 3) uint8) at the size the take reads this camera at: a video's frame decoded at
        the working size as it is, a frame of the camera's own size resized to the working size (area
        interpolation) where there is one; any other size is an InputError naming the file."""
        size = image.shape[1::-1]
        if self.video is not None and self.out_size is not None and size == self.out_size:
            return image
        if size != (self.width, self.height):
            raise InputError(f"frame is {size[0]}x{size[1]}, expected {self.width}x{self.height}", self.where)
        return image if self.out_size is None else cv2.resize(image, self.out_size, interpolation=cv2.INTER_AREA)


class Take:
    """An opened take (use `open_take`). Holds no decoded frames; `frames` streams them.

    Attributes:
        path: the take folder.
        cameras: calibrated cameras (metres, cam_from_world), in calibration order.
        fps: frames per second (take.json, else the videos' rate; None for image sequences without it).
        n_frames: number of synchronised frames (the common length when opened with truncate=True).
        init: the subject's placement at frame 0 (init.json), or None.
        layout: the files the take was read from.
        calibrated_cameras: the cameras as the calibration gives them, before any principal points were
            moved (`shifted`); the same as `cameras` otherwise.
    """

    def __init__(self, path: Path, cameras: tuple[Camera, ...], fps: float | None, n_frames: int,
                 init: Placement | None, layout: TakeLayout, sources: tuple[_Source, ...],
                 calibrated_cameras: tuple[Camera, ...] | None = None):
        self.path = path
        self.cameras = cameras
        self.fps = fps
        self.n_frames = n_frames
        self.init = init
        self.layout = layout
        self._sources = sources
        self.calibrated_cameras = cameras if calibrated_cameras is None else calibrated_cameras

    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)

    @property
    def source_sizes(self) -> tuple[tuple[int, int], ...]:
        """(width, height) of each camera's files (videos or images), before any working size."""
        return tuple((s.width, s.height) for s in self._sources)

    def shifted(self, offsets_px: dict[str, tuple[float, float]]) -> "Take":
        """This take with the named cameras' principal points moved by (du, dv), given in pixels of the
        camera's files (scaled to the working size where the take is read at one; `Camera.shifted`).
        Cameras not named stay as they are."""
        unknown = set(offsets_px) - set(self.camera_names)
        if unknown:
            raise InputError(f"camera offsets for cameras the take does not have: {', '.join(sorted(unknown))}",
                             self.path)
        cameras = []
        for cam, src in zip(self.cameras, self._sources):
            du, dv = offsets_px.get(cam.name, (0.0, 0.0))
            scale = cam.width / src.width
            cameras.append(cam.shifted(scale * float(du), scale * float(dv)) if (du or dv) else cam)
        return Take(self.path, tuple(cameras), self.fps, self.n_frames, self.init, self.layout, self._sources,
                    self.calibrated_cameras)

    @property
    def image_sizes(self) -> tuple[tuple[int, int], ...]:
        """(width, height) per camera."""
        return tuple((c.width, c.height) for c in self.cameras)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) shared by all cameras (InputError if they differ: use `image_sizes`)."""
        sizes = set(self.image_sizes)
        if len(sizes) != 1:
            raise InputError("cameras have different image sizes; use image_sizes", self.path)
        return next(iter(sizes))

    @property
    def has_masks(self) -> bool:
        return any(s.masks is not None for s in self._sources)

    def sample_images(self, frames: Iterable[int], camera_indices: Sequence[int] | None = None,
                      on_problem: Problem | None = None) -> list[list[np.ndarray]]:
        """Per camera (all, or those of `camera_indices`), one (H, W, 3) uint8 BGR image near each
        take frame of `frames`, for samples spread over the take (backgrounds).

        A video gives a frame near each that is cheap to decode (`video.decode_nearest`: a key frame
        near it, else the nearest of the frames decoded without the non-reference ones), an image
        sequence the frame itself. The cameras are read in threads.
        """
        wanted = [int(f) for f in frames]
        if any(not 0 <= f < self.n_frames for f in wanted):
            raise InputError(f"sample frames must be in 0-{self.n_frames - 1}", self.path)
        report = on_problem if on_problem is not None else log.warning
        cams = list(range(len(self._sources))) if camera_indices is None else [int(c) for c in camera_indices]

        def read(c: int) -> list[np.ndarray]:
            src = self._sources[c]
            off = src.files.frame_offset
            if src.video is not None:
                images = decode_nearest(src.video, [f + off for f in wanted], report, size=src.out_size)
            else:
                images = [next(read_images(src.images, f + off, f + off + 1, report))[1] for f in wanted]
            return [src.fitted(image) for image in images]

        if not wanted:
            return [[] for _ in cams]
        with ThreadPoolExecutor(max_workers=len(cams) or 1, thread_name_prefix="samples") as pool:
            return list(pool.map(read, cams))

    def frames(
        self, start: int = 0, stop: int | None = None, on_problem: Problem | None = None, parallel: bool = True,
        masks: bool = True, only: Iterable[int] | None = None,
    ) -> Iterator[TakeFrame]:
        """Synchronised frames [start, stop) (stop None: to the end), one `TakeFrame` at a time.

        Args:
            start, stop: take frame indices, 0 <= start <= stop <= n_frames.
            on_problem: called with a one-line message per problem (corrupt or missing frame: the
                previous good frame is repeated); default: log a warning.
            parallel: decode each camera in its own thread (else all in the calling thread, each video
                with FFmpeg's decoder threads).
            masks: read the take's masks (False: TakeFrame.masks is None, which saves reading them).
            only: yield only these take frames of the range (videos still decode the frames between
                them, in order, but skip converting them to images).
        """
        stop = self.n_frames if stop is None else stop
        if not (0 <= start <= stop <= self.n_frames):
            raise InputError(f"frame range {start}-{stop} is outside 0-{self.n_frames}", self.path)
        if start == stop:
            return
        report = on_problem if on_problem is not None else log.warning
        wanted = None if only is None else frozenset(int(i) for i in only)
        # FFmpeg's own decoder threads only where the cameras are not decoded in threads of their own:
        # beside those they add CPU time and compete with the tracker's thread for the cores.
        factories = [
            (lambda s=s: s.frames(start, stop, report, threads=not parallel, with_masks=masks, only=wanted))
            for s in self._sources
        ]
        rows = _zip_threaded(factories) if parallel else zip(*(f() for f in factories))
        with_masks = masks and self.has_masks
        for offset, row in enumerate(rows):
            if wanted is not None and start + offset not in wanted:
                continue
            yield TakeFrame(
                start + offset,
                tuple(image for image, _ in row),
                tuple(mask for _, mask in row) if with_masks else None,
            )


class _End:
    pass


@dataclass(frozen=True)
class _Failure:
    error: BaseException


def _zip_threaded(factories: list[Callable[[], Iterator]], depth: int = QUEUE_DEPTH) -> Iterator[tuple]:
    """Zip iterators, each produced by its own thread into a bounded queue; stops at the shortest.

    An exception in a thread is re-raised in the consumer; closing the generator stops the threads.
    """
    stop = threading.Event()
    queues = [queue.Queue(maxsize=depth) for _ in factories]

    def put(q: queue.Queue, item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def work(factory, q: queue.Queue) -> None:
        it = None
        try:
            it = factory()
            for item in it:
                if not put(q, item):
                    return
            put(q, _End)
        except BaseException as e:  # handed to the consumer, which re-raises it
            put(q, _Failure(e))
        finally:
            if it is not None and hasattr(it, "close"):
                it.close()

    threads = [threading.Thread(target=work, args=(f, q), daemon=True) for f, q in zip(factories, queues)]
    for t in threads:
        t.start()
    try:
        while True:
            row = []
            for q in queues:
                item = q.get()
                if item is _End:
                    return
                if isinstance(item, _Failure):
                    raise item.error
                row.append(item)
            yield tuple(row)
    finally:
        stop.set()
        for t in threads:
            t.join()


def _probe(files: CameraFiles) -> _Source:
    if files.video is not None:
        info = probe_video(files.video)
        images, width, height, n = None, info.width, info.height, info.n_frames
    else:
        info = None
        images = list_images(files.images)
        (width, height), n = image_size(images[0]), len(images)
    masks = None
    if files.masks is not None:
        masks = list_images(files.masks)
        if len(masks) < n:
            raise InputError(f"{len(masks)} masks for {n} frames of camera {files.name}", files.masks)
        mw, mh = image_size(masks[0])
        if (mw, mh) != (width, height):
            raise InputError(f"masks are {mw}x{mh}, camera {files.name}'s frames {width}x{height}", masks[0])
    if files.frame_offset >= n:
        raise InputError(f"frame_offset {files.frame_offset} of camera {files.name} >= its {n} frames",
                         files.video or files.images)
    return _Source(files, info, images, masks, width, height, n)


def padding_bars(image: np.ndarray, camera: Camera) -> bool:
    """Whether `image` (H, W, 3) uint8 shows `camera`'s calibrated image fitted into it with its aspect
    ratio kept (`Camera.fitted`) and dark bars in the rest: every band of whole pixels outside the fitted
    image (rows above and below it, or columns beside it) has a median of at most `PAD_DARK` and a mean of
    at most twice that. False where the fit leaves less than one pixel on a side."""
    height, width = image.shape[:2]
    s = min(width / camera.width, height / camera.height)
    pad_x, pad_y = int(0.5 * (width - s * camera.width)), int(0.5 * (height - s * camera.height))
    if max(pad_x, pad_y) < 1:
        return False
    gray = image.mean(axis=2) if image.ndim == 3 else image
    bands = ((gray[:pad_y], gray[height - pad_y:]) if pad_y >= pad_x else (gray[:, :pad_x], gray[:, width - pad_x:]))
    return all(float(np.median(b)) <= PAD_DARK and float(b.mean()) <= 2 * PAD_DARK for b in bands)


def fit_image_size(camera: Camera, width: int, height: int, where: Path,
                   first_image: Callable[[], np.ndarray] | None = None) -> Camera:
    """`camera` for images of `width` x `height` read from `where`.

    The rule: images of the calibration's size use it as it is. Images that differ from it by at most
    `SIZE_MISMATCH_RTOL` per axis are taken, with a warning, as the calibrated image
    - fitted into them, its aspect ratio kept, and centred (`Camera.fitted`), where the aspect ratios
      differ and `first_image()` (the camera's first frame, (H, W, 3) uint8) shows dark padding bars where
      the fit leaves them (`padding_bars`; Pose2Sim's demo: 1088 x 1920 calibrated, 1080 x 1920 videos with
      7 black rows at the top and the bottom);
    - otherwise resized to their size (`Camera.resized`: the intrinsics scaled per axis).
    Anything else is refused: calibrate at the videos' size.
    """
    if (camera.width, camera.height) == (width, height):
        return camera
    sx, sy = width / camera.width, height / camera.height
    if max(abs(sx - 1.0), abs(sy - 1.0)) > SIZE_MISMATCH_RTOL:
        raise InputError(
            f"image size {width}x{height} differs from the calibration's {camera.width}x{camera.height} "
            f"for camera {camera.name}", where
        )
    common = f"{where}: the images are {width}x{height} but camera {camera.name}'s calibration is " \
             f"{camera.width}x{camera.height}; "
    if abs(sx - sy) > 1e-9 and first_image is not None and padding_bars(first_image(), camera):
        s = min(sx, sy)
        log.warning("%staking them as the calibrated image scaled by %.4f and centred between the dark bars "
                    "of its first frame (%.1f px each side). Calibrate at the video's size if points land off",
                    common, s, 0.5 * ((height - s * camera.height) if sx < sy else (width - s * camera.width)))
        return camera.fitted(width, height)
    log.warning("%staking them as the calibrated image resized (intrinsics scaled by %.4f, %.4f). Calibrate "
                "at the video's size if points land off", common, sx, sy)
    return camera.resized(width, height)


def working_size(width: int, height: int, max_side: int | None) -> tuple[int, int] | None:
    """(width, height) of images whose larger side is at most `max_side` pixels, or None when
    (width, height) already is (or `max_side` is None): the aspect ratio kept, sides rounded."""
    if max_side is None or max(width, height) <= max_side:
        return None
    scale = max_side / max(width, height)
    return max(1, int(round(width * scale))), max(1, int(round(height * scale)))


def open_take(path: str | Path, truncate: bool = False, max_image_side: int | None = None) -> Take:
    """Open the take in folder `path` (take.json manifest or EasyMocap layout; docs/take_format.md).

    Reads the calibration (image sizes from the videos/images where the calibration has none), probes
    every camera's files and init.json, and checks them against each other. Decodes nothing, except the
    first frame of a camera whose images are not of its calibration's aspect ratio (`fit_image_size`).

    Args:
        path: the take folder.
        truncate: if the cameras have different frame counts, use the common (shortest) length
            instead of raising InputError.
        max_image_side: a working size: a camera whose images are larger (on their larger side) is
            read at this size, its frames and masks resized as they are decoded and its camera
            resized to match (`Camera.resized`). None: the images as they are.

    Raises:
        InputError: one line naming the file and problem: missing or unreadable video, camera in the
            calibration without files or the reverse, image size differing from the calibration
            (beyond `fit_image_size`'s rule),
            different frame counts (without truncate), frame rates that disagree, invalid init.json.
    """
    layout = read_layout(path)
    sources = tuple(_probe(f) for f in layout.cameras)
    sizes = {s.files.name: (s.width, s.height) for s in sources}
    cameras = read_calibration(layout.calibration, image_sizes=sizes)
    by_name = {c.name: c for c in cameras}
    cameras = tuple(fit_image_size(by_name[s.files.name], s.width, s.height, s.where, s.first_image)
                    for s in sources)
    if max_image_side is not None:
        if int(max_image_side) < 16:
            raise InputError(f"the working size must be at least 16 pixels, got {max_image_side}", layout.root)
        sizes = [working_size(s.width, s.height, int(max_image_side)) for s in sources]
        sources = tuple(dataclasses.replace(s, out_size=size) for s, size in zip(sources, sizes))
        cameras = tuple(c if size is None else c.resized(*size) for c, size in zip(cameras, sizes))
        for c, size, s in zip(cameras, sizes, sources):
            if size is not None:
                log.info("camera %s: %dx%d images tracked at %dx%d", c.name, s.width, s.height, *size)

    counts = {s.files.name: s.n_file_frames - s.files.frame_offset for s in sources}
    n_frames = min(counts.values())
    if len(set(counts.values())) > 1:
        listing = ", ".join(f"{n}: {k}" for n, k in counts.items())
        if not truncate:
            raise InputError(
                f"cameras have different frame counts ({listing}); use truncate=True (CLI --truncate) "
                f"to read the common {n_frames} frames", layout.root
            )
        log.info("%s: cameras have different frame counts (%s); truncated to %d", layout.root, listing, n_frames)

    fps = layout.fps
    rates = {s.files.name: s.video.fps for s in sources if s.video is not None}
    if fps is None and rates:
        fps = next(iter(rates.values()))
        if any(abs(r - fps) > FPS_RTOL * fps for r in rates.values()):
            listing = ", ".join(f"{n}: {r:g}" for n, r in rates.items())
            raise InputError(f"videos have different frame rates ({listing}); set 'fps' in take.json", layout.root)
    init = read_init(layout.init) if layout.init is not None else None
    return Take(layout.root, cameras, fps, n_frames, init, layout, sources)
