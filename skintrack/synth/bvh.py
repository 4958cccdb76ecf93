"""BVH motion capture files: reader, forward kinematics, T-pose frame detection and resampling.

A BVH file has a HIERARCHY (joints with an OFFSET from their parent, CHANNELS, End Sites) and a
MOTION section (one line of channel values per frame). Rotation channels of a joint apply in the
order they are listed, as intrinsic rotations: ``Zrotation Yrotation Xrotation`` gives
``R = Rz(z) @ Ry(y) @ Rx(x)``; angles are in degrees in the file. A joint's local translation is its
OFFSET plus its position channels (roots only, in practice). Positions are in the file's own unit
and axes (CMU: Y up); nothing is converted here.

Frames of the BVH are called ``bvh`` in transform names: ``bvh_from_joint``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from skintrack.errors import InputError, require_file

log = logging.getLogger(__name__)

_ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
_POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
_VALID_CHANNELS = _ROTATION_CHANNELS + _POSITION_CHANNELS


@dataclass(frozen=True, eq=False)
class BvhMotion:
    """A parsed BVH clip.

    Attributes:
        joint_names: (J,) joint names in file order (parents before children).
        parents: (J,) int64 parent index, -1 for a root.
        offsets: (J, 3) float64 OFFSET of each joint in its parent's frame, file units.
        channels: (J,) tuples of channel names per joint, in file order.
        frames: (F, n_channels) float64 channel values, degrees for rotations, file units for positions.
        frame_time: seconds between frames.
        end_parents: (E,) int64 joint carrying each End Site.
        end_offsets: (E, 3) float64 End Site OFFSET in its joint's frame.
        source: the file read, for messages.
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frames: np.ndarray
    frame_time: float
    end_parents: np.ndarray
    end_offsets: np.ndarray
    source: str = ""

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def channel_starts(self) -> np.ndarray:
        """(J,) int64 column of each joint's first channel in `frames`."""
        counts = np.array([len(c) for c in self.channels], dtype=np.int64)
        return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)

    def joint_index(self, name: str) -> int:
        """Index of joint `name` (KeyError if absent)."""
        return self.joint_names.index(name)


@dataclass(frozen=True, eq=False)
class BvhPose:
    """Forward kinematics of a clip, file units and axes.

    Attributes:
        positions: (F, J, 3) float64 joint positions (each joint's origin), bvh frame.
        rotations: (F, J, 3, 3) float64 bvh_from_joint rotations.
        end_positions: (F, E, 3) float64 End Site positions, bvh frame.
    """

    positions: np.ndarray
    rotations: np.ndarray
    end_positions: np.ndarray


#: Frame times accepted (seconds): motion capture runs at 24-480 frames/s, keyframed clips at a few.
#: A clip is resampled to the take's rate over its duration, so an absurd frame time is refused here.
MIN_FRAME_TIME, MAX_FRAME_TIME = 1e-4, 10.0
#: Largest BVH file read (the shared CMU clips are 0.1-2 MB; an hour at 120 frames/s is about 250 MB).
MAX_BVH_BYTES = 512 * 1024 * 1024


def _tokens(lines: list[str], path: Path):
    """Yield (line_number, token) over header lines (1-based line numbers)."""
    for number, line in enumerate(lines, start=1):
        for tok in line.split():
            yield number, tok


class _TokenCursor:
    """Reads the HIERARCHY's tokens in order; running out of them is an `InputError`.

    Holds (line_number, token) pairs, line numbers 1-based in the whole file.
    """

    def __init__(self, tokens: list[tuple[int, str]], path: Path):
        self.tokens = tokens
        self.path = path
        self.pos = 0

    def more(self) -> bool:
        """True while tokens are left."""
        return self.pos < len(self.tokens)

    def take(self) -> tuple[int, str]:
        """The next (line_number, token)."""
        if self.pos >= len(self.tokens):
            raise InputError("bad BVH header: unexpected end of HIERARCHY", self.path)
        self.pos += 1
        return self.tokens[self.pos - 1]

    def expect(self, word: str) -> int:
        """Take the next token, which must be `word`; its line number."""
        number, tok = self.take()
        if tok != word:
            raise InputError(f"bad BVH header at line {number}: expected '{word}', found '{tok}'", self.path)
        return number

    def floats(self, n: int) -> list[float]:
        """The next `n` tokens as numbers."""
        out = []
        for _ in range(n):
            number, tok = self.take()
            try:
                out.append(float(tok))
            except ValueError:
                raise InputError(f"bad BVH header at line {number}: '{tok}' is not a number", self.path) from None
        return out


@dataclass(frozen=True, eq=False)
class _Hierarchy:
    """The HIERARCHY as it is parsed (lists that grow joint by joint; `BvhMotion` documents each)."""

    names: list[str] = field(default_factory=list)
    parents: list[int] = field(default_factory=list)
    offsets: list[list[float]] = field(default_factory=list)
    channels: list[tuple[str, ...]] = field(default_factory=list)
    end_parents: list[int] = field(default_factory=list)
    end_offsets: list[list[float]] = field(default_factory=list)


def read_bvh(path: str | Path) -> BvhMotion:
    """Read a BVH file (any channel order, End Sites, CRLF/LF/mixed line endings).

    Raises:
        InputError: missing file, bad header, a frame line whose number of values does not match
            the channels (names the line), non-finite values.
    """
    from skintrack.documents import read_bytes

    p = require_file(path, "BVH file")
    text = read_bytes(p, "BVH file", MAX_BVH_BYTES).decode("utf-8", errors="replace")
    lines = text.splitlines()
    motion_line = _motion_line(lines, p)
    hierarchy = _parse_hierarchy(lines[1:motion_line], p)
    frames_line = motion_line + 1
    n_declared, dt = _motion_header(lines, frames_line, p)
    n_channels = sum(len(c) for c in hierarchy.channels)
    frames = _read_frames(lines, frames_line + 2, n_channels, p)
    if len(frames) != n_declared:
        log.warning("%s: header declares %d frames, file has %d; using %d", p, n_declared, len(frames), len(frames))
    return BvhMotion(
        joint_names=tuple(hierarchy.names),
        parents=np.array(hierarchy.parents, dtype=np.int64),
        offsets=np.array(hierarchy.offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(hierarchy.channels),
        frames=frames,
        frame_time=dt,
        end_parents=np.array(hierarchy.end_parents, dtype=np.int64),
        end_offsets=np.array(hierarchy.end_offsets, dtype=np.float64).reshape(-1, 3),
        source=str(p),
    )


def _motion_line(lines: list[str], path: Path) -> int:
    """Index (0-based) of the MOTION line, after checking that the file starts with HIERARCHY."""
    motion_line = next((i for i, s in enumerate(lines) if s.strip().upper() == "MOTION"), None)
    if not lines or lines[0].strip().upper() != "HIERARCHY":
        raise InputError("not a BVH file: the first line is not HIERARCHY", path)
    if motion_line is None:
        raise InputError("bad BVH header: no MOTION section", path)
    return motion_line


def _parse_hierarchy(header: list[str], path: Path) -> _Hierarchy:
    """Joints, channels and End Sites of the HIERARCHY lines `header` (the file's lines 2 to MOTION)."""
    cursor = _TokenCursor([(n + 1, t) for n, t in _tokens(header, path)], path)
    hierarchy = _Hierarchy()
    # Stack of (joint index or -2 for End Site) for open braces.
    stack: list[int] = []
    while cursor.more():
        number, tok = cursor.take()
        key = tok.upper()
        if key in ("ROOT", "JOINT"):
            _read_joint(cursor, hierarchy, stack, key, number)
        elif key == "END":
            _read_end_site(cursor, hierarchy, stack, number)
        elif tok == "}":
            if not stack:
                raise InputError(f"bad BVH header at line {number}: unmatched '}}'", path)
            stack.pop()
        else:
            raise InputError(f"bad BVH header at line {number}: unexpected '{tok}'", path)
    if stack:
        raise InputError("bad BVH header: unclosed '{' in HIERARCHY", path)
    if not hierarchy.names:
        raise InputError("bad BVH header: no joints", path)
    return hierarchy


def _read_joint(cursor: _TokenCursor, hierarchy: _Hierarchy, stack: list[int], key: str, number: int) -> None:
    """A ROOT or JOINT (`key`, on line `number`) up to its CHANNELS; its brace stays open on `stack`."""
    p = cursor.path
    if key == "JOINT" and not stack:
        raise InputError(f"bad BVH header at line {number}: JOINT outside a ROOT", p)
    if key == "ROOT" and stack:
        raise InputError(f"bad BVH header at line {number}: ROOT inside another joint", p)
    _, name = cursor.take()
    if name in hierarchy.names:
        raise InputError(f"bad BVH header at line {number}: joint '{name}' appears twice", p)
    parent = stack[-1] if stack else -1
    if parent == -2:
        raise InputError(f"bad BVH header at line {number}: JOINT inside an End Site", p)
    cursor.expect("{")
    cursor.expect("OFFSET")
    offset = cursor.floats(3)
    channels = _read_channels(cursor)
    hierarchy.names.append(name)
    hierarchy.parents.append(parent)
    hierarchy.offsets.append(offset)
    hierarchy.channels.append(channels)
    stack.append(len(hierarchy.names) - 1)


def _read_channels(cursor: _TokenCursor) -> tuple[str, ...]:
    """``CHANNELS n name...``: the channel names, each known and none repeated."""
    p = cursor.path
    cnum = cursor.expect("CHANNELS")
    _, count_tok = cursor.take()
    try:
        count = int(count_tok)
    except ValueError:
        raise InputError(f"bad BVH header at line {cnum}: bad channel count '{count_tok}'", p) from None
    chans = []
    for _ in range(count):
        n2, ch = cursor.take()
        if ch not in _VALID_CHANNELS:
            raise InputError(f"bad BVH header at line {n2}: unknown channel '{ch}'", p)
        chans.append(ch)
    if len(set(chans)) != len(chans):
        raise InputError(f"bad BVH header at line {cnum}: repeated channel", p)
    return tuple(chans)


def _read_end_site(cursor: _TokenCursor, hierarchy: _Hierarchy, stack: list[int], number: int) -> None:
    """``End Site { OFFSET x y z }`` (``End`` on line `number`) of the joint open on top of `stack`."""
    _, site = cursor.take()
    if site.upper() != "SITE" or not stack or stack[-1] < 0:
        raise InputError(f"bad BVH header at line {number}: misplaced End Site", cursor.path)
    joint = stack[-1]
    cursor.expect("{")
    cursor.expect("OFFSET")
    hierarchy.end_offsets.append(cursor.floats(3))
    hierarchy.end_parents.append(joint)
    stack.append(-2)
    cursor.expect("}")
    stack.pop()


def _motion_header(lines: list[str], frames_line: int, path: Path) -> tuple[int, float]:
    """The declared frame count and the frame time (seconds) from the ``Frames:`` line `frames_line`
    (0-based) and the ``Frame Time:`` line after it."""
    n_declared = _header_value(lines, frames_line, "Frames:", path)
    frame_time = _header_value(lines, frames_line + 1, "Frame Time:", path)
    try:
        n_declared_int = int(n_declared)
    except ValueError:
        raise InputError(f"bad BVH header at line {frames_line + 1}: bad frame count '{n_declared}'", path) from None
    try:
        dt = float(frame_time)
    except ValueError:
        raise InputError(f"bad BVH header at line {frames_line + 2}: bad frame time '{frame_time}'", path) from None
    if not np.isfinite(dt) or not MIN_FRAME_TIME <= dt <= MAX_FRAME_TIME:
        raise InputError(f"bad BVH header at line {frames_line + 2}: frame time must be {MIN_FRAME_TIME:g}-"
                         f"{MAX_FRAME_TIME:g} s, got {frame_time}", path)
    return n_declared_int, dt


def _read_frames(lines: list[str], first: int, n_channels: int, path: Path) -> np.ndarray:
    """(F, n_channels) float64 channel values of the frame lines from index `first` (0-based) on.

    Blank lines are skipped; every other line must hold `n_channels` finite numbers.
    """
    rows: list[np.ndarray] = []
    for i in range(first, len(lines)):
        s = lines[i]
        if not s.strip():
            continue
        try:
            values = np.array(s.split(), dtype=np.float64)
        except ValueError:
            raise InputError(f"frame line {i + 1} has a value that is not a number", path) from None
        if values.size != n_channels:
            raise InputError(
                f"frame line {i + 1} has {values.size} values but the hierarchy declares {n_channels} channels", path
            )
        rows.append(values)
    if not rows:
        raise InputError("BVH file has no frames", path)
    frames = np.stack(rows)
    if not np.all(np.isfinite(frames)):
        bad = int(np.argwhere(~np.isfinite(frames))[0, 0])
        raise InputError(f"frame {bad + 1} has a non-finite value", path)
    return frames


def _header_value(lines: list[str], index: int, key: str, path: Path) -> str:
    """The text after `key` on line `index` (0-based) of the MOTION header."""
    if index >= len(lines) or not lines[index].strip().lower().startswith(key.lower()):
        raise InputError(f"bad BVH header at line {index + 1}: expected '{key}'", path)
    return lines[index].strip()[len(key):].strip()


def _axis_rotations(axis: int, angles_rad: np.ndarray) -> np.ndarray:
    """(F,) angles about coordinate axis `axis` -> (F, 3, 3) rotation matrices."""
    c, s = np.cos(angles_rad), np.sin(angles_rad)
    R = np.zeros(angles_rad.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def local_transforms(motion: BvhMotion) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame local rotation and translation of every joint.

    Returns:
        parent_from_joint rotations (F, J, 3, 3) float64 and translations (F, J, 3) float64
        (OFFSET plus position channels), file units.
    """
    F, J = motion.n_frames, motion.n_joints
    R = np.broadcast_to(np.eye(3), (F, J, 3, 3)).copy()
    t = np.broadcast_to(motion.offsets, (F, J, 3)).copy()
    starts = motion.channel_starts
    for j, chans in enumerate(motion.channels):
        for k, ch in enumerate(chans):
            col = motion.frames[:, starts[j] + k]
            if ch in _POSITION_CHANNELS:
                t[:, j, _POSITION_CHANNELS.index(ch)] += col
            else:
                R[:, j] = R[:, j] @ _axis_rotations(_ROTATION_CHANNELS.index(ch), np.deg2rad(col))
    return R, t


def forward_kinematics(motion: BvhMotion) -> BvhPose:
    """Joint and End Site positions and global rotations for every frame (file units, bvh frame)."""
    R_local, t_local = local_transforms(motion)
    F, J = motion.n_frames, motion.n_joints
    R = np.empty((F, J, 3, 3))
    p = np.empty((F, J, 3))
    for j in range(J):
        a = motion.parents[j]
        if a < 0:
            R[:, j] = R_local[:, j]
            p[:, j] = t_local[:, j]
        else:
            R[:, j] = R[:, a] @ R_local[:, j]
            p[:, j] = p[:, a] + np.einsum("fij,fj->fi", R[:, a], t_local[:, j])
    if motion.end_parents.size:
        ends = p[:, motion.end_parents] + np.einsum("feij,ej->fei", R[:, motion.end_parents], motion.end_offsets)
    else:
        ends = np.zeros((F, 0, 3))
    return BvhPose(positions=p, rotations=R, end_positions=ends)


def joint_positions(motion: BvhMotion) -> np.ndarray:
    """(F, J, 3) float64 joint positions, file units and axes."""
    return forward_kinematics(motion).positions


def first_frame_is_tpose(motion: BvhMotion) -> bool:
    """True when frame 1 is a calibration T-pose that does not belong to the motion.

    Detected as all-zero joint rotations in frame 1 (FBX-converted files), or as a jump of the
    root-relative joint positions between frames 1 and 2 far above the clip's frame-to-frame motion.
    """
    if motion.n_frames < 3:
        return False
    starts = motion.channel_starts
    rot_cols = [
        starts[j] + k
        for j, chans in enumerate(motion.channels)
        if motion.parents[j] >= 0
        for k, ch in enumerate(chans)
        if ch in _ROTATION_CHANNELS
    ]
    if rot_cols and np.all(np.abs(motion.frames[0, rot_cols]) < 1e-3) and np.any(np.abs(motion.frames[1, rot_cols]) > 0.1):
        return True
    n = min(motion.n_frames, 60)
    head = replace(motion, frames=motion.frames[:n])
    pos = joint_positions(head)
    rel = pos - pos[:, :1]
    size = float(np.ptp(rel[0], axis=0).max()) or 1.0
    step = np.linalg.norm(np.diff(rel, axis=0), axis=-1).max(axis=1) / size
    first, rest = step[0], np.median(step[1:])
    return bool(first > 0.05 and first > 20.0 * rest)


def drop_first_frames(motion: BvhMotion, n: int) -> BvhMotion:
    """The clip without its first `n` frames."""
    if n <= 0:
        return motion
    if n >= motion.n_frames:
        raise InputError(f"cannot drop {n} frames from a clip of {motion.n_frames}", motion.source or None)
    return replace(motion, frames=motion.frames[n:])


def resample_positions(positions: np.ndarray, src_fps: float, times: np.ndarray) -> np.ndarray:
    """Linearly interpolate per-frame points at new times.

    Args:
        positions: (F, N, 3) float64 points per source frame (frame i at time i / src_fps).
        src_fps: source frame rate, frames per second.
        times: (G,) float64 sample times in seconds, within [0, (F - 1) / src_fps].

    Returns:
        (G, N, 3) float64 interpolated points.
    """
    x = np.asarray(times, dtype=np.float64) * src_fps
    i0 = np.clip(np.floor(x).astype(np.int64), 0, positions.shape[0] - 1)
    i1 = np.minimum(i0 + 1, positions.shape[0] - 1)
    w = np.clip(x - i0, 0.0, 1.0)[:, None, None]
    return (1.0 - w) * positions[i0] + w * positions[i1]


def resample_rotations(rotations: np.ndarray, src_fps: float, times: np.ndarray) -> np.ndarray:
    """Interpolate per-frame rotation matrices at new times (blend of the neighbours, made orthonormal).

    Args:
        rotations: (F, N, 3, 3) float64 rotations per source frame.
        src_fps: source frame rate.
        times: (G,) float64 sample times in seconds.

    Returns:
        (G, N, 3, 3) float64 rotation matrices (the nearest rotation to the linear blend, by SVD;
        equal to spherical interpolation to second order in the angle between neighbours).
    """
    x = np.asarray(times, dtype=np.float64) * src_fps
    i0 = np.clip(np.floor(x).astype(np.int64), 0, rotations.shape[0] - 1)
    i1 = np.minimum(i0 + 1, rotations.shape[0] - 1)
    w = np.clip(x - i0, 0.0, 1.0)[:, None, None, None]
    M = (1.0 - w) * rotations[i0] + w * rotations[i1]
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def resample_pose(pose: BvhPose, src_fps: float, times: np.ndarray) -> BvhPose:
    """`BvhPose` at new times (seconds from the clip's first frame): positions, rotations, End Sites."""
    return BvhPose(
        positions=resample_positions(pose.positions, src_fps, times),
        rotations=resample_rotations(pose.rotations, src_fps, times),
        end_positions=resample_positions(pose.end_positions, src_fps, times),
    )
