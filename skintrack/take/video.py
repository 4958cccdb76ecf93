"""Video files through PyAV: probing, bounded-memory sequential decoding with seeking, and writing.

Decoding yields one BGR frame at a time (never a whole video in memory). Frame indices come from the
presentation timestamps (index = round((pts - start) * time_base * fps)), so a frame lost to a corrupt
packet is detected as a gap: the problem is reported with its index and the previous good frame is
repeated (or, before the first good frame, the next good one), keeping every camera on the same index.
"""

from __future__ import annotations

import bisect
import contextlib
import fractions
import logging
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import av
import cv2
import numpy as np

from skintrack.errors import InputError, require_file
from skintrack.io_utils import public_permissions, remove_stale_temps, temp_prefix

log = logging.getLogger(__name__)

#: Video file extensions recognised in a take's videos/ folder.
VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".webm")

Problem = Callable[[str], None]


def _av_message(e: Exception) -> str:
    return " ".join(str(e).split())


@dataclass(frozen=True)
class VideoInfo:
    """What a video file holds.

    Attributes:
        path: the file.
        width, height: frame size in pixels.
        fps: average frame rate (frames per second).
        n_frames: number of frames (from the container, or by counting packets when it has none).
        codec: decoder name.
    """

    path: Path
    width: int
    height: int
    fps: float
    n_frames: int
    codec: str


def _open(path: Path) -> av.container.InputContainer:
    require_file(path, "video")
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError, UnicodeDecodeError, ValueError) as e:
        # UnicodeDecodeError: FFmpeg's message (or the file's metadata) in another encoding.
        raise InputError(f"unreadable video ({_av_message(e)})", path) from None
    if not container.streams.video:
        container.close()
        raise InputError("no video stream", path)
    if container.streams.video[0].codec_context is None:
        container.close()
        raise InputError("no decoder for the video stream", path)
    return container


def probe_video(path: str | Path) -> VideoInfo:
    """Size, frame rate and frame count of a video, without decoding it; InputError if unreadable."""
    path = Path(path)
    container = _open(path)
    try:
        stream = container.streams.video[0]
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        if not rate:
            raise InputError("video has no frame rate", path)
        n = int(stream.frames or 0)
        if n <= 0:
            try:
                n = sum(1 for packet in container.demux(stream) if packet.size > 0)
            except av.error.FFmpegError as e:
                raise InputError(f"unreadable video ({_av_message(e)})", path) from None
        width, height = stream.codec_context.width, stream.codec_context.height
        if n <= 0 or width <= 0 or height <= 0:
            raise InputError("video has no frames", path)
        return VideoInfo(path, int(width), int(height), float(rate), n, stream.codec_context.name)
    finally:
        container.close()


def _span(first: int, last: int) -> str:
    return f"frame {first}" if first == last else f"frames {first}-{last}"


def _frame_index(pts: int, stream, fps: float) -> int:
    """Frame index of presentation timestamp `pts` in `stream` (the module's convention, above)."""
    return int(round(float((pts - (stream.start_time or 0)) * stream.time_base) * fps))


def _seek_pts(index: int, stream, fps: float) -> int:
    """The timestamp in `stream` of frame `index` (the inverse of `_frame_index`), for seeking."""
    return (stream.start_time or 0) + int(index / fps / stream.time_base)


def _seek(container, stream, index: int, fps: float) -> None:
    """Seek `container` to the key frame at or before frame `index` of `stream` (FFmpegError if it can't)."""
    container.seek(_seek_pts(index, stream, fps), stream=stream, backward=True)


def _decoded(container, stream, path: Path, fps: float, on_problem: Problem) -> Iterator[av.VideoFrame]:
    """Decoded frames of `stream`, skipping (and reporting) packets the decoder rejects."""
    try:
        for packet in container.demux(stream):
            try:
                yield from packet.decode()
            except av.error.InvalidDataError as e:
                # With frame threading the decoder reports an error a few packets late: "near".
                where = "" if packet.pts is None else (
                    f" near frame {_frame_index(packet.pts, stream, fps)}"
                )
                on_problem(f"{path}: corrupt data{where} skipped: {_av_message(e)}")
    except av.error.FFmpegError as e:
        on_problem(f"{path}: reading stopped early: {_av_message(e)}")


def to_bgr(frame, info: VideoInfo, size: tuple[int, int] | None = None) -> np.ndarray:
    """A decoded frame as (H, W, 3) uint8 BGR: at `size` (width, height) where given, scaled while it
    is converted from YUV (swscale's area filter: 7 ms for 1088 x 1920 -> 725 x 1280, against 23 ms for
    OpenCV's INTER_AREA after a full-size conversion). A frame whose size is not the video's is left at
    its own, for the caller's size check to report."""
    if size is None or (frame.width, frame.height) != (info.width, info.height):
        return frame.to_ndarray(format="bgr24")
    return frame.to_ndarray(width=size[0], height=size[1], format="bgr24", interpolation="AREA")


def decode_video(
    info: VideoInfo,
    start: int = 0,
    stop: int | None = None,
    on_problem: Problem = log.warning,
    threads: bool = True,
    keep: frozenset[int] | None = None,
    size: tuple[int, int] | None = None,
) -> Iterator[tuple[int, np.ndarray | None]]:
    """Frames [start, stop) of a video, each as (index, (H, W, 3) uint8 BGR), one at a time.

    Seeks to the key frame at or before `start`, then decodes forward (from the first frame instead if
    the seek lands past `start`). Every index in the range is produced exactly once: missing or
    undecodable frames are reported through `on_problem` (with their indices) and replaced by the last
    good frame (the next good one at the start of the range).

    Args:
        info: from `probe_video`.
        start, stop: frame index range, 0 <= start < stop <= info.n_frames (stop None: to the end).
        on_problem: called with a one-line message for each problem (default: log a warning).
        threads: let FFmpeg decode with its own threads (``thread_type = "AUTO"``).
        keep: video frame indices to convert to images; the others are decoded (a video decodes in
            order) but produced as (index, None). None: every frame.
        size: (width, height) to produce the images at (`to_bgr`), or None for the video's own.

    Raises:
        InputError: the file cannot be opened, or no frame of the range can be decoded.
    """
    stop = info.n_frames if stop is None else min(stop, info.n_frames)
    if start >= stop:
        return
    overshot = yield from _decode_range(info, start, stop, on_problem, threads, keep, seek=start > 0, size=size)
    if overshot:
        yield from _decode_range(info, start, stop, on_problem, threads, keep, seek=False, size=size)


def _key_frames(info: VideoInfo) -> list[int]:
    """Sorted frame indices of the video's key frames, from its packets (nothing is decoded)."""
    container = _open(info.path)
    try:
        stream = container.streams.video[0]
        keys = {_frame_index(p.pts, stream, info.fps) for p in container.demux(stream)
                if p.is_keyframe and p.pts is not None}
    except av.error.FFmpegError:
        return []
    finally:
        container.close()
    return sorted(keys)


def decode_nearest(info: VideoInfo, targets, on_problem: Problem = log.warning,
                   seek: bool = True, size: tuple[int, int] | None = None) -> list[np.ndarray]:
    """One (H, W, 3) uint8 BGR image per frame index of `targets`: a decoded frame near it, as cheap
    to decode as can be. Meant for samples spread over a video (backgrounds), where a frame or two
    either way makes no difference.

    A target with a key frame within half the spacing of the targets gets that key frame (a seek and
    one frame decoded: cameras usually write one every second or two). The others are decoded forward,
    from the key frame before them or where the decoder stands, with the non-reference frames skipped
    (FFmpeg's skip_frame "NONREF"): no other frame is predicted from those, so every frame decoded is
    exact, in about half the time for a stream with B-frames; such a target gets the nearest decoded
    frame (the earlier of two as near).

    Args:
        info: from `probe_video`.
        targets: video frame indices, 0 <= index < info.n_frames.
        on_problem: called with a one-line message per corrupt packet (the frame is not decoded) and
            for a seek that fails (the video is then decoded forward from its start).
        seek: use the key frames (False: decode forward from the start).
        size: (width, height) to produce the images at (`to_bgr`), or None for the video's own.

    Raises:
        InputError: the file cannot be opened, or no frame near a target can be decoded.
    """
    wanted = sorted({int(t) for t in targets})
    if not wanted:
        return []
    if wanted[0] < 0 or wanted[-1] >= info.n_frames:
        raise InputError(f"frames {wanted[0]}-{wanted[-1]} are outside the video's 0-{info.n_frames - 1}", info.path)
    keys = _key_frames(info) if seek else []
    tol = min((b - a for a, b in zip(wanted, wanted[1:])), default=info.n_frames) / 2.0
    seek_failed = False
    container = _open(info.path)
    try:
        stream = container.streams.video[0]
        try:
            stream.codec_context.skip_frame = "NONREF"
        except (AttributeError, ValueError, av.error.FFmpegError):
            pass
        chosen = _nearest_frames(container, stream, info, wanted, keys, tol, on_problem)
        images = {index: to_bgr(frame, info, size) for index, frame in dict(chosen.values()).items()}
        return [images[chosen[int(t)][0]] for t in targets]
    except _NoTimestamps:
        pass
    except _SeekFailed as e:
        on_problem(str(e))
        seek_failed = True
    finally:
        container.close()
    if seek_failed:
        return decode_nearest(info, targets, on_problem, seek=False, size=size)
    # Without timestamps the frames are counted, which needs every one decoded.
    every = dict(decode_video(info, 0, wanted[-1] + 1, on_problem, threads=False, keep=frozenset(wanted),
                              size=size))
    return [every[int(t)] for t in targets]


def _target_key(keys: list[int], t: int, tol: float) -> tuple[int | None, int | None]:
    """For target frame `t`: the last of the sorted key frames `keys` at or before it, and its own key
    frame, the nearest one (the earlier of two as near) if within `tol` frames; None where there is none."""
    i = bisect.bisect_right(keys, t)
    before = keys[i - 1] if i else None
    near = min((k for k in keys[max(i - 1, 0):i + 1]), key=lambda k: (abs(k - t), k), default=None)
    return before, (near if near is not None and abs(near - t) <= tol else None)


def _decoded_from(container, stream, info: VideoInfo, key: int,
                  on_problem: Problem) -> Iterator[tuple[int, av.VideoFrame]]:
    """(index, frame) of the frames decoded from key frame `key` on: after a seek there (when key > 0),
    the leading frames before it (not exact) dropped.

    Raises (when iterated):
        _SeekFailed: the seek failed. _NoTimestamps: a frame has no timestamp.
    """
    if key > 0:
        try:
            _seek(container, stream, key, info.fps)
        except av.error.FFmpegError as e:
            raise _SeekFailed(f"{info.path}: seek to frame {key} failed ({_av_message(e)}); "
                              "decoding the samples from the start") from None
    for frame in _decoded(container, stream, info.path, info.fps, on_problem):
        if frame.pts is None:
            raise _NoTimestamps
        index = _frame_index(frame.pts, stream, info.fps)
        if index >= key:
            yield index, frame


def _nearest_frames(container, stream, info: VideoInfo, wanted: list[int], keys: list[int], tol: float,
                    on_problem: Problem) -> dict[int, tuple[int, av.VideoFrame]]:
    """Target -> (index, frame) decoded for it, for the sorted distinct targets `wanted` (see
    `decode_nearest`): its key frame (`_target_key`) when there is one ahead of the decoder, else the
    nearest frame decoded forward, from the key frame before it where that skips frames.

    Args:
        keys: sorted key frame indices ([]: decode forward from the start); tol: in frames.
    """
    chosen: dict[int, tuple[int, av.VideoFrame]] = {}
    frames = None  # the decoder's frames from where it stands: (index, frame)
    current = prev = None  # the last two frames decoded
    for t in wanted:
        before, key = _target_key(keys, t, tol)
        at = -1 if current is None else current[0]
        if key is not None and key > at:
            frames, prev, current = _decoded_from(container, stream, info, key, on_problem), None, None
        elif frames is None or (before is not None and before > at + 1):
            frames, prev, current = _decoded_from(container, stream, info, before or 0, on_problem), None, None
        while current is None or current[0] < t:
            got = next(frames, None)
            if got is None:
                break
            prev, current = current, got
            if got[0] == key:
                break
        if current is None:
            raise InputError(f"no decodable frame near frame {t}", info.path)
        pick = current
        if prev is not None and current[0] > t and t - prev[0] <= current[0] - t:
            pick = prev
        chosen[t] = pick
    return chosen


class _NoTimestamps(Exception):
    """A decoded frame has no timestamp (`decode_nearest` then decodes every frame)."""


class _SeekFailed(Exception):
    """A seek to a key frame failed (`decode_nearest` then decodes forward from the start)."""


def _decode_range(info: VideoInfo, start: int, stop: int, on_problem: Problem, threads: bool,
                  keep: frozenset[int] | None, seek: bool, size: tuple[int, int] | None = None):
    """Generator behind `decode_video`; returns True, having produced nothing, if a seek overshot."""
    container = _open(info.path)
    try:
        stream = container.streams.video[0]
        if threads:
            stream.thread_type = "AUTO"
        if seek:
            try:
                _seek(container, stream, start, info.fps)
            except av.error.FFmpegError as e:
                on_problem(f"{info.path}: seek to frame {start} failed ({_av_message(e)}); decoding from the start")
                return True
        expected = start  # the next index to produce
        last = None  # the last good decoded frame

        def image(frame, index: int) -> np.ndarray | None:
            return to_bgr(frame, info, size) if keep is None or index in keep else None

        for frame in _decoded(container, stream, info.path, info.fps, on_problem):
            if frame.pts is None:
                if seek:
                    return True
                index = expected
            else:
                index = _frame_index(frame.pts, stream, info.fps)
            if index < expected:
                continue
            if index >= stop:
                break
            if seek and last is None and index > start:
                return True
            current = image(frame, index)
            if index > expected:
                on_problem(
                    f"{info.path}: {_span(expected, index - 1)} missing or corrupt; repeating the "
                    f"{'previous' if last is not None else 'next'} good frame"
                )
                fill = last if last is not None else frame
                for missing in range(expected, index):
                    yield missing, image(fill, missing)
            yield index, current
            last = frame
            expected = index + 1
        if expected < stop:
            if last is None:
                raise InputError(f"no decodable frame in frames {start}-{stop - 1}", info.path)
            on_problem(f"{info.path}: {_span(expected, stop - 1)} missing at the end; repeating frame {expected - 1}")
            for missing in range(expected, stop):
                yield missing, image(last, missing)
        return False
    finally:
        container.close()


class VideoWriter:
    """Write frames to a video file (H.264, yuv420p) or to numbered PNG images, atomically.

    Use as a context manager; frames go to a temporary name beside the target, renamed over it when the
    block ends without error (deleted otherwise), so no half-written take is left behind.

    Args:
        path: codec "h264": the video file (e.g. videos/01.mp4); codec "png": the image folder
            (e.g. images/01), receiving 000000.png, 000001.png, ...
        fps: frames per second (stored in the video).
        codec: "h264" or "png".
        crf: H.264 constant rate factor (0 lossless ... 51 worst; 18 visually lossless).
        preset: x264 speed preset.
        keyframe_interval: frames between key frames (None: x264's default); small values make seeking cheap.
    """

    def __init__(
        self,
        path: str | Path,
        fps: float,
        codec: str = "h264",
        crf: int = 18,
        preset: str = "medium",
        keyframe_interval: int | None = None,
    ):
        if codec not in ("h264", "png"):
            raise InputError(f"codec must be 'h264' or 'png', got {codec!r}")
        if not fps > 0:
            raise InputError(f"fps must be positive, got {fps}")
        self.path = Path(path)
        self.fps = float(fps)
        self.codec = codec
        self.crf = int(crf)
        self.preset = preset
        self.keyframe_interval = keyframe_interval
        self.n_written = 0
        self._size: tuple[int, int] | None = None
        self._container = None
        self._stream = None
        self._tmp: Path | None = None

    def __enter__(self) -> "VideoWriter":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(self.path)  # what a killed writer of this video left
        if self.codec == "h264":
            fd, tmp = tempfile.mkstemp(prefix=temp_prefix(self.path), suffix=self.path.suffix, dir=self.path.parent)
            os.close(fd)
            self._tmp = Path(tmp)
        else:
            self._tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(self.path), dir=self.path.parent))
        return self

    def write(self, image: np.ndarray) -> None:
        """Append one frame: image (H, W, 3) uint8 BGR, the same size for every frame."""
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"frames must be (H, W, 3) uint8 BGR, got {image.shape} {image.dtype}")
        height, width = image.shape[:2]
        if self._size is None:
            self._size = (width, height)
            if self.codec == "h264":
                self._open_video(width, height)
        elif self._size != (width, height):
            raise ValueError(f"frame {self.n_written} is {width}x{height}, earlier frames {self._size[0]}x{self._size[1]}")
        if self.codec == "h264":
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
        else:
            target = self._tmp / f"{self.n_written:06d}.png"
            if not cv2.imwrite(str(target), image):
                raise InputError("cannot write image", target)
        self.n_written += 1

    def _open_video(self, width: int, height: int) -> None:
        if width % 2 or height % 2:
            raise InputError(f"H.264 yuv420p needs an even width and height, got {width}x{height}", self.path)
        self._container = av.open(str(self._tmp), mode="w")
        rate = fractions.Fraction(self.fps).limit_denominator(1001)
        stream = self._container.add_stream("libx264", rate=rate)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        options = {"crf": str(self.crf), "preset": self.preset}
        if self.keyframe_interval is not None:
            options["g"] = str(int(self.keyframe_interval))
        stream.options = options
        self._stream = stream

    def __exit__(self, exc_type, exc, tb) -> None:
        ok = False
        try:
            if self._container is not None:
                try:
                    if exc_type is None:
                        for packet in self._stream.encode():
                            self._container.mux(packet)
                finally:
                    self._container.close()
            if exc_type is None:
                if self.n_written == 0:
                    raise ValueError(f"{self.path}: no frames written")
                if self.codec == "h264":
                    public_permissions(self._tmp)
                    os.replace(self._tmp, self.path)
                else:
                    self._replace_dir()
                ok = True
        finally:
            if not ok:
                if self.codec == "h264":
                    with contextlib.suppress(FileNotFoundError):
                        self._tmp.unlink()
                else:
                    shutil.rmtree(self._tmp, ignore_errors=True)

    def _replace_dir(self) -> None:
        public_permissions(self._tmp, directory=True)
        old = None
        if self.path.exists():
            old = Path(tempfile.mkdtemp(prefix=temp_prefix(self.path) + "old.", dir=self.path.parent))
            os.replace(self.path, old / "dir")
        os.replace(self._tmp, self.path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
