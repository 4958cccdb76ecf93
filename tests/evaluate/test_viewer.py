"""`skintrack view`: a tracked take as a rerun recording, checked with rerun's own tools."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from skintrack.camera.camera import Camera
from skintrack.cli import main
from skintrack.errors import InputError
from skintrack.evaluate.run_frames import RunFrames
from skintrack.evaluate.viewer import (
    frame_flags,
    logged_size,
    record_take,
    rerun_intrinsics,
    skeleton_segments,
    vertex_normals,
)

RERUN_CLI = Path(sys.executable).parent / "rerun"
#: Frames tracked of the take's (more) frames.
TRACKED = 3


def _rerun_cli() -> Path:
    pytest.importorskip("rerun", reason="rerun-sdk is not installed (pip install 'skintrack[view]')")
    if not RERUN_CLI.is_file():
        pytest.skip(f"no rerun executable beside {sys.executable} (rerun-sdk installs one)")
    return RERUN_CLI


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    """A tiny synthetic take (half scale, 10 frames, 4 cameras) and its first TRACKED frames tracked."""
    from skintrack.model.load import load_model
    from skintrack.synth.procedural import stepping_motion
    from skintrack.synth.take_writer import SynthConfig, render_take
    from skintrack.track.run import run_track

    root = tmp_path_factory.mktemp("view")
    model = load_model("builtin")
    theta = stepping_motion(model, seconds=0.3, fps=20.0, rest_frames=2, blend_frames=2)
    cfg = SynthConfig(model="builtin", motion="procedural", output=str(root / "take"), image_scale=0.5, codec="png",
                      rest_frames=2, blend_frames=2, texture_size=256)
    result = render_take(model, theta, cfg, progress=False)
    assert result.n_frames > TRACKED
    run_track(result.take, "builtin", root / "out", stop=TRACKED, progress=False, exports=())
    return root / "out", result


def _read(path: Path) -> dict[str, list]:
    """{entity path: [(static, record batch), ...]} of the .rrd at `path`, read with rerun's own reader."""
    try:
        from rerun.chunk import RrdReader
    except ImportError:  # rerun-sdk before the chunk API left rerun.experimental
        from rerun.experimental import RrdReader
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        out.setdefault(chunk.entity_path, []).append((chunk.is_static, chunk.to_record_batch()))
    return out


def _column(batches, name: str) -> list:
    """The rows of column `name` over the batches (those that have it), in order: per row, the list of
    the component's instances."""
    return [v for _, rb in batches if name in rb.schema.names for v in rb.column(name).to_pylist()]


def _mono(batches, name: str) -> list:
    """Per row of column `name`, its single instance (a camera's pose, a pinhole, an image)."""
    rows = _column(batches, name)
    assert all(len(row) == 1 for row in rows), name
    return [row[0] for row in rows]


def _timeline(entities: dict, name: str) -> set[int]:
    import pyarrow as pa

    values: set[int] = set()
    for batches in entities.values():
        for _, rb in batches:
            if name in rb.schema.names:
                values.update(int(v) for v in rb.column(name).cast(pa.int64()).to_pylist())
    return values


def test_view_saves_a_recording_that_rerun_reads(tracked, tmp_path, capsys):
    rerun = _rerun_cli()
    out, take = tracked
    rrd = tmp_path / "take.rrd"
    assert main(["view", str(out), "--save", str(rrd), "--no-progress"]) == 0
    assert rrd.is_file() and not list(tmp_path.glob(".take.rrd.tmp*"))  # written atomically, no temp left
    verify = subprocess.run([str(rerun), "rrd", "verify", str(rrd)], check=False, capture_output=True, text=True,
                            timeout=120)
    assert verify.returncode == 0, verify.stdout + verify.stderr

    entities = _read(rrd)
    frames = np.load(out / "motion.npz")["frame_indices"]
    assert len(frames) == TRACKED
    # One time step per tracked frame, on both timelines (the take has more frames than were tracked).
    assert _timeline(entities, "frame") == set(frames.tolist())
    fps = float(np.load(out / "motion.npz")["fps"])
    assert _timeline(entities, "time") == {round(f / fps * 1e9) for f in frames.tolist()}

    assert _column(entities["/world"], "ViewCoordinates:xyz")  # Z up at the world's root
    mesh = entities["/world/body/mesh"]
    assert len(_column(mesh, "Mesh3D:vertex_positions")) == TRACKED
    assert len(_column(mesh, "Mesh3D:triangle_indices")) == 1  # static, once
    assert len(_column(entities["/world/body/joints"], "Points3D:positions")) == TRACKED
    assert len(_column(entities["/world/body/bones"], "LineStrips3D:strips")) == TRACKED
    for cam in take.cameras:
        path = f"/world/cameras/{cam.name}"
        assert len(_column(entities[path], "Transform3D:translation")) == 1
        assert len(_column(entities[f"{path}/image"], "Pinhole:image_from_camera")) == 1
        assert len(_column(entities[f"{path}/image"], "EncodedImage:blob")) == TRACKED
        assert len(_column(entities[f"{path}/image/silhouette"], "SegmentationImage:buffer")) == TRACKED
        assert len(_column(entities[f"/pde/{cam.name}"], "Scalars:scalars")) == TRACKED

    # The geometry agrees: the joints of the first frame, taken through the logged camera pose and pinhole
    # (rerun's conventions: column-major matrices, pixel corners at integers), land on the logged silhouette.
    joints = np.array(_column(entities["/world/body/joints"], "Points3D:positions")[0])
    for cam in take.cameras:
        path = f"/world/cameras/{cam.name}"
        R = np.array(_mono(entities[path], "Transform3D:mat3x3")[0]).reshape(3, 3).T  # world_from_cam
        t = np.array(_mono(entities[path], "Transform3D:translation")[0])
        K = np.array(_mono(entities[f"{path}/image"], "Pinhole:image_from_camera")[0]).reshape(3, 3).T
        w, h = (int(v) for v in _mono(entities[f"{path}/image"], "Pinhole:resolution")[0])
        assert w == 480 and abs(h - cam.height * 480 / cam.width) <= 1
        fmt = _mono(entities[f"{path}/image/silhouette"], "SegmentationImage:format")[0]
        assert (fmt["width"], fmt["height"]) == (w, h)
        mask = np.frombuffer(bytes(_mono(entities[f"{path}/image/silhouette"], "SegmentationImage:buffer")[0]),
                             dtype=np.uint8).reshape(h, w)
        p = (joints - t) @ R  # camera frame: R^T (X - t)
        uv = (p @ K.T)[:, :2] / p[:, 2:]
        cols, rows = np.floor(uv).astype(int).T
        assert np.all((cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)), cam.name
        inside = mask[rows, cols] == 1
        assert inside.mean() > 0.8, (cam.name, inside.mean())
        assert 0.005 < mask.mean() < 0.5  # a silhouette, not an empty or full image


def test_view_options_thin_the_recording(tracked, tmp_path):
    _rerun_cli()
    out, take = tracked
    rrd = tmp_path / "small.rrd"
    summary = record_take(out, save=rrd, image_width=0, stride=2, progress=False)
    assert summary.path == rrd and summary.frames == TRACKED and summary.cameras == len(take.cameras)
    assert summary.images == 0 and summary.silhouettes == 0
    entities = _read(rrd)
    assert len(_timeline(entities, "frame")) == TRACKED  # the skeleton and PDE of every frame
    assert len(_column(entities["/world/body/mesh"], "Mesh3D:vertex_positions")) == len(range(0, TRACKED, 2))
    assert not any(e.endswith("/silhouette") for e in entities)
    for cam in take.cameras:
        image = entities[f"/world/cameras/{cam.name}/image"]
        assert not _column(image, "EncodedImage:blob")
        # The pinhole still shows the camera, at its own size.
        assert [int(v) for v in _mono(image, "Pinhole:resolution")[0]] == [cam.width, cam.height]

    rrd = tmp_path / "no_silhouettes.rrd"
    summary = record_take(out, save=rrd, image_width=200, silhouettes=False, progress=False)
    assert summary.images == TRACKED * len(take.cameras) and summary.silhouettes == 0
    entities = _read(rrd)
    assert not any(e.endswith("/silhouette") for e in entities)
    image = entities[f"/world/cameras/{take.cameras[0].name}/image"]
    assert len(_column(image, "EncodedImage:blob")) == TRACKED
    assert int(_mono(image, "Pinhole:resolution")[0][0]) == 200


def test_view_marks_recovered_frames(tracked, tmp_path):
    _rerun_cli()
    import shutil

    from skintrack.evaluate.viewer import MESH_COLOR, RECOVERED_COLOR

    out, _ = tracked
    copy = tmp_path / "out"
    copy.mkdir()
    for name in ("motion.npz", "config.json"):
        shutil.copy(out / name, copy / name)
    diagnostics = json.loads((out / "diagnostics.json").read_text())
    diagnostics["per_frame"][1]["recovered"] = True  # as if the recovery search had replaced frame 1
    (copy / "diagnostics.json").write_text(json.dumps(diagnostics))
    record_take(copy, save=tmp_path / "r.rrd", image_width=0, progress=False)
    entities = _read(tmp_path / "r.rrd")
    assert _mono(entities["/events"], "TextLog:text") == ["frame 1 recovered"]
    assert _timeline({"/events": entities["/events"]}, "frame") == {1}

    def rgba(packed: int) -> tuple[int, ...]:
        return tuple((packed >> s) & 0xFF for s in (24, 16, 8, 0))

    colors = [rgba(c) for c in _mono(entities["/world/body/mesh"], "Mesh3D:albedo_factor")]
    assert colors == [MESH_COLOR, RECOVERED_COLOR, MESH_COLOR]


def test_view_of_a_missing_output_is_one_line_exit_2(tmp_path, capsys):
    assert main(["view", str(tmp_path / "nowhere"), "--save", str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("skintrack: error:") and "\n" not in err and "nowhere" in err
    assert not (tmp_path / "x.rrd").exists()


def test_view_refuses_bad_options(tracked, tmp_path, capsys):
    out, _ = tracked
    for extra in (["--save", str(tmp_path / "take.mp4")], ["--save", str(tmp_path / "t.rrd"), "--stride", "0"],
                  ["--save", str(tmp_path / "t.rrd"), "--image-width", "-1"]):
        assert main(["view", str(out), "--no-progress", *extra]) == 2, extra
        err = capsys.readouterr().err.strip()
        assert err.startswith("skintrack: error:") and "\n" not in err
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display check is Linux's")
def test_view_without_a_display_suggests_save(tracked, monkeypatch, capsys):
    pytest.importorskip("rerun")
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    out, _ = tracked
    assert main(["view", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no display" in err and "--save" in err


def test_view_without_rerun_names_the_extra(tracked, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    with pytest.raises(InputError, match=r"pip install 'skintrack\[view\]'"):
        record_take(tracked[0], save=tracked[0].parent / "never.rrd", progress=False)
    assert not (tracked[0].parent / "never.rrd").exists()


def test_lost_and_recovered_frames_become_events():
    run = RunFrames(frame_indices=np.array([10, 11, 12, 13, 14]), recovered=np.array([0, 0, 1, 0, 0], bool),
                    lost=np.array([0, 1, 0, 0, 1], bool), reasons=(None, "PDE jumped", None, None, "few points"),
                    seconds=np.ones(5))
    # The motion holds take frames 11..14 (the run's frame 10 is not in it).
    flags = frame_flags(run, np.array([11, 12, 13, 14]))
    np.testing.assert_array_equal(flags.lost, [True, False, False, True])
    np.testing.assert_array_equal(flags.recovered, [False, True, False, False])
    assert flags.events(np.array([11, 12, 13, 14])) == {
        0: [("WARN", "frame 11 looks lost: PDE jumped")],
        1: [("INFO", "frame 12 recovered")],
        3: [("WARN", "frame 14 looks lost: few points")],
    }
    none = frame_flags(None, np.arange(3))
    assert not none.lost.any() and not none.recovered.any() and none.events(np.arange(3)) == {}


def test_geometry_helpers():
    heads = np.array([[0.0, 0, 1], [0, 0, 1.5], [0.2, 0, 1.4], [-0.2, 0, 1.4]])
    segments = skeleton_segments(heads, np.array([-1, 0, 1, 1]))
    np.testing.assert_array_equal(segments, [[heads[0], heads[1]], [heads[1], heads[2]], [heads[1], heads[3]]])

    K = np.array([[500.0, 1.0, 319.5], [0, 510.0, 239.5], [0, 0, 1]])
    Kr = rerun_intrinsics(K)
    np.testing.assert_array_equal(Kr[:, :2], K[:, :2])
    np.testing.assert_array_equal(Kr[:2, 2], [320.0, 240.0])  # the image centre in corner coordinates

    cam = Camera("c", 1920, 1080, np.array([[1000.0, 0, 959.5], [0, 1000.0, 539.5], [0, 0, 1]]), np.zeros(5),
                 np.eye(4))
    assert logged_size(cam, 480) == (480, 270)
    assert logged_size(cam, 0) == (1920, 1080) and logged_size(cam, 4000) == (1920, 1080)

    # A tetrahedron, counter-clockwise seen from outside: every vertex normal points away from the centre.
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    tris = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    n = vertex_normals(v, tris)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, rtol=1e-6)
    assert np.all(np.sum(n * (v - v.mean(0)), axis=1) > 0)
    np.testing.assert_allclose(n[0], -np.ones(3) / np.sqrt(3), atol=1e-6)


def test_view_is_listed_after_export():
    from skintrack.cli import COMMAND_MODULES

    assert COMMAND_MODULES.index("view") == COMMAND_MODULES.index("export") + 1
