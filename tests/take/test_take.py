import json
import logging

import numpy as np
import pytest

from skintrack.camera.calibration import write_json_calibration
from skintrack.errors import InputError
from skintrack.take import VideoWriter, open_take, write_easymocap_calibration
from skintrack.take.video import decode_video, probe_video
from tests.conftest import shared_path
from tests.take.synthetic import FPS, HEIGHT, WIDTH, cameras, decoded_frame, frame_image, make_take


def one_line(e) -> str:
    text = str(e.value)
    assert "\n" not in text
    return text


def test_open_and_stream_video_take(tmp_path):
    cams = make_take(tmp_path, n_cameras=3, n_frames=8)
    take = open_take(tmp_path)
    assert take.camera_names == ("01", "02", "03")
    assert take.fps == pytest.approx(FPS) and take.n_frames == 8 and take.image_size == (WIDTH, HEIGHT)
    assert take.init is None and not take.has_masks
    assert np.allclose(take.cameras[1].cam_from_world, cams[1].cam_from_world)
    frames = list(take.frames())
    assert [f.index for f in frames] == list(range(8))
    for f in frames:
        assert f.masks is None and len(f.images) == 3
        for c, img in enumerate(f.images):
            assert img.shape == (HEIGHT, WIDTH, 3) and img.dtype == np.uint8
            assert decoded_frame(img, c) == f.index
            # BGR order: the band was written in channel 0 (blue).
            assert abs(int(img[5, 2, 0]) - 200) < 8 and img[5, 2, 2] < 100


def test_seeking_matches_sequential(tmp_path):
    make_take(tmp_path, n_cameras=2, n_frames=12, keyframe_interval=4)
    take = open_take(tmp_path)
    full = list(take.frames())
    for start, stop in [(5, 9), (4, 5), (11, 12), (0, 3)]:
        part = list(take.frames(start, stop))
        assert [f.index for f in part] == list(range(start, stop))
        for f in part:
            for a, b in zip(f.images, full[f.index].images):
                assert np.array_equal(a, b)
    assert list(take.frames(3, 3)) == []
    with pytest.raises(InputError, match="outside"):
        list(take.frames(0, 13))


def test_parallel_and_sequential_agree_and_stop_early(tmp_path):
    make_take(tmp_path, n_cameras=2, n_frames=10)
    take = open_take(tmp_path)
    seq = list(take.frames(parallel=False))
    par = take.frames()
    for k, f in enumerate(par):
        assert all(np.array_equal(a, b) for a, b in zip(f.images, seq[k].images))
        if k == 3:
            break
    par.close()  # stops the decoding threads without hanging


def test_frame_count_mismatch_and_truncate(tmp_path):
    make_take(tmp_path, n_cameras=2, n_frames=[8, 6])
    with pytest.raises(InputError) as e:
        open_take(tmp_path)
    msg = one_line(e)
    assert "01: 8" in msg and "02: 6" in msg and "truncate" in msg and "common 6" in msg
    take = open_take(tmp_path, truncate=True)
    assert take.n_frames == 6 and len(list(take.frames())) == 6


def test_camera_without_video_and_video_without_camera(tmp_path):
    make_take(tmp_path, n_cameras=2)
    (tmp_path / "videos" / "02.mp4").rename(tmp_path / "videos" / "07.mp4")
    with pytest.raises(InputError, match="camera 02 of the calibration has no video"):
        open_take(tmp_path)
    write_easymocap_calibration(tmp_path, cameras(1))
    with pytest.raises(InputError, match="video has no camera in the calibration") as e:
        open_take(tmp_path)
    assert "07.mp4" in one_line(e)


def test_unreadable_and_missing_video(tmp_path):
    make_take(tmp_path, n_cameras=2)
    (tmp_path / "videos" / "02.mp4").write_bytes(b"\x00garbage" * 100)
    with pytest.raises(InputError, match="unreadable video") as e:
        open_take(tmp_path)
    assert "02.mp4" in one_line(e)
    with pytest.raises(InputError, match="video does not exist"):
        probe_video(tmp_path / "videos" / "09.mp4")


def test_image_size_differs_from_calibration(tmp_path):
    make_take(tmp_path, n_cameras=2)
    write_easymocap_calibration(tmp_path, cameras(2, width=80, height=60))
    with pytest.raises(InputError, match="image size 64x48 differs from the calibration's 80x60 for camera 01") as e:
        open_take(tmp_path)
    assert "01.mp4" in one_line(e)


def _corrupt_packet(path, packet_number):
    import av

    with av.open(str(path)) as c:
        packets = [(p.pos, p.size) for p in c.demux(c.streams.video[0]) if p.size]
    pos, size = packets[packet_number]
    data = bytearray(path.read_bytes())
    data[pos : pos + size] = bytes(b ^ 0xFF for b in data[pos : pos + size])
    path.write_bytes(bytes(data))


def test_corrupt_frame_is_reported_and_replaced(tmp_path, caplog):
    make_take(tmp_path, n_cameras=2, n_frames=12, keyframe_interval=4)
    _corrupt_packet(tmp_path / "videos" / "01.mp4", 6)
    take = open_take(tmp_path)
    problems = []
    frames = list(take.frames(on_problem=problems.append))
    assert [f.index for f in frames] == list(range(12))
    assert any("02.mp4" not in p and "missing or corrupt" in p for p in problems)
    # Every camera still has a frame at every index; camera 02 is untouched.
    assert all(decoded_frame(f.images[1], 1) == f.index for f in frames)
    # The corrupt packet's frame is the previous frame repeated (frames predicted from it may show
    # decoder concealment, which no reader can detect).
    missing = [p for p in problems if "missing or corrupt" in p]
    assert missing == [f"{tmp_path / 'videos' / '01.mp4'}: frame 6 missing or corrupt; repeating the previous good frame"]
    assert np.array_equal(frames[6].images[0], frames[5].images[0])
    assert all(decoded_frame(f.images[0]) == f.index for f in frames if f.index < 6)
    # Default reporting: logged warnings.
    with caplog.at_level(logging.WARNING):
        list(take.frames())
    assert "missing or corrupt" in caplog.text


def test_truncated_stream_repeats_last_frame(tmp_path):
    make_take(tmp_path, n_cameras=1, n_frames=6)
    info = probe_video(tmp_path / "videos" / "01.mp4")
    longer = type(info)(info.path, info.width, info.height, info.fps, 8, info.codec)
    problems = []
    out = list(decode_video(longer, 0, None, on_problem=problems.append))
    assert [i for i, _ in out] == list(range(8))
    assert np.array_equal(out[7][1], out[5][1]) and "frames 6-7 missing at the end" in problems[0]


def test_image_sequence_take_with_manifest_offsets_and_masks(tmp_path, caplog):
    cams = make_take(tmp_path, n_cameras=2, n_frames=[8, 10], images=True, masks=True)
    write_json_calibration(tmp_path / "calibration.json", cams)
    manifest = {
        "format": "skintrack-take",
        "version": 1,
        "calibration": "calibration.json",
        "fps": 30,
        "cameras": {
            "01": {"images": "images/01", "masks": "mask/01"},
            "02": {"images": "images/02", "frame_offset": 2, "masks": "mask/02"},
        },
    }
    (tmp_path / "take.json").write_text(json.dumps(manifest))
    take = open_take(tmp_path)
    assert take.fps == 30.0 and take.n_frames == 8 and take.has_masks
    frames = list(take.frames(1, 8))
    for f in frames:
        assert decoded_frame(f.images[0], 0) == f.index
        assert decoded_frame(f.images[1], 1) == f.index + 2  # synchronised by the offset
        assert f.masks[0].dtype == bool and f.masks[0].sum() == (f.index + 1) * WIDTH
        assert f.masks[1].sum() == (f.index + 3) * WIDTH
    samples = take.sample_images([0, 7])  # background samples follow the offsets too
    assert [[decoded_frame(im, c) for im in s] for c, s in enumerate(samples)] == [[0, 7], [2, 9]]
    # Masks can be left unread (silhouettes from the chroma key).
    (tmp_path / "mask" / "01" / "000002.png").write_bytes(b"not a png")
    plain = list(take.frames(1, 8, masks=False))
    assert all(f.masks is None for f in plain)
    assert [decoded_frame(f.images[0], 0) for f in plain] == list(range(1, 8))
    # A corrupt image: reported with its index, the previous frame repeated.
    (tmp_path / "images" / "01" / "000004.png").write_bytes(b"not a png")
    with caplog.at_level(logging.WARNING):
        frames = list(take.frames(3, 6))
    assert "000004.png: unreadable image (frame 4)" in caplog.text
    assert np.array_equal(frames[1].images[0], frames[0].images[0])
    # The first frame of a range unreadable: the next good one stands in.
    frames = list(take.frames(4, 6, on_problem=lambda m: None))
    assert np.array_equal(frames[0].images[0], frames[1].images[0])


def test_manifest_errors(tmp_path):
    cams = make_take(tmp_path, n_cameras=2, n_frames=4)
    write_json_calibration(tmp_path / "calibration.json", cams)

    def fails(manifest, match):
        (tmp_path / "take.json").write_text(json.dumps(manifest))
        with pytest.raises(InputError, match=match) as e:
            open_take(tmp_path)
        assert "take.json" in one_line(e) or "videos" in one_line(e)

    base = {"format": "skintrack-take", "version": 1, "calibration": "calibration.json"}
    fails({**base, "version": 3}, "unsupported version")
    fails({**base, "fps": -1}, "fps")
    fails({**base, "cameras": {"01": {"video": "videos/01.mp4"}}}, "calibrated cameras 02 have no files")
    fails({**base, "cameras": {"01": {"video": "videos/01.mp4"}, "02": {"video": "videos/02.mp4"},
                               "09": {"video": "x.mp4"}}}, "cameras 09 are not in the calibration")
    fails({**base, "cameras": {"01": {"video": "videos/01.mp4", "frame_offset": -1},
                               "02": {"video": "videos/02.mp4"}}}, "frame_offset")
    fails({**base, "cameras": {"01": {"video": "videos/01.mp4", "frame_offset": 4},
                               "02": {"video": "videos/02.mp4"}}}, "frame_offset 4 of camera 01")
    fails({**base, "calibration": "nothing.toml"}, "calibration nothing.toml does not exist")
    fails({**base, "calibration": "x" * 300}, "not a usable path")  # the name was too long for the system
    fails({**base, "cameras": {"01": {"video": "v/" + "y" * 5000}, "02": {"video": "videos/02.mp4"}}},
          "not a usable path")
    (tmp_path / "take.json").write_text(json.dumps({**base, "cameras": {"01": {"video": "videos/01.mp4"},
                                                                        "02": {"video": "videos/02.mp4"}}}))
    assert open_take(tmp_path).n_frames == 4


def test_decoding_runs_at_most_a_few_frames_ahead(tmp_path, monkeypatch):
    """Memory is bounded: the decoding threads stop a few frames ahead of the consumer."""
    import time

    import skintrack.take.take as take_module

    make_take(tmp_path, n_cameras=2, n_frames=20)
    produced = [0, 0]
    original = take_module.decode_video

    def counting(info, start, stop, on_problem, threads, keep=None, size=None):
        cam = int(info.path.stem) - 1
        for item in original(info, start, stop, on_problem, threads, keep, size):
            produced[cam] += 1
            yield item

    monkeypatch.setattr(take_module, "decode_video", counting)
    frames = open_take(tmp_path).frames()
    first = next(frames)
    time.sleep(0.5)
    assert first.index == 0
    assert 1 <= max(produced) <= take_module.QUEUE_DEPTH + 2 < 20
    assert len(list(frames)) == 19 and produced == [20, 20]


def test_only_some_frames(tmp_path):
    """`only` yields just those frames, with the images a full decode gives them."""
    make_take(tmp_path, n_cameras=2, n_frames=12)
    take = open_take(tmp_path)
    full = {f.index: f for f in take.frames()}
    some = list(take.frames(1, 12, only=[2, 5, 11, 0]))
    assert [f.index for f in some] == [2, 5, 11]
    for f in some:
        assert all(np.array_equal(a, b) for a, b in zip(f.images, full[f.index].images))


def test_sample_images_are_decoded_frames_near_the_targets(tmp_path):
    """Samples skip the non-reference frames: each is a frame a full decode gives, at most one frame
    from its target (x264's "medium" preset writes B-frames); order and repeats of the targets kept."""
    make_take(tmp_path, n_cameras=2, n_frames=19, keyframe_interval=19, preset="medium")
    take = open_take(tmp_path)
    full = {f.index: f.images for f in take.frames()}
    targets = [11, 0, 5, 18, 5]
    samples = take.sample_images(targets)
    assert [len(s) for s in samples] == [5, 5]
    moved = 0
    for cam, images in enumerate(samples):
        for target, image in zip(targets, images):
            index = decoded_frame(image, cam)
            assert abs(index - target) <= 1
            assert np.array_equal(image, full[index][cam])
            moved += index != target
        assert np.array_equal(images[2], images[4])
    assert moved > 0  # the stream has non-reference frames, and some target was one of them
    assert take.sample_images([3], camera_indices=[1])[0][0].shape == (48, 64, 3)
    with pytest.raises(InputError, match="sample frames"):
        take.sample_images([19])


def test_sample_images_take_key_frames_near_the_targets(tmp_path, monkeypatch):
    """With a key frame every 4 frames, samples 6 frames apart are key frames (one decoded frame each
    after a seek), exact; the same targets on a video with one key frame are decoded forward."""
    import skintrack.take.video as video

    decoded = []
    real = video._decoded

    def counting(*args):
        for frame in real(*args):
            decoded.append(frame)
            yield frame

    monkeypatch.setattr(video, "_decoded", counting)
    targets = [1, 7, 13, 18]
    for interval, most in ((4, 6), (19, 19)):
        root = tmp_path / f"key{interval}"
        make_take(root, n_cameras=1, n_frames=19, keyframe_interval=interval, preset="medium")
        take = open_take(root)
        full = {f.index: f.images[0] for f in take.frames()}
        decoded.clear()
        images = take.sample_images(targets)[0]
        got = [decoded_frame(im) for im in images]
        assert len(decoded) <= most
        assert all(abs(g - t) <= 3 for g, t in zip(got, targets))
        assert all(np.array_equal(im, full[g]) for im, g in zip(images, got))
        if interval == 4:
            assert all(g % 4 == 0 for g in got), got


def test_sample_images_after_a_failed_seek_decode_from_the_start(tmp_path, monkeypatch):
    import av

    make_take(tmp_path, n_cameras=1, n_frames=19, keyframe_interval=4)
    take = open_take(tmp_path)

    def fails(*args, **kwargs):
        raise av.error.FFmpegError(-1, "no seeking here")

    # PyAV's container types are immutable in older releases (av 12): patch skintrack's one seek call.
    monkeypatch.setattr("skintrack.take.video._seek", fails)
    problems = []
    images = take.sample_images([1, 7, 13, 18], on_problem=problems.append)[0]
    assert [decoded_frame(im) for im in images] == [1, 7, 13, 18]  # no B-frames: every frame decoded
    assert len(problems) == 1 and "seek to frame 8 failed" in problems[0] and "from the start" in problems[0]


def test_sample_images_of_an_image_sequence_are_the_frames(tmp_path):
    make_take(tmp_path, n_cameras=2, n_frames=6, images=True)
    take = open_take(tmp_path)
    samples = take.sample_images([4, 1])
    assert [[decoded_frame(im, cam) for im in s] for cam, s in enumerate(samples)] == [[4, 1], [4, 1]]


def test_video_writer_is_atomic(tmp_path):
    target = tmp_path / "videos" / "01.mp4"
    with pytest.raises(RuntimeError):
        with VideoWriter(target, FPS) as w:
            w.write(frame_image(0, 0))
            raise RuntimeError("interrupted")
    assert not target.exists() and list((tmp_path / "videos").iterdir()) == []
    with pytest.raises(InputError, match="even width and height"):
        with VideoWriter(target, FPS) as w:
            w.write(np.zeros((47, 64, 3), np.uint8))
    assert list((tmp_path / "videos").iterdir()) == []
    with VideoWriter(tmp_path / "images" / "01", FPS, codec="png") as w:
        for f in range(3):
            w.write(frame_image(0, f))
        assert not (tmp_path / "images" / "01").exists()
    names = sorted(p.name for p in (tmp_path / "images" / "01").iterdir())
    assert names == ["000000.png", "000001.png", "000002.png"]
    assert [p.name for p in (tmp_path / "images").iterdir()] == ["01"]
    with pytest.raises(ValueError, match="uint8"):
        with VideoWriter(target, FPS) as w:
            w.write(np.zeros((48, 64, 3), np.float32))


def test_shared_take_reads_and_seeks():
    folder = shared_path("takes", "walk_131_01")
    take = open_take(folder)
    assert take.camera_names == ("01", "02", "03", "04")
    assert take.n_frames == 130 and take.fps == pytest.approx(21.0) and take.image_size == (1034, 778)
    assert take.init is not None and take.init.pose == "rest"
    head = list(take.frames(0, 6))
    tail = list(take.frames(4, 6))
    assert [f.index for f in tail] == [4, 5]
    for a, b in zip(head[4:], tail):
        assert all(np.array_equal(x, y) for x, y in zip(a.images, b.images))
    assert all(img.shape == (778, 1034, 3) for img in head[0].images)
    # A blue chroma room (README): blue dominates the background of every view.
    for img in head[0].images:
        b, g, r = img[10:60, 10:60].reshape(-1, 3).mean(axis=0)
        assert b > g and b > r


def test_a_working_size_resizes_frames_masks_and_cameras(tmp_path):
    from skintrack.take.take import working_size

    cams = make_take(tmp_path, n_cameras=2, n_frames=4, masks=True)
    full = open_take(tmp_path)
    small = open_take(tmp_path, max_image_side=32)
    assert working_size(WIDTH, HEIGHT, 32) == (32, 24) and working_size(WIDTH, HEIGHT, 64) is None
    assert small.image_size == (32, 24) and small.cameras[0].width == 32
    point = np.array([[0.1, -0.05, 0.2]])
    np.testing.assert_allclose(small.cameras[1].project(point), (full.cameras[1].project(point) + 0.5) * 0.5 - 0.5)
    frames_full, frames_small = list(full.frames()), list(small.frames())
    for a, b in zip(frames_full, frames_small):
        assert b.images[0].shape == (24, 32, 3) and b.masks[0].shape == (24, 32) and b.masks[0].dtype == bool
        assert decoded_frame(cv2_resize_back(b.images[1]), 1) == a.index
    assert open_take(tmp_path, max_image_side=500).image_size == (WIDTH, HEIGHT)
    with pytest.raises(InputError, match="at least 16 pixels"):
        open_take(tmp_path, max_image_side=8)
    assert len(cams) == 2


def test_camera_offsets_are_given_in_the_files_pixels_and_scaled_to_the_working_size(tmp_path):
    from skintrack.camera.refine import OFFSETS_FILE
    from skintrack.evaluate.report import with_run_offsets

    make_take(tmp_path / "take", n_cameras=2, n_frames=2)
    full, small = open_take(tmp_path / "take"), open_take(tmp_path / "take", max_image_side=32)
    point = np.array([[0.1, -0.05, 0.2]])
    moved_full, moved_small = full.shifted({"02": (4.0, -2.0)}), small.shifted({"02": (4.0, -2.0)})
    np.testing.assert_allclose(moved_full.cameras[1].project(point), full.cameras[1].project(point) + [4.0, -2.0])
    np.testing.assert_allclose(moved_small.cameras[1].project(point), small.cameras[1].project(point) + [2.0, -1.0])
    assert moved_full.cameras[0] is full.cameras[0] and moved_full.n_frames == full.n_frames
    # The calibration as read stays at hand (the sync watch looks with it: a lag can pass for a shift).
    assert moved_full.calibrated_cameras is full.cameras and full.shifted({}).calibrated_cameras is full.cameras
    with pytest.raises(InputError, match="cameras the take does not have: 09"):
        full.shifted({"09": (1.0, 1.0)})
    # A run's OUT/camera_offsets.json is what eval and the viewer open the take with.
    out = tmp_path / "out"
    out.mkdir()
    assert with_run_offsets(full, out) is full
    (out / OFFSETS_FILE).write_text(json.dumps({"applied": True, "offsets_px": {"02": [4.0, -2.0]}}))
    np.testing.assert_allclose(with_run_offsets(full, out).cameras[1].K, moved_full.cameras[1].K)


def cv2_resize_back(image):
    import cv2

    return cv2.resize(image, (WIDTH, HEIGHT), interpolation=cv2.INTER_NEAREST)
