"""BVH reader: shared clips, channel orders, End Sites, line endings, errors, FK sanity, T-pose, resampling."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.geometry import so3
from skintrack.synth import bvh
from tests.conftest import shared_path

CLIPS = [
    ("cmu_01_01_forward_jumps.bvh", 2752, 31, True),
    ("cmu_09_11_run.bvh", 166, 31, True),
    ("cmu_131_01_walk.bvh", 994, 31, False),
    ("cmu_131_03_hop.bvh", 1102, 31, False),
    ("cmu_49_08_cartwheels.bvh", 576, 31, True),
    ("cmu_55_01_dance_whirl.bvh", 1807, 31, True),
    ("cmu_85_04_breakdance_footwork_neo.bvh", 617, 22, False),
    ("cmu_85_14_breakdance_flips_neo.bvh", 700, 22, False),
]


@pytest.mark.parametrize("name,n_frames,n_joints,tpose", CLIPS)
def test_shared_clips_parse_with_constant_bone_lengths(name, n_frames, n_joints, tpose):
    motion = bvh.read_bvh(shared_path("motions", name))
    assert motion.n_frames == n_frames
    assert motion.n_joints == n_joints
    assert motion.frames.shape == (n_frames, sum(len(c) for c in motion.channels))
    pose = bvh.forward_kinematics(motion)
    p = pose.positions
    child = np.arange(1, motion.n_joints)
    lengths = np.linalg.norm(p[:, child] - p[:, motion.parents[child]], axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(np.linalg.norm(motion.offsets[child], axis=-1), lengths.shape), atol=1e-9)
    # Rotations stay orthonormal.
    R = pose.rotations[::50]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-10)
    assert bvh.first_frame_is_tpose(motion) == tpose


TINY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT Thigh
  {
    OFFSET 1 0 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    JOINT Shin
    {
      OFFSET 0 -2 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -3 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.01
1 2 3 0 0 0 0 0 0 0 0 0
0 5 0 90 30 -20 45 10 -60 15 25 35
"""


def _rot(axis: str, deg: float) -> np.ndarray:
    e = {"X": [1.0, 0, 0], "Y": [0, 1.0, 0], "Z": [0, 0, 1.0]}[axis]
    return so3.exp(np.deg2rad(deg) * np.array(e))


def test_tiny_bvh_channel_orders_and_end_site(tmp_path):
    path = tmp_path / "tiny.bvh"
    # Mixed line endings: CRLF in the header, LF in the rest.
    head, rest = TINY.split("MOTION\n")
    path.write_bytes(head.replace("\n", "\r\n").encode() + b"MOTION\n" + rest.encode())
    motion = bvh.read_bvh(path)
    assert motion.joint_names == ("Hips", "Thigh", "Shin")
    assert list(motion.parents) == [-1, 0, 1]
    assert motion.frame_time == pytest.approx(0.01)
    assert motion.end_parents.tolist() == [2]
    pose = bvh.forward_kinematics(motion)
    np.testing.assert_allclose(pose.positions[0], [[1, 2, 3], [2, 2, 3], [2, 0, 3]], atol=1e-12)
    np.testing.assert_allclose(pose.end_positions[0], [[2, -3, 3]], atol=1e-12)
    R0 = _rot("Y", 90) @ _rot("X", 30) @ _rot("Z", -20)
    R1 = R0 @ _rot("X", 45) @ _rot("Z", 10) @ _rot("Y", -60)
    R2 = R1 @ _rot("Z", 15) @ _rot("X", 25) @ _rot("Y", 35)
    root = np.array([0.0, 5.0, 0.0])
    thigh = root + R0 @ [1.0, 0, 0]
    shin = thigh + R1 @ [0, -2.0, 0]
    end = shin + R2 @ [0, -3.0, 0]
    np.testing.assert_allclose(pose.positions[1], [root, thigh, shin], atol=1e-12)
    np.testing.assert_allclose(pose.rotations[1, 2], R2, atol=1e-12)
    np.testing.assert_allclose(pose.end_positions[1, 0], end, atol=1e-12)


def test_frame_line_with_wrong_count_names_the_line(tmp_path):
    path = tmp_path / "bad.bvh"
    path.write_text(TINY.replace("0 5 0 90 30 -20 45 10 -60 15 25 35", "0 5 0 90 30 -20 45 10 -60 15 25"))
    with pytest.raises(InputError) as err:
        bvh.read_bvh(path)
    msg = str(err.value)
    assert "line 25" in msg and "11 values" in msg and "12 channels" in msg and "bad.bvh" in msg
    assert "\n" not in msg


@pytest.mark.parametrize(
    "broken,what",
    [
        (lambda s: s.replace("HIERARCHY", "HIERARCHIE"), "HIERARCHY"),
        (lambda s: s.replace("MOTION", "MOTIONS"), "MOTION"),
        (lambda s: s.replace("CHANNELS 3 Xrotation", "CHANNELS 3 Wrotation"), "unknown channel"),
        (lambda s: s.replace("OFFSET 1 0 0", "OFFSET 1 zero 0"), "not a number"),
        (lambda s: s.replace("Frame Time: 0.01", "Frame Time: 0"), "frame time"),
        # 1e6 s a frame: resampled to a take's rate this reached 3.6 GB in a minute.
        (lambda s: s.replace("Frame Time: 0.01", "Frame Time: 1e6"), "frame time must be 0.0001-10 s"),
        (lambda s: s.replace("Frame Time: 0.01", "Frame Time: " + "9" * 5000), "frame time"),
        (lambda s: s.replace("      }\n    }\n  }\n}", "      }\n    }\n  }"), "unclosed"),
    ],
)
def test_bad_header_raises_input_error_naming_the_file(tmp_path, broken, what):
    path = tmp_path / "broken.bvh"
    path.write_text(broken(TINY))
    with pytest.raises(InputError) as err:
        bvh.read_bvh(path)
    assert what in str(err.value) and "broken.bvh" in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        bvh.read_bvh(tmp_path / "nope.bvh")


def test_tpose_detection_and_drop(tmp_path):
    path = tmp_path / "tiny.bvh"
    rows = ["0 5 0 0 0 0 0 0 0 0 0 0"] + [f"0 5 0 0 0 0 {40 + i} 0 0 {20 + i} 0 0" for i in range(10)]
    text = TINY.split("Frames:")[0] + f"Frames: {len(rows)}\nFrame Time: 0.01\n" + "\n".join(rows) + "\n"
    path.write_text(text)
    motion = bvh.read_bvh(path)
    assert bvh.first_frame_is_tpose(motion)
    dropped = bvh.drop_first_frames(motion, 1)
    assert dropped.n_frames == 10 and not bvh.first_frame_is_tpose(dropped)


def test_resample_positions_is_linear_interpolation():
    pts = np.arange(4 * 2 * 3, dtype=np.float64).reshape(4, 2, 3) ** 1.5
    out = bvh.resample_positions(pts, 10.0, np.array([0.0, 0.05, 0.1, 0.3]))
    np.testing.assert_allclose(out[0], pts[0])
    np.testing.assert_allclose(out[1], 0.5 * (pts[0] + pts[1]))
    np.testing.assert_allclose(out[2], pts[1])
    np.testing.assert_allclose(out[3], pts[3])
