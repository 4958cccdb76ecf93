"""Evaluation pipeline: silhouettes measured against a take, report, metrics.json, table, plots."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import av
import numpy as np
import pytest

from skintrack.camera.camera import Camera
from skintrack.errors import InputError
from skintrack.evaluate import images as report_images
from skintrack.evaluate.capture import measure_silhouettes, model_silhouette
from skintrack.evaluate.plots import bar_plot_svg, line_plot_svg, nice_ticks
from skintrack.evaluate.report import evaluate_output, metrics_dict, report_html, run_eval, table_text
from skintrack.evaluate.silhouette import pde
from skintrack.io_utils import save_npz_atomic
from skintrack.take.take import TakeFrame
from tests.export.kinematic_chain import chain_model, make_motion, smooth_theta

W, H = 160, 120


def _camera(name: str, eye: np.ndarray) -> Camera:
    """A camera at `eye` (world, Z up) looking at (0, 0, 1)."""
    target = np.array([0.0, 0.0, 1.0])
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = -R @ eye
    K = np.array([[200.0, 0, W / 2], [0, 200.0, H / 2], [0, 0, 1]])
    return Camera(name, W, H, K, np.zeros(5), M)


@dataclass
class MaskTake:
    """A take whose frames carry given masks (the silhouette method 'auto' uses them as they are)."""

    cameras: tuple
    images: list
    masks: list

    @property
    def n_frames(self) -> int:
        return len(self.images)

    @property
    def has_masks(self) -> bool:
        return True

    def frames(self, start=0, stop=None, masks=True):
        stop = self.n_frames if stop is None else stop
        for f in range(start, stop):
            yield TakeFrame(f, tuple(self.images[f]), tuple(self.masks[f]) if masks else None)


def _scene(tmp_path, n=4):
    rng = np.random.default_rng(41)
    model = chain_model(rng)
    theta = smooth_theta(rng, n, len(model.dof_names), amplitude=0.3)
    theta[:, :3] = 0.0
    wfm = np.eye(4)
    wfm[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    wfm[:3, 3] = [0, 0, 0.8]
    motion = make_motion(model, theta, wfm, 10.0, tmp_path / "motion.npz")
    cams = (_camera("a", np.array([0.0, -3.0, 1.2])), _camera("b", np.array([3.0, 0.5, 1.0])))
    verts = model.pose(theta).vertices @ wfm[:3, :3].T + wfm[:3, 3]
    model_masks = [[model_silhouette(verts[f], model.rig.triangles, c) for c in cams] for f in range(n)]
    masks = [[m[0], np.roll(m[1], 3, axis=1)] for m in model_masks]
    images = [[np.full((H, W, 3), 90, np.uint8) for _ in cams] for _ in range(n)]
    return model, motion, MaskTake(cams, images, masks), model_masks


def test_measure_silhouettes_pde_images_and_video(tmp_path):
    model, motion, take, model_masks = _scene(tmp_path)
    assert all(m.any() for row in model_masks for m in row)
    m = measure_silhouettes(motion, model, take, image_frames=(2,), video_dir=tmp_path)
    assert m.camera_names == ("a", "b")
    assert np.allclose(m.pde[:, 0], 0.0) and np.allclose(m.iou[:, 0], 1.0)
    for f in range(4):
        assert m.pde[f, 1] == pytest.approx(pde(take.masks[f][1], model_masks[f][1]))
        assert m.pde[f, 1] > 0
    (kept,) = m.images
    assert kept.frame == 2
    cmp_b = kept.comparison[1]
    x0, y0, x1, y1 = kept.boxes[1]
    obs, mod = take.masks[2][1][y0:y1, x0:x1], model_masks[2][1][y0:y1, x0:x1]
    assert obs.sum() == take.masks[2][1].sum() and mod.sum() == model_masks[2][1].sum()
    assert np.all(cmp_b[obs & ~mod] == report_images.OBSERVED_ONLY)
    assert np.all(cmp_b[mod & ~obs] == report_images.MODEL_ONLY)
    assert np.all(cmp_b[obs & mod] == report_images.BOTH)
    assert np.all(cmp_b[~obs & ~mod] == report_images.NEITHER)
    assert kept.overlay[0].shape == kept.comparison[0].shape
    assert np.any(kept.overlay[0] != 90)
    assert [p.name for p in m.videos] == ["overlay_a.mp4", "overlay_b.mp4"]
    with av.open(str(m.videos[0])) as container:
        frames = list(container.decode(video=0))
    assert len(frames) == 4 and (frames[0].width, frames[0].height) == (W, H)


def test_measure_with_stride_leaves_gaps(tmp_path):
    model, motion, take, _ = _scene(tmp_path)
    m = measure_silhouettes(motion, model, take, stride=2)
    assert np.isfinite(m.pde[[0, 2]]).all() and np.isnan(m.pde[[1, 3]]).all()


def _with_gt(tmp_path, motion, offset=0.05):
    heads = motion.bone_heads_world.copy()
    heads[:, 2] += [offset, 0.0, 0.0]
    names = np.array(list(motion.bone_names) + ["unrelated"])
    gt_heads = np.concatenate([heads, np.zeros((motion.n_frames, 1, 3))], axis=1)
    save_npz_atomic(tmp_path / "gt.npz", bone_names=names, bone_heads_world=gt_heads, fps=np.float64(10.0))
    return tmp_path / "gt.npz"


def test_evaluate_stored_pde_with_ground_truth(tmp_path):
    model, motion, _, _ = _scene(tmp_path)
    gt = _with_gt(tmp_path, motion)
    ev = evaluate_output(tmp_path, gt=gt, measure=False, model=model)
    assert ev.pde_source == "motion.npz"
    assert ev.summaries[-1].name == "all" and ev.summaries[-1].mean == pytest.approx(5.0)
    assert ev.joints.bone_names == motion.bone_names
    assert ev.joints.per_joint[2] == pytest.approx(0.05)
    d = metrics_dict(ev)
    assert d["joints"]["per_joint_mm"]["head"] == pytest.approx(50.0)
    assert d["joints"]["mpjpe_mm"] == pytest.approx(50.0 / 6, abs=0.01)
    text = table_text(ev)
    assert "mean %" in text and "MPJPE 8.3 mm" in text
    html = report_html(ev)
    assert html.count("<svg") == 3  # PDE, joint error per frame, per joint


def test_run_eval_writes_report_with_images(tmp_path, monkeypatch):
    import skintrack.take.take as take_module

    model, motion, take, _ = _scene(tmp_path)
    gt = _with_gt(tmp_path, motion)
    monkeypatch.setattr(take_module, "open_take", lambda path, truncate=False: take)
    ev = run_eval(tmp_path, gt=gt, take=tmp_path, model=model)
    assert ev.pde_source == "take"
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["pde"]["summary"][0]["camera"] == "a"
    assert metrics["pde"]["summary"][0]["mean_percent"] == 0.0
    html = (tmp_path / "report.html").read_text()
    pngs = re.findall(r"data:image/png;base64,", html)
    assert len(pngs) == 2 * 2 * len(ev.images) and len(ev.images) >= 1
    assert "http" not in html.replace("http://www.w3.org/2000/svg", "")


def test_evaluate_rejects_bad_options(tmp_path):
    model, motion, _, _ = _scene(tmp_path)
    with pytest.raises(InputError, match="stride"):
        evaluate_output(tmp_path, stride=0, model=model)
    with pytest.raises(InputError, match="--video needs the take"):
        evaluate_output(tmp_path, video=True, model=model)


def test_plots_are_valid_svg():
    import xml.etree.ElementTree as ET

    x = np.arange(50)
    y = np.sin(x / 5.0) * 10
    y[10:13] = np.nan
    svg = line_plot_svg(x, [("a", y), ("b", y + 3)], "t <&>", "frame", "%", hline=2.0)
    root = ET.fromstring(svg)
    assert root.tag.endswith("svg")
    assert len(root.findall(".//{http://www.w3.org/2000/svg}polyline")) == 4  # two series, each split by the gap
    ET.fromstring(bar_plot_svg(["x", "y"], np.array([1.0, np.nan]), "bars", "mm"))
    ticks = nice_ticks(0.0, 37.0)
    assert ticks[0] == 0.0 and ticks[-1] >= 37.0 and np.allclose(np.diff(ticks), ticks[1] - ticks[0])
