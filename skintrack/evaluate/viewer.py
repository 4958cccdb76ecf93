"""A tracked take as a rerun recording (`skintrack view`): cameras, images, silhouettes, mesh, skeleton, PDE.

`record_take(out, save=...)` writes a .rrd file (atomically) or streams to a spawned rerun viewer.
The recording holds, in the world frame of the take (Z up, `rr.ViewCoordinates.RIGHT_HAND_Z_UP`):

    world/cameras/<cam>                 the camera's pose (world_from_cam), static
    world/cameras/<cam>/image           its pinhole (intrinsics K, image size; OpenCV axes, RDF) and,
                                        per frame, its image (JPEG, `image_width` pixels wide)
    world/cameras/<cam>/image/silhouette  the observed silhouette of that frame (class 1), the same size
    world/body/mesh                     the posed mesh (triangles static, vertices per frame), coloured
                                        red on frames that look lost, amber on recovered ones
    world/body/joints, world/body/bones the skeleton: bone heads and parent->child segments
    pde/<cam>                           each camera's PDE (percent) as a scalar series
    events                              "frame 64 looks lost: ...", "frame 70 recovered" text entries

on two timelines: "frame" (the take's frame index of each tracked frame) and "time" (that frame's
time in the take, frame / fps). Every tracked frame is one time step; with a stride only the
mesh, images and silhouettes are thinned out (the viewer shows the latest of them).

rerun (the `view` extra) is imported only inside the functions that use it.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from skintrack.errors import InputError

log = logging.getLogger(__name__)

#: Application id of the recordings (the viewer groups recordings by it).
APPLICATION_ID = "skintrack"
#: JPEG quality of the logged camera images.
JPEG_QUALITY = 85
#: Mesh colours (RGBA): a frame tracked as usual, one that still looks lost, one the recovery replaced.
MESH_COLOR = (200, 200, 210, 255)
LOST_COLOR = (230, 60, 50, 255)
RECOVERED_COLOR = (240, 170, 40, 255)
#: Silhouette class colour (class 1; class 0, the background, is transparent).
SILHOUETTE_COLOR = (40, 160, 255, 255)
#: Radius of the joint points and bone lines, metres.
JOINT_RADIUS = 0.015
BONE_RADIUS = 0.006

NO_RERUN = "the viewer needs rerun-sdk: pip install 'skintrack[view]'"


@dataclass(frozen=True)
class ViewRecording:
    """What `record_take` recorded.

    Attributes:
        path: the .rrd file written, or None when the recording went to a spawned viewer.
        frames: tracked frames recorded (time steps of the "frame" timeline).
        cameras: cameras logged (0 when the take could not be opened).
        images: camera images logged (frames x cameras, fewer with a stride).
        silhouettes: observed silhouettes logged.
    """

    path: Path | None
    frames: int
    cameras: int
    images: int
    silhouettes: int


def _rerun():
    """The rerun module, or InputError naming the extra to install."""
    try:
        import rerun
    except ImportError:
        raise InputError(NO_RERUN) from None
    return rerun


def motion_frame_indices(motion) -> np.ndarray:
    """(F,) int64 take frame index of each tracked frame of `motion` (a `Motion`): its motion.npz's
    `frame_indices` where it has them (F of them), else 0..F-1."""
    from skintrack.documents import open_npz

    with open_npz(motion.path, "motion file") as z:
        if "frame_indices" in z.files:
            indices = np.asarray(z["frame_indices"]).reshape(-1)
            if indices.shape == (motion.n_frames,) and np.issubdtype(indices.dtype, np.integer):
                return indices.astype(np.int64)
            log.warning("%s: frame_indices has %d entries for %d frames: numbering the frames 0..%d",
                        motion.path, indices.size, motion.n_frames, motion.n_frames - 1)
    return np.arange(motion.n_frames, dtype=np.int64)


def logged_size(camera, image_width: int) -> tuple[int, int]:
    """(width, height) of the images logged for `camera`: `image_width` pixels wide (at most the
    camera's own width), the aspect ratio kept; the camera's own size when `image_width` is 0."""
    if image_width <= 0 or image_width >= camera.width:
        return camera.width, camera.height
    return int(image_width), max(1, round(camera.height * image_width / camera.width))


def rerun_intrinsics(K: np.ndarray) -> np.ndarray:
    """(3, 3) float64 pinhole matrix for rerun from K (3, 3) float64 in skintrack's pixel convention.

    skintrack (OpenCV) puts pixel centres at integer coordinates; rerun measures image coordinates
    from the top-left corner of the image, pixel centres at +0.5: the principal point moves by half a
    pixel, the focal lengths and skew stay.
    """
    out = np.array(K, dtype=np.float64)
    out[0, 2] += 0.5
    out[1, 2] += 0.5
    return out


def skeleton_segments(heads_world: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(S, 2, 3) float64 parent->child segments of the skeleton: heads_world (B, 3) float64 bone
    heads, world frame; parents (B,) int parent bone index, -1 for a root (no segment)."""
    parents = np.asarray(parents)
    children = np.flatnonzero(parents >= 0)
    return np.stack([heads_world[parents[children]], heads_world[children]], axis=1)


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(V, 3) float32 unit vertex normals (area-weighted) of a mesh: vertices (V, 3) float64, any
    frame; triangles (T, 3) int, counter-clockwise seen from outside."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = np.asarray(triangles)
    face = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])  # (T, 3), twice the area
    corners = tri.reshape(-1)
    normals = np.stack([np.bincount(corners, weights=np.repeat(face[:, d], 3), minlength=len(v)) for d in range(3)],
                       axis=1)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.where(length > 0, length, 1.0)).astype(np.float32)


@dataclass(frozen=True, eq=False)
class FrameFlags:
    """The run's lost and recovered frames, per tracked frame of the motion.

    Attributes:
        lost: (F,) bool, the frame still looks lost (`run_frames.RunFrames.lost`).
        recovered: (F,) bool, the recovery search replaced the frame's estimate.
        reasons: (F,) why each lost frame looks lost (None where it does not).
    """

    lost: np.ndarray
    recovered: np.ndarray
    reasons: tuple[str | None, ...]

    def events(self, frame_indices: np.ndarray) -> dict[int, list[tuple[str, str]]]:
        """{motion frame position: [(level, text), ...]} of the lost and recovered frames, frame_indices
        (F,) int64 their take frames: "frame 70 recovered" (INFO), "frame 64 looks lost: ..." (WARN)."""
        out: dict[int, list[tuple[str, str]]] = {}
        for i in np.flatnonzero(self.recovered | self.lost):
            f = int(frame_indices[i])
            if self.recovered[i]:
                out.setdefault(int(i), []).append(("INFO", f"frame {f} recovered"))
            if self.lost[i]:
                out.setdefault(int(i), []).append(("WARN", f"frame {f} looks lost: {self.reasons[i]}"))
        return out


def frame_flags(run_frames, frame_indices: np.ndarray) -> FrameFlags:
    """The flags of `run_frames` (a `RunFrames`, or None: no frame flagged) matched to the motion's
    frames by take frame index; frame_indices (F,) int64 the motion's take frames."""
    F = len(frame_indices)
    lost, recovered, reasons = np.zeros(F, bool), np.zeros(F, bool), [None] * F
    if run_frames is not None:
        position = {int(f): i for i, f in enumerate(frame_indices)}
        for k, f in enumerate(run_frames.frame_indices):
            i = position.get(int(f))
            if i is not None:
                lost[i], recovered[i], reasons[i] = run_frames.lost[k], run_frames.recovered[k], run_frames.reasons[k]
    return FrameFlags(lost, recovered, tuple(reasons))


def _camera_path(name: str) -> str:
    from rerun import escape_entity_path_part

    return f"world/cameras/{escape_entity_path_part(name)}"


def _viewer_executable() -> str | None:
    """The rerun viewer installed beside this Python (a virtual environment not activated has it
    there, not on PATH), or None to let rerun search PATH."""
    for name in ("rerun", "rerun.exe"):
        candidate = Path(sys.executable).parent / name
        if candidate.is_file():
            return str(candidate)
    return None


def _check_display() -> None:
    """InputError when no viewer window can be opened (Linux without X11 or Wayland)."""
    if sys.platform.startswith("linux") and not any(
        os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")
    ):
        raise InputError("no display to open the rerun viewer on (DISPLAY is not set): write a recording "
                         "with --save FILE.rrd and open it elsewhere with `rerun FILE.rrd`")


def record_take(
    out: str | Path,
    save: str | Path | None = None,
    *,
    take: str | Path | None = None,
    image_width: int = 480,
    silhouettes: bool = True,
    stride: int = 1,
    progress: bool = True,
) -> ViewRecording:
    """Record a tracker output for the rerun viewer.

    Args:
        out: the tracker's output directory (motion.npz inside) or its motion.npz.
        save: the .rrd file to write (atomically); None: spawn a rerun viewer and stream to it.
        take: the take's directory (default: the one recorded in motion.npz).
        image_width: width in pixels of the logged camera images and silhouettes (at most the
            camera's own); 0 logs neither (cameras, mesh, skeleton and PDE only).
        silhouettes: log each camera's observed silhouette per frame, extracted with the run's own
            silhouette settings (its config.json), as `skintrack eval` measures them.
        stride: log the mesh, images and silhouettes of every stride-th tracked frame (the
            skeleton, PDE and events of every frame).
        progress: show a progress bar over the frames.

    Raises:
        InputError: missing or bad motion.npz or take, rerun not installed, no viewer could be
            started (without `save`), stride < 1 or image_width < 0.
    """
    from skintrack.export import load_motion_model
    from skintrack.export.motion import read_motion

    if stride < 1:
        raise InputError(f"stride must be >= 1, got {stride}")
    if image_width < 0:
        raise InputError(f"the image width must be >= 0 (0: no images), got {image_width}")
    motion = read_motion(out)  # the user's input first, then what is installed
    rr = _rerun()
    target = None
    if save is not None:
        from skintrack.io_utils import prepare_output_file

        if Path(save).suffix.lower() != ".rrd":
            raise InputError("a rerun recording is saved as a .rrd file", save)
        target = prepare_output_file(save, "recording")
    from skintrack.evaluate.report import open_motion_take

    model = load_motion_model(motion)
    opened = open_motion_take(motion, take, "recording without cameras or images (give --take)")
    if target is None:
        _check_display()

    rec = rr.RecordingStream(APPLICATION_ID)
    if target is None:
        try:
            rr.spawn(executable_path=_viewer_executable(), recording=rec)
            summary = _record(rr, rec, motion, model, opened, image_width, silhouettes, stride, progress, None)
            rec.flush(timeout_sec=60.0)
            return summary
        except RuntimeError as e:
            first = " ".join(str(e).split("\n")[0].split())
            raise InputError(f"could not stream to a rerun viewer ({first}): write a recording with "
                             "--save FILE.rrd instead") from None
        finally:
            with contextlib.suppress(RuntimeError):
                rec.disconnect()
    from skintrack.io_utils import atomic_path

    with atomic_path(target) as tmp:
        rec.save(tmp)
        try:
            summary = _record(rr, rec, motion, model, opened, image_width, silhouettes, stride, progress, target)
        finally:
            rec.disconnect()  # flushes and closes the file (with its footer)
    return summary


def _record(rr, rec, motion, model, opened, image_width: int, with_silhouettes: bool, stride: int,
            progress: bool, target: Path | None) -> ViewRecording:
    """Log everything to the recording stream `rec` (see the module docstring)."""
    from tqdm import tqdm

    from skintrack.evaluate.run_frames import read_run_frames

    F = motion.n_frames
    indices = motion_frame_indices(motion)
    fps = float(motion.fps)
    tris = np.asarray(model.rig.triangles, dtype=np.uint32)
    parents = np.asarray(model.parents)
    flags = frame_flags(read_run_frames(motion.path.parent), indices)
    events = flags.events(indices)

    cams = tuple(opened.cameras) if opened is not None else ()
    sizes = [logged_size(cam, image_width) for cam in cams]
    _log_static(rr, rec, motion, tris, cams, sizes)

    # The take frames whose images are logged (those of the thinned-out frames the take has).
    with_images = opened is not None and image_width > 0 and len(cams) > 0
    with_silhouettes = with_images and with_silhouettes
    image_positions = [i for i in range(0, F, stride) if with_images and 0 <= indices[i] < opened.n_frames]
    take_frames = iter(())
    observed = None
    if image_positions:
        wanted = [int(indices[i]) for i in image_positions]
        if with_silhouettes:
            from skintrack.cues.silhouette import SilhouetteConfig
            from skintrack.evaluate.capture import ObservedSilhouettes
            from skintrack.evaluate.report import run_silhouette_config

            config = run_silhouette_config(motion.path.parent) or SilhouetteConfig()
            # Background models from the frames up to the last tracked one, as `skintrack eval` prepares them.
            observed = ObservedSilhouettes(opened, config, int(min(opened.n_frames, indices.max() + 1)))
        take_frames = opened.frames(min(wanted), max(wanted) + 1, masks=with_silhouettes, only=wanted)
    image_set = set(image_positions)
    n_images = n_silhouettes = 0

    with tqdm(total=F, unit="frame", desc="view", disable=not progress) as bar:
        for i in range(F):
            rec.set_time("frame", sequence=int(indices[i]))
            rec.set_time("time", duration=float(indices[i]) / fps)
            _log_body(rr, rec, motion, model, i, parents, events.get(i, ()))
            if i % stride == 0:
                color = LOST_COLOR if flags.lost[i] else RECOVERED_COLOR if flags.recovered[i] else MESH_COLOR
                _log_mesh(rr, rec, motion, model, i, tris, color)
            if i in image_set:
                frame = next(take_frames)
                for c, (cam, (w, h)) in enumerate(zip(cams, sizes)):
                    n_images += _log_image(rr, rec, _camera_path(cam.name), frame.images[c], (w, h))
                    if observed is not None:
                        given = frame.masks[c] if frame.masks is not None else None
                        mask = observed.mask(c, frame.images[c], given)
                        n_silhouettes += _log_silhouette(rr, rec, _camera_path(cam.name), mask, (w, h))
            bar.update(1)
    return ViewRecording(target, F, len(cams), n_images, n_silhouettes)


def _log_static(rr, rec, motion, tris: np.ndarray, cams, sizes) -> None:
    """What does not change over the take: the world's axes, the silhouette's class colour, the mesh's
    triangles (T, 3) uint32, the PDE series' names, and each camera's pose and pinhole at its logged
    (width, height)."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world", rr.AnnotationContext([(0, "background", (0, 0, 0, 0)), (1, "silhouette", SILHOUETTE_COLOR)]),
            static=True)
    rec.log("world/body/mesh", rr.Mesh3D.from_fields(triangle_indices=tris), static=True)
    for name in motion.camera_names:
        rec.log(f"pde/{rr.escape_entity_path_part(name)}", rr.SeriesLines(names=[f"PDE {name} (%)"]), static=True)
    for cam, (w, h) in zip(cams, sizes):
        path = _camera_path(cam.name)
        rec.log(path, rr.Transform3D(translation=cam.center_world, mat3x3=cam.world_from_cam[:3, :3]), static=True)
        K = cam.resized(w, h).K if (w, h) != (cam.width, cam.height) else cam.K
        rec.log(f"{path}/image", rr.Pinhole(image_from_camera=rerun_intrinsics(K), resolution=[w, h],
                                            camera_xyz=rr.ViewCoordinates.RDF), static=True)


def _log_body(rr, rec, motion, model, i: int, parents: np.ndarray, events) -> None:
    """Frame i's skeleton (bone heads and parent->child segments, world frame), each camera's PDE and the
    frame's (level, text) events."""
    heads = motion.bone_heads_world[i]
    rec.log("world/body/joints", rr.Points3D(heads, radii=JOINT_RADIUS, labels=list(motion.bone_names),
                                             show_labels=False))
    rec.log("world/body/bones", rr.LineStrips3D(skeleton_segments(heads, parents), radii=BONE_RADIUS))
    for c, name in enumerate(motion.camera_names):
        value = motion.pde[i, c]
        if np.isfinite(value):
            rec.log(f"pde/{rr.escape_entity_path_part(name)}", rr.Scalars(float(value)))
    for level, text in events:
        rec.log("events", rr.TextLog(text, level=level))


def _log_mesh(rr, rec, motion, model, i: int, tris: np.ndarray, color) -> None:
    """Frame i's posed mesh in the world (motion.npz's vertices where it has them), coloured `color`."""
    wfm = motion.world_from_model
    verts_model = (motion.vertices[i].astype(np.float64) if motion.vertices is not None
                   else model.pose(motion.theta[i]).vertices)
    verts = verts_model @ wfm[:3, :3].T + wfm[:3, 3]
    rec.log("world/body/mesh", rr.Mesh3D.from_fields(
        vertex_positions=verts.astype(np.float32), vertex_normals=vertex_normals(verts, tris), albedo_factor=color))


def _log_image(rr, rec, camera_path: str, image: np.ndarray, size: tuple[int, int]) -> int:
    """Log image (H, W, 3) uint8 BGR, resized to size (w, h), as a JPEG; returns 1."""
    import cv2

    if (image.shape[1], image.shape[0]) != size:
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError("OpenCV could not encode a JPEG image")
    rec.log(f"{camera_path}/image", rr.EncodedImage(contents=data.tobytes(), media_type="image/jpeg"))
    return 1


def _log_silhouette(rr, rec, camera_path: str, mask: np.ndarray, size: tuple[int, int]) -> int:
    """Log mask (H, W) bool, resized to size (w, h), as a segmentation image (class 1); returns 1."""
    import cv2

    classes = mask.astype(np.uint8)
    if (classes.shape[1], classes.shape[0]) != size:
        classes = (cv2.resize(classes * 255, size, interpolation=cv2.INTER_AREA) >= 128).astype(np.uint8)
    rec.log(f"{camera_path}/image/silhouette", rr.SegmentationImage(classes, opacity=0.4))
    return 1
