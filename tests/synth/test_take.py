"""A tiny synthetic take through the CLI, read back by open_take; rigs, room, texture, timeline, CLI errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from skintrack.cli import main
from skintrack.errors import InputError
from skintrack.model.load import load_model
from skintrack.synth import rigs
from skintrack.synth.background import ray_box_hits, render_room
from skintrack.synth.take_writer import frames_out_of_view, smoothstep, timeline
from skintrack.synth.texture import REGION_NAMES, body_texture
from skintrack.take import open_take, read_init
from tests.conftest import shared_path


@pytest.fixture(scope="module")
def tiny_take(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "take"
    motion = shared_path("motions", "cmu_131_01_walk.bvh")
    code = main([
        "-q", "synth", "--model", "builtin", "--motion", str(motion), "-o", str(out), "--rig", "ring:2",
        "--image-scale", "0.25", "--seconds", "0.05", "--start", "1.0", "--rest-frames", "2", "--blend-frames", "1",
        "--masks", "--blur", "2",
    ])
    assert code == 0
    return out


def test_tiny_take_reads_back(tiny_take):
    take = open_take(tiny_take)
    gt = np.load(tiny_take / "gt.npz")
    assert take.n_frames == 5 and gt["theta"].shape[0] == 5
    assert take.camera_names == ("01", "02")
    np.testing.assert_allclose(read_init(tiny_take / "init.json").world_from_model, gt["world_from_model"], atol=1e-12)
    assert np.all(gt["theta"][0] == 0.0)
    assert tuple(gt["dof_names"]) == load_model("builtin").dof_names
    np.testing.assert_allclose(gt["cam_from_world"][0], take.cameras[0].cam_from_world, atol=1e-9)
    # The subject stands on the floor at frame 0.
    assert gt["bone_heads_world"].shape == (5, len(gt["bone_names"]), 3)
    frames = list(take.frames(0, 5))
    assert len(frames) == 5
    for c, cam in enumerate(take.cameras):
        for f, frame in enumerate(frames):
            img = frame.images[c]
            assert img.shape == (cam.height, cam.width, 3)
            mask = cv2.imread(str(tiny_take / "mask" / cam.name / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
            inside = mask > 0
            assert 0.005 < inside.mean() < 0.5
            # The subject's pixels are not the chroma blue of the room.
            sub, bg = img[inside].astype(float), img[~inside].astype(float)
            blue = lambda p: np.mean(p[:, 0] - 0.5 * (p[:, 1] + p[:, 2]))  # noqa: E731
            assert blue(bg) > 60 and blue(sub) < blue(bg) - 40
            # GT joints project inside the silhouette's box.
            uv = cam.project(gt["bone_heads_world"][f])
            ys, xs = np.nonzero(inside)
            assert np.all((uv[:, 0] > xs.min() - 3) & (uv[:, 0] < xs.max() + 3))
            assert np.all((uv[:, 1] > ys.min() - 3) & (uv[:, 1] < ys.max() + 3))


def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    motion = shared_path("motions", "cmu_131_01_walk.bvh")
    for extra, what in ((["--rig", "circle"], "unknown rig"), (["--start", "99"], "beyond the clip")):
        code = main(["synth", "--model", "builtin", "--motion", str(motion), "-o", str(tmp_path / "t"), *extra])
        err = capsys.readouterr().err.strip()
        assert code == 2 and what in err and "\n" not in err
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n1 2\n")
    code = main(["synth", "--model", "builtin", "--motion", str(bad), "-o", str(tmp_path / "t")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "frame line 10" in err and "\n" not in err


def test_paper_rig_matches_the_sample_take_geometry():
    cams = rigs.paper_rig()
    assert [c.name for c in cams] == ["01", "02", "03", "04"]
    assert [c.focal[0] for c in cams] == [968.0, 968.0, 968.0, 753.0]
    room = rigs.room_for(cams)
    assert 22.0 < room.area < 26.0
    for c in cams:
        assert (c.width, c.height) == (1034, 778)
        uv = c.project(rigs.LOOK_AT_WORLD[None])[0]
        np.testing.assert_allclose(uv, c.K[:2, 2], atol=1e-9)
    sample = open_take(shared_path("takes", "walk_131_01"))
    for ours, theirs in zip(cams, sample.cameras):
        np.testing.assert_allclose(ours.cam_from_world, theirs.cam_from_world, atol=1e-9)
        np.testing.assert_allclose(ours.K, theirs.K, atol=1e-9)


def test_ring_rig_and_room_contains_cameras():
    cams = rigs.ring_rig(6)
    room = rigs.room_for(cams)
    for c in cams:
        assert abs(c.center_world[2] - rigs.RING_HEIGHT) < 1e-12
        assert abs(c.center_world[0]) < room.half_x and abs(c.center_world[1]) < room.half_y
    with pytest.raises(InputError):
        rigs.parse_rig("ring:x")


def test_ray_box_hits_are_on_the_walls():
    room = rigs.Room()
    rng = np.random.default_rng(3)
    d = rng.standard_normal((500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts, face = ray_box_hits(np.array([0.3, -0.2, 1.5]), d, room)
    on = np.stack([np.abs(pts[:, 2]) < 1e-9, np.abs(pts[:, 2] - room.height) < 1e-9,
                   np.abs(pts[:, 0] - room.half_x) < 1e-9, np.abs(pts[:, 0] + room.half_x) < 1e-9,
                   np.abs(pts[:, 1] - room.half_y) < 1e-9, np.abs(pts[:, 1] + room.half_y) < 1e-9], axis=1)
    assert np.all(on[np.arange(500), face])
    assert np.all(np.abs(pts[:, 0]) <= room.half_x + 1e-9) and np.all(np.abs(pts[:, 1]) <= room.half_y + 1e-9)


def test_room_images_differ_by_style_and_are_blue_for_chroma():
    cam = rigs.paper_rig(0.125)[0]
    room = rigs.room_for((cam,))
    chroma = render_room(cam, room, "chroma")
    textured = render_room(cam, room, "textured")
    assert chroma.shape == (cam.height, cam.width, 3)
    b, g, r = chroma.reshape(-1, 3).mean(axis=0)
    assert b > 2.5 * g and b > 2.5 * r
    assert np.abs(chroma - textured).mean() > 30
    with pytest.raises(InputError):
        render_room(cam, room, "plaid")


def test_texture_regions_cover_the_body():
    model = load_model("builtin")
    tex = body_texture(model.rig, 256, seed=1)
    counts = np.bincount(tex.vertex_region, minlength=len(REGION_NAMES))
    assert np.all(counts[:4] > 0), dict(zip(REGION_NAMES, counts))
    assert tex.image.shape == (256, 256, 3) and tex.image.dtype == np.uint8
    # Trackable detail: the texture is not flat.
    assert tex.image.std() > 20


def test_timeline_rest_blend_clip():
    clip = np.linspace(0.5, 1.0, 4)[:, None] * np.ones((4, 3))
    th = timeline(clip, 2, 3)
    assert th.shape == (9, 3)
    assert np.all(th[:2] == 0)
    w = smoothstep(3)
    assert np.all(np.diff(w) > 0) and 0 < w[0] and w[-1] < 1
    np.testing.assert_allclose(th[5:], clip)


def test_frames_out_of_view():
    cams = rigs.paper_rig(0.25)
    joints = np.zeros((3, 4, 3))
    joints[:, :, 2] = 1.0
    joints[1] += [0.0, 0.0, 50.0]
    assert frames_out_of_view(cams, joints).tolist() == [1]
