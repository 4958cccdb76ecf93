"""Evaluation pipeline: silhouettes measured against a take, report, metrics.json, table, plots."""

from __future__ import annotations

import dataclasses
import json
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import av
import numpy as np
import pytest

from skintrack.camera.camera import Camera
from skintrack.errors import InputError
from skintrack.evaluate import images as report_images
from skintrack.evaluate import plots
from skintrack.evaluate.capture import measure_silhouettes, model_silhouette
from skintrack.evaluate.report import (
    ShownFrame,
    _report_frames,
    evaluate_output,
    frame_list,
    metrics_dict,
    report_html,
    run_eval,
    table_text,
)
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
    assert 'id="joints-threshold"' in html and "MPJPE" in html and "Recovered and lost frames" not in html
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")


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
    # Each shown frame says why it was chosen; one caption per image, naming what, the camera and its PDE.
    assert [fi.frame for fi in ev.images] == [0, 2]
    assert "<h3>Frame 0: the worst frame (highest mean PDE in motion.npz, 5.0 %)</h3>" in html
    assert "<h3>Frame 2: the middle frame</h3>" in html
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", html)
    assert len(captions) == len(pngs)
    b_pde = f"{ev.pde[2, 1]:.2f}"
    assert f"Silhouette comparison, camera b: PDE {b_pde} %" in captions
    assert f"Model outline and skeleton over the input, camera b: PDE {b_pde} %" in captions
    assert "Silhouette comparison, camera a: PDE 0.00 %" in captions
    assert "http" not in html.replace("http://www.w3.org/2000/svg", "").replace("http://www.w3.org/1999/xlink", "")
    assert "<metadata" not in html


def test_evaluate_rejects_bad_options(tmp_path):
    model, _, _, _ = _scene(tmp_path)
    with pytest.raises(InputError, match="stride"):
        evaluate_output(tmp_path, stride=0, model=model)
    with pytest.raises(InputError, match="--video needs the take"):
        evaluate_output(tmp_path, video=True, model=model)


SVG = "{http://www.w3.org/2000/svg}"


def _group(root, gid):
    """The <g> element with id `gid` (asserted to be there)."""
    (g,) = [e for e in root.iter(f"{SVG}g") if e.get("id") == gid]
    return g


def _texts(root) -> list[str]:
    return [e.text for e in root.iter(f"{SVG}text")]


def _line_path(root, gid):
    """The `d` of the one <path> in the group `gid`."""
    (path,) = _group(root, gid).iter(f"{SVG}path")
    return path.get("d"), path.get("style")


def test_pde_plot_lines_legend_gaps_and_marks():
    x = np.arange(50)
    pde_table = np.column_stack([np.sin(x / 5.0) ** 2 * 10, np.full(50, 3.0), np.full(50, np.nan)])
    pde_table[10:13, 0] = np.nan  # a gap: the line breaks in two
    pde_table[30, 2] = 4.0  # the only measurement of camera c: a dot, no line
    marks = plots.FrameMarks(recovered=np.array([5, 6, 20]), lost=np.array([6, 7, 8]))
    svg = plots.pde_plot_svg(x, pde_table, ["a", "b", "c<&>"], marks)
    assert svg.startswith("<svg") and "<?xml" not in svg and "DOCTYPE" not in svg
    root = ET.fromstring(svg)
    texts = _texts(root)
    for label in ("a", "b", "c<&>", "recovered: 3", "lost (tracker): 3", "PDE per frame",
                  "frame", "PDE (%)"):
        assert label in texts
    for i in range(3):  # one line per camera, in its palette colour
        _, style = _line_path(root, f"pde-series-{i}")
        assert plots.PALETTE[i].lower() in style
    assert _line_path(root, "pde-series-0")[0].count("M") == 2  # split at the NaN gap
    assert _line_path(root, "pde-series-1")[0].count("M") == 1
    assert len(list(_group(root, "pde-points-2").iter(f"{SVG}use"))) == 1  # the lone point
    with pytest.raises(ValueError):
        _group(root, "pde-points-1")
    # Shaded spans: runs of consecutive frames, recovered 5-6 and 20, lost 6-8.
    ids = [g.get("id") for g in root.iter(f"{SVG}g") if g.get("id")]
    assert [i for i in ids if i.startswith("pde-recovered-")] == ["pde-recovered-0", "pde-recovered-1"]
    assert [i for i in ids if i.startswith("pde-lost-")] == ["pde-lost-0"]

    def height(gid):
        ys = [float(v) for v in re.findall(r"[ML] [-0-9.]+ ([-0-9.]+)", _line_path(root, gid)[0])]
        return max(ys) - min(ys)

    # Lost frames shade the whole height, recovered ones a band along the top (so that both show on frame 6).
    assert height("pde-recovered-0") == pytest.approx(plots.RECOVERED_BAND * height("pde-lost-0"), rel=1e-3)
    assert len(ids) == len(set(ids))
    # Text stays text (svg.fonttype none) at a readable size, and the same input gives the same bytes.
    sizes = {float(m) for m in re.findall(r"font(?:-size)?: ([0-9.]+)px", svg)}  # matplotlib 3.8 writes "font: 11px"
    assert sizes and min(sizes) >= 11
    assert plots.pde_plot_svg(x, pde_table, ["a", "b", "c<&>"], marks) == svg
    ET.fromstring(plots.pde_plot_svg(x, np.full((50, 1), np.nan), ["empty"]))  # nothing finite: no crash


def test_joint_plots_threshold_markers_and_bars():
    x = np.arange(40)
    mpjpe = np.full(40, 30.0)
    mpjpe[[12, 13, 30]] = 150.0
    svg = plots.joint_error_plot_svg(x, mpjpe, mpjpe / 2, 100.0, np.array([12, 13, 30]),
                                     plots.FrameMarks(recovered=np.array([13]), lost=np.zeros(0, np.int64)))
    root = ET.fromstring(svg)
    texts = _texts(root)
    assert {"MPJPE", "PA-MPJPE", "threshold 100 mm", "MPJPE > 100 mm: 3", "recovered: 1"} <= set(texts)
    assert len(list(_group(root, "joints-over-threshold").iter(f"{SVG}use"))) == 3
    _group(root, "joints-threshold")
    ids = [g.get("id") for g in root.iter(f"{SVG}g") if g.get("id")]
    assert not [i for i in ids if i.startswith("joints-lost-")]

    bars = ET.fromstring(plots.joint_bar_plot_svg(["hips", "knee", "head"], np.array([10.0, np.nan, 40.0])))
    texts = _texts(bars)
    assert {"hips", "knee", "head", "10.0", "n/a", "40.0", "Mean error per joint"} <= set(texts)
    widths = []
    for i in range(3):
        d, _ = _line_path(bars, f"per-joint-bar-{i}")
        xs = [float(v) for v in re.findall(r"[ML] ([-0-9.]+) ", d)]
        widths.append(max(xs) - min(xs))
    assert widths[1] == pytest.approx(0.0, abs=1e-6) and widths[2] == pytest.approx(4 * widths[0], rel=1e-3)

    hinge = ET.fromstring(plots.hinge_plot_svg(x, [("knee_l", np.linspace(0, 5, 40)), ("knee_r", np.ones(40))]))
    assert {"knee_l", "knee_r", "Hinge joint-angle error per frame"} <= set(_texts(hinge))


def test_report_frames_say_why_they_were_chosen(tmp_path):
    _, motion, _, _ = _scene(tmp_path, n=5)
    pde_table = np.full((5, 2), 5.0)
    pde_table[4] = [20.0, np.nan]
    shown = _report_frames(dataclasses.replace(motion, pde=pde_table))
    assert shown == (ShownFrame(2, "the middle frame"),
                     ShownFrame(4, "the worst frame (highest mean PDE in motion.npz, 20.0 %)"))
    pde_table[4] = 1.0
    pde_table[2] = 9.0
    (both,) = _report_frames(dataclasses.replace(motion, pde=pde_table))
    assert both == ShownFrame(2, "the middle frame and the worst frame (highest mean PDE in motion.npz, 9.0 %)")
    (middle,) = _report_frames(dataclasses.replace(motion, pde=np.full((5, 2), np.nan)))
    assert middle == ShownFrame(2, "the middle frame")


def test_frame_list_joins_runs():
    assert frame_list([42, 64, 65, 66, 90]) == "42, 64\u201366, 90"
    assert frame_list([]) == "none"
    assert frame_list(np.arange(0, 100, 2), limit=3) == "0, 2, 4, and 47 more"


def _diagnostics(out_dir, n, recovered=(), lost=()):
    """A diagnostics.json as the tracker writes it: PDE 3 % (30 % on `lost` frames, above the loss
    test's ceiling), steady correspondence counts, `recovered` frames flagged."""
    rows = [{"frame": f, "iterations": 3, "cost": 1.0, "seconds": 0.1,
             "pde": [30.0, 30.0] if f in lost else [3.0, 3.0], "n_flow": [10, 10], "n_silhouette": [50, 50],
             "recovered": f in recovered} for f in range(n)]
    (out_dir / "diagnostics.json").write_text(json.dumps({"frames": n, "per_frame": rows}))


def test_recovered_and_lost_frames_in_metrics_and_report(tmp_path):
    model, _, _, _ = _scene(tmp_path, n=6)
    _diagnostics(tmp_path, 6, recovered=(1, 4), lost=(4,))
    ev = evaluate_output(tmp_path, measure=False, model=model)
    assert ev.run_frames is not None
    assert np.flatnonzero(ev.run_frames.recovered).tolist() == [1, 4]
    assert np.flatnonzero(ev.run_frames.lost).tolist() == [4]
    tracking = metrics_dict(ev)["tracking"]
    assert tracking["recovered"] == 2 and tracking["recovered_frames"] == [1, 4]
    assert tracking["lost"] == 1 and tracking["lost_frames"] == [4]
    assert "ceiling" in tracking["lost_reasons"][0]
    html = report_html(ev)
    assert "2 of 6 frames were recovered by the recovery search (1, 4), and 1 still looks lost (4)" in html
    assert 'id="pde-recovered-0"' in html and 'id="pde-recovered-1"' in html and 'id="pde-lost-0"' in html
    assert html.count("<svg") == 1
    # Without diagnostics.json: no "tracking" in metrics.json, no section in the report.
    (tmp_path / "diagnostics.json").unlink()
    ev = evaluate_output(tmp_path, measure=False, model=model)
    assert ev.run_frames is None and "tracking" not in metrics_dict(ev)
    assert "Recovered and lost frames" not in report_html(ev)


def test_measure_shows_progress_on_request(tmp_path, capsys):
    model, motion, take, _ = _scene(tmp_path)
    measure_silhouettes(motion, model, take, progress=True)
    err = capsys.readouterr().err
    assert "eval" in err and "4/4" in err
    measure_silhouettes(motion, model, take, progress=False)
    assert capsys.readouterr().err == ""


def test_a_label_reads_on_a_white_image_and_a_dark_one():
    for background in (255, 0):
        img = np.full((120, 480, 3), background, np.uint8)
        out = report_images.label(img, "cam01")
        corner = out[:20, :60].reshape(-1, 3)
        assert np.any(np.all(corner >= 200, axis=1)) and np.any(np.all(corner <= 60, axis=1)), background
        assert np.array_equal(out[60:], img[60:]) and np.array_equal(img, np.full_like(img, background))
