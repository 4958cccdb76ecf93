"""`synthesize`: a synthetic multi-view take with ground truth, from a body model and a BVH clip.

The take is in the EasyMocap layout that `skintrack.take.open_take` reads (intri.yml, extri.yml,
videos/<cam>.mp4 or images/<cam>/, mask/<cam>/ on request) plus init.json, and the ground truth goes to
an .npz (`GT_KEYS`). Timeline: `rest_frames` frames in the model's rest pose (theta = 0) at the
placement of init.json, `blend_frames` frames blending (smoothstep, in theta) into the clip's first
pose, then the clip, resampled to `fps`.

Placement (world_from_model): the model's +Y up becomes the world's +Z, its feet on the floor z = 0;
the clip is aligned to the rest pose (its start heading and hip position, see `retarget`), then the
whole trajectory is turned about the vertical and centred so that it fits the room best.
"""

from __future__ import annotations

import contextlib
import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from skintrack import __version__
from skintrack.camera.calibration import write_calibration
from skintrack.camera.camera import Camera
from skintrack.errors import InputError
from skintrack.io_utils import atomic_path, save_npz_atomic, write_json_atomic
from skintrack.model.body import BodyModel
from skintrack.model.load import load_model
from skintrack.synth import bvh, retarget
from skintrack.synth.background import STYLES, render_room
from skintrack.synth.render import Appearance, finish, posed_surface, render_view
from skintrack.synth.rigs import parse_rig, room_for
from skintrack.synth.texture import body_texture
from skintrack.take.init import write_init
from skintrack.take.video import VideoWriter

log = logging.getLogger(__name__)

#: model +Y up -> world +Z up, model +Z (facing) -> world -Y, model +X -> world +X.
WORLD_FROM_MODEL_AXES = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
#: Keys of the ground-truth file.
GT_KEYS = ("theta", "dof_names", "bone_names", "bone_heads_world", "fps", "K", "dist", "cam_from_world",
           "camera_names", "image_size", "world_from_model", "model", "motion", "start", "rest_frames",
           "blend_frames", "ik_joint_error", "ik_bones", "joint_map", "retarget_scale", "config", "version")


@dataclass(frozen=True)
class SynthConfig:
    """Everything `synthesize` needs (the CLI's options).

    Attributes:
        model: glTF path or "builtin".
        motion: BVH path.
        output: take folder to write.
        gt: ground-truth .npz path (default <output>/gt.npz).
        rig: "paper" or "ring:N".
        spec: the DoF spec the motion is retargeted onto (a YAML path or a packaged name, `model.load`), or
            None for the model's packaged default.
        seconds: clip duration to use (None: to the end of the clip).
        start: clip time (seconds, after a dropped T-pose frame) of the first clip frame.
        fps: take frame rate.
        noise: Gaussian sensor noise sigma on 0-255.
        blur: sub-frames averaged per frame for motion blur (1: none).
        codec: "h264" or "png".
        background: "chroma" or "textured".
        seed: seed of textures, colours and noise.
        masks: also write mask/<cam>/<frame:06d>.png (coverage >= 0.5).
        rest_frames, blend_frames: frames in the rest pose, then blending into the clip.
        mapping: YAML joint mapping (bvh_joint: model_bone) or None for the CMU name conventions.
        image_scale: image size factor of the rig (1 = the rig's own size; < 1 for quick tests).
        supersample: antialiasing factor.
        texture_size: side of the procedural texture in texels.
    """

    model: str
    motion: str
    output: str
    gt: str | None = None
    rig: str = "paper"
    spec: str | None = None
    seconds: float | None = None
    start: float = 0.0
    fps: float = 21.0
    noise: float = 2.0
    blur: int = 1
    codec: str = "h264"
    background: str = "chroma"
    seed: int = 0
    masks: bool = False
    rest_frames: int = 10
    blend_frames: int = 15
    mapping: str | None = None
    image_scale: float = 1.0
    supersample: int = 2
    texture_size: int = 1024


@dataclass(frozen=True, eq=False)
class SynthResult:
    """What `synthesize` wrote.

    Attributes:
        take: the take folder.
        gt: the ground-truth file.
        n_frames: frames per camera.
        cameras: the cameras.
        world_from_model: (4, 4) float64 placement of the rest pose (init.json).
        ik_joint_error_mm: median and maximum IK joint error over the clip (mm).
    """

    take: Path
    gt: Path
    n_frames: int
    cameras: tuple[Camera, ...]
    world_from_model: np.ndarray
    ik_joint_error_mm: tuple[float, float]


def _check(config: SynthConfig) -> None:
    if not config.fps > 0:
        raise InputError(f"--fps must be > 0, got {config.fps}")
    if config.seconds is not None and not config.seconds > 0:
        raise InputError(f"--seconds must be > 0, got {config.seconds}")
    if config.start < 0:
        raise InputError(f"--start must be >= 0, got {config.start}")
    if config.noise < 0:
        raise InputError(f"--noise must be >= 0, got {config.noise}")
    if config.blur < 1:
        raise InputError(f"--blur must be >= 1, got {config.blur}")
    if config.rest_frames < 1:
        raise InputError(f"--rest-frames must be >= 1 (frame 0 shows the rest pose), got {config.rest_frames}")
    if config.blend_frames < 0:
        raise InputError(f"--blend-frames must be >= 0, got {config.blend_frames}")
    if config.codec not in ("h264", "png"):
        raise InputError(f"--codec must be h264 or png, got {config.codec}")
    if config.background not in STYLES:
        raise InputError(f"--background must be one of {', '.join(STYLES)}, got {config.background}")
    if not config.image_scale > 0:
        raise InputError(f"--image-scale must be > 0, got {config.image_scale}")
    if config.supersample < 1:
        raise InputError(f"supersample must be >= 1, got {config.supersample}")


def clip_times(motion: bvh.BvhMotion, start: float, seconds: float | None, fps: float) -> np.ndarray:
    """(G,) float64 sample times (seconds from the clip's first frame) of the take's clip frames."""
    duration = (motion.n_frames - 1) * motion.frame_time
    if start >= duration:
        raise InputError(f"--start {start:g} s is beyond the clip's end ({duration:.2f} s)", motion.source or None)
    end = duration if seconds is None else min(duration, start + seconds)
    if seconds is not None and start + seconds > duration + 1e-9:
        log.warning("%s: the clip ends at %.2f s; using %.2f s from %.2f s", motion.source, duration, end - start, start)
    n = int(np.floor((end - start) * fps + 1e-9)) + 1
    return start + np.arange(n) / fps


def smoothstep(n: int) -> np.ndarray:
    """(n,) weights rising smoothly from near 0 to near 1 (excluding both ends)."""
    x = (np.arange(n) + 1.0) / (n + 1.0)
    return x * x * (3.0 - 2.0 * x)


def timeline(theta_clip: np.ndarray, rest_frames: int, blend_frames: int) -> np.ndarray:
    """(rest + blend + G, D): the rest pose, a blend into the clip's first pose, then the clip (G, D)."""
    D = theta_clip.shape[1]
    rest = np.zeros((rest_frames, D))
    blend = smoothstep(blend_frames)[:, None] * theta_clip[:1]
    return np.concatenate([rest, blend, theta_clip], axis=0)


def _yaw_world(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def place_in_room(model: BodyModel, theta: np.ndarray, half_x: float, half_y: float, margin: float = 0.6) -> np.ndarray:
    """world_from_model (4, 4): feet on z = 0, the trajectory turned and centred to fit the room.

    Args:
        model: the subject.
        theta: (F, D) the whole timeline (its root path decides the placement).
        half_x, half_y: the room's half extents (metres).
        margin: space kept between the subject's path and the walls (metres).
    """
    joints = model.joints(theta[:: max(1, theta.shape[0] // 200)])
    path_model = joints.reshape(-1, 3)
    floor = float((model.rig.vertices_rest @ model.up_axis).min())
    best = None
    for k in range(24):
        yaw = 2.0 * np.pi * k / 24.0
        R = _yaw_world(yaw) @ WORLD_FROM_MODEL_AXES
        xy = path_model @ R.T
        lo, hi = xy[:, :2].min(axis=0), xy[:, :2].max(axis=0)
        ext = 0.5 * (hi - lo)
        fit = max(ext[0] / max(half_x - margin, 1e-3), ext[1] / max(half_y - margin, 1e-3))
        # Prefer small turns from facing world -Y (towards cameras 03/04) among equally good fits.
        score = (round(fit, 2), min(yaw, 2.0 * np.pi - yaw))
        if best is None or score < best[0]:
            best = (score, R, 0.5 * (hi + lo), fit)
    _, R, centre, fit = best
    if fit > 1.0:
        log.warning("the motion spans more than the room (%.1fx the free floor); parts of it will be near the walls", fit)
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = [-centre[0], -centre[1], 0.0]
    M[2, 3] = -(R @ (model.up_axis * floor))[2]
    return M


def _frame_ranges(frames: np.ndarray) -> str:
    """'3-7, 12' from sorted frame indices."""
    out, start, prev = [], None, None
    for f in list(frames) + [None]:
        if f is not None and prev is not None and f == prev + 1:
            prev = f
            continue
        if start is not None:
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
        start = prev = f
    return ", ".join(out)


def frames_out_of_view(cameras: tuple[Camera, ...], joints_world: np.ndarray, min_fraction: float = 0.5) -> np.ndarray:
    """Frames (int64) where no camera sees at least `min_fraction` of the joints (F, B, 3) in its image."""
    F, B = joints_world.shape[:2]
    pts = joints_world.reshape(-1, 3)
    seen = np.zeros(F, dtype=bool)
    for cam in cameras:
        z = cam.to_cam(pts)[:, 2]
        uv = cam.project(pts)
        inside = (z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= cam.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= cam.height - 0.5)
        seen |= inside.reshape(F, B).mean(axis=1) >= min_fraction
    return np.flatnonzero(~seen)


def _subframe_thetas(theta: np.ndarray, f: int, n: int) -> np.ndarray:
    """(n, D) poses across frame f's exposure (times f - 1/2 ... f + 1/2, clamped to the timeline)."""
    if n == 1:
        return theta[f : f + 1]
    t = f + (np.arange(n) + 0.5) / n - 0.5
    t = np.clip(t, 0.0, theta.shape[0] - 1.0)
    i0 = np.floor(t).astype(np.int64)
    i1 = np.minimum(i0 + 1, theta.shape[0] - 1)
    w = (t - i0)[:, None]
    return (1.0 - w) * theta[i0] + w * theta[i1]


def synthesize(config: SynthConfig, progress: bool = True) -> SynthResult:
    """Write a synthetic take and its ground truth (see the module docstring)."""
    _check(config)
    parse_rig(config.rig, config.image_scale)  # a bad rig fails before the retargeting, not after it
    model = load_model(config.model, config.spec)
    if model.rig.uvs is None:
        raise InputError("the model has no texture coordinates (TEXCOORD_0); synthetic renders need them", config.model)

    motion = bvh.read_bvh(config.motion)
    if bvh.first_frame_is_tpose(motion):
        log.info("%s: frame 1 is a T-pose; skipping it", motion.source)
        motion = bvh.drop_first_frames(motion, 1)
    mapping = retarget.read_mapping(config.mapping) if config.mapping else None
    joint_map = retarget.map_joints(motion, model, mapping, config.mapping)
    times = clip_times(motion, config.start, config.seconds, config.fps)
    pose = bvh.resample_pose(bvh.forward_kinematics(motion), motion.fps, times)
    targets = retarget.joint_targets(motion, pose, joint_map, model)
    with tqdm(total=len(times), desc="retarget", unit="frame", disable=not progress) as bar:
        ik = retarget.solve_ik(model, targets, progress=bar.update)
    up = model.up_axis
    theta_clip = retarget.translate_root(model, ik.theta, up * retarget.floor_shift(model, ik.theta))
    theta = timeline(theta_clip, config.rest_frames, config.blend_frames)
    extra = dict(
        ik_joint_error=ik.joint_error,
        ik_bones=np.array([model.bone_names[b] for b in targets.bones]),
        joint_map=np.array(joint_map.names).reshape(-1, 2),
        retarget_scale=np.float64(targets.scale),
    )
    result = render_take(model, theta, config, extra_gt=extra, progress=progress)
    err = ik.joint_error * 1000.0
    return SynthResult(result.take, result.gt, result.n_frames, result.cameras, result.world_from_model,
                       (float(np.median(err)), float(err.max())))


def render_take(
    model: BodyModel, theta: np.ndarray, config: SynthConfig, extra_gt: dict | None = None, progress: bool = True
) -> SynthResult:
    """Film `model` moving through theta (F, D) with the rig of `config` and write the take and its GT.

    `config.motion` is only recorded; the motion is `theta`, whose first frames should be the rest pose
    (init.json places the rest pose). Used by `synthesize` and by procedural motions (`skintrack demo`).
    """
    _check(config)
    out = Path(config.output)
    gt_path = Path(config.gt) if config.gt else out / "gt.npz"
    cameras = parse_rig(config.rig, config.image_scale)
    room = room_for(cameras)
    if model.rig.uvs is None:
        raise InputError("the model has no texture coordinates (TEXCOORD_0); synthetic renders need them", config.model)
    up = model.up_axis
    world_from_model = place_in_room(model, theta, room.half_x, room.half_y)

    heads_model = model.joints(theta)
    heads_world = heads_model @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    lost = frames_out_of_view(cameras, heads_world)
    if lost.size:
        log.warning("the subject is out of every camera's view in frames %s", _frame_ranges(lost))

    texture = body_texture(model.rig, config.texture_size, config.seed, int(np.argmax(np.abs(up))))
    appearance = Appearance(model.rig.triangles.astype(np.int64), model.rig.uvs, texture.image)
    backgrounds = [render_room(cam, room, config.background, config.seed) for cam in cameras]
    rng = np.random.default_rng(config.seed + 1)

    out.mkdir(parents=True, exist_ok=True)
    write_calibration(out, cameras)
    write_init(out / "init.json", world_from_model)
    if config.codec == "png":
        # Image sequences carry no frame rate: a minimal take.json gives it (EasyMocap file names).
        write_json_atomic(out / "take.json", {"format": "skintrack-take", "version": 1, "fps": config.fps})
    _film(model, theta, config, cameras, world_from_model, appearance, backgrounds, rng, progress)
    _save_ground_truth(gt_path, model, theta, config, cameras, heads_world, world_from_model, extra_gt)
    return SynthResult(out, gt_path, theta.shape[0], cameras, world_from_model, (0.0, 0.0))


def _film(model: BodyModel, theta: np.ndarray, config: SynthConfig, cameras: tuple[Camera, ...],
          world_from_model: np.ndarray, appearance: Appearance, backgrounds: list[np.ndarray], rng: np.random.Generator,
          progress: bool) -> None:
    """Render every frame of theta (F, D) in every camera and write the videos (or image folders) and,
    with `config.masks`, the masks into `config.output`.

    Args:
        world_from_model: (4, 4) float64 the model's placement.
        backgrounds: (C,) (H, W, 3) images of the room behind the subject, one per camera.
        rng: the sensor noise's generator (drawn from frame by frame, camera by camera).
    """
    out = Path(config.output)
    F = theta.shape[0]
    with contextlib.ExitStack() as stack:
        writers = []
        for cam in cameras:
            target = out / "videos" / f"{cam.name}.mp4" if config.codec == "h264" else out / "images" / cam.name
            writers.append(stack.enter_context(VideoWriter(target, config.fps, config.codec, crf=18)))
        bar = stack.enter_context(tqdm(total=F * len(cameras), desc="render", unit="view", disable=not progress))
        for f in range(F):
            subs = _subframe_thetas(theta, f, config.blur)
            surfaces = [posed_surface(v, world_from_model, appearance.triangles) for v in model.pose(subs).vertices]
            for c, cam in enumerate(cameras):
                acc = np.zeros((cam.height, cam.width, 3), np.float32)
                cov = np.zeros((cam.height, cam.width), np.float32)
                for verts, normals in surfaces:
                    view = render_view(cam, backgrounds[c], verts, normals, appearance, config.supersample)
                    acc += view.image
                    cov += view.coverage
                acc /= len(surfaces)
                cov /= len(surfaces)
                writers[c].write(finish(acc, config.noise, rng))
                if config.masks:
                    _write_mask(out / "mask" / cam.name / f"{f:06d}.png", cov >= 0.5)
                bar.update(1)


def _save_ground_truth(gt_path: Path, model: BodyModel, theta: np.ndarray, config: SynthConfig,
                       cameras: tuple[Camera, ...], heads_world: np.ndarray, world_from_model: np.ndarray,
                       extra_gt: dict | None) -> None:
    """Write the ground-truth .npz (`GT_KEYS`; `extra_gt` adds the retargeting's entries), atomically.

    Args:
        theta: (F, D) float64 poses.
        heads_world: (F, B, 3) float64 bone heads, world frame, metres.
        world_from_model: (4, 4) float64 the model's placement.
    """
    save_npz_atomic(
        gt_path,
        theta=theta,
        dof_names=np.array(model.dof_names),
        bone_names=np.array(model.bone_names),
        bone_heads_world=heads_world,
        fps=np.float64(config.fps),
        K=np.stack([c.K for c in cameras]),
        dist=np.stack([np.resize(c.dist, 5) for c in cameras]),
        cam_from_world=np.stack([c.cam_from_world for c in cameras]),
        camera_names=np.array([c.name for c in cameras]),
        image_size=np.array([[c.width, c.height] for c in cameras], dtype=np.int64),
        world_from_model=world_from_model,
        model=np.array(str(config.model)),
        motion=np.array(str(config.motion)),
        start=np.float64(config.start),
        rest_frames=np.int64(config.rest_frames),
        blend_frames=np.int64(config.blend_frames),
        config=np.array(repr(asdict(config))),
        version=np.array(__version__),
        **(extra_gt or {}),
    )


def _write_mask(path: Path, mask: np.ndarray) -> None:
    """Write a (H, W) bool mask as a {0, 255} PNG, atomically."""
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), mask.astype(np.uint8) * 255):
            raise InputError("cannot write mask", path)
