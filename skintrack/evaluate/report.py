"""`skintrack eval`: metrics of a tracker output, printed as a table, saved as metrics.json and as a
self-contained report.html (SVG plots and base64 PNG images inline).

PDE comes from re-measuring the motion against its take (`capture.measure_silhouettes`) when the take
can be opened, else from the tracker's own per-frame figures in motion.npz. Joint errors need ground
truth (`--gt`).
"""

from __future__ import annotations

import dataclasses
import datetime
import logging
from dataclasses import dataclass
from html import escape
from pathlib import Path

import numpy as np

from skintrack import __version__
from skintrack.errors import InputError
from skintrack.evaluate.capture import FrameImages, measure_silhouettes
from skintrack.evaluate.ground_truth import read_ground_truth
from skintrack.evaluate.images import fit_width, label, png_data_uri
from skintrack.evaluate.joints import JointErrors, joint_errors
from skintrack.evaluate.keypoints import KeypointCheck
from skintrack.evaluate.plots import bar_plot_svg, line_plot_svg
from skintrack.evaluate.silhouette import PdeSummary, summarize_pde
from skintrack.export.motion import Motion, read_motion
from skintrack.io_utils import write_json_atomic, write_text_atomic

log = logging.getLogger(__name__)

METRICS_FILE = "metrics.json"
REPORT_FILE = "report.html"
#: Width (pixels) of the images embedded in the report.
IMAGE_WIDTH = 480
#: How the PDE was obtained, in words.
_SOURCE = {"take": "re-measured on the take", "motion.npz": "as the tracker recorded it in motion.npz"}


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Everything `skintrack eval` reports.

    Attributes:
        motion: the evaluated motion.
        camera_names: (C,) cameras.
        pde: (F, C) float64 percent (NaN: not measured).
        iou: (F, C) float64 or None (not measured when PDE comes from motion.npz).
        pde_source: "take" (re-measured) or "motion.npz" (the tracker's figures).
        summaries: per-camera and overall PDE statistics (the paper's Table 1).
        joints: joint errors against ground truth, or None.
        gt_path: the ground truth used, or None.
        images: report images of chosen frames.
        videos: overlay videos written.
        keypoints: the tracked joints against triangulated body keypoints, or None.
        held_out: cameras of the take that the tracking did not use (its config.json `cameras`): their
            rows score the model against silhouettes it never saw, and "all" leaves them out.
    """

    motion: Motion
    camera_names: tuple[str, ...]
    pde: np.ndarray
    iou: np.ndarray | None
    pde_source: str
    summaries: tuple[PdeSummary, ...]
    joints: JointErrors | None
    gt_path: Path | None
    images: tuple[FrameImages, ...]
    videos: tuple[Path, ...]
    held_out: tuple[str, ...] = ()
    keypoints: KeypointCheck | None = None


def _report_frames(motion: Motion) -> list[int]:
    """The middle frame and the frame with the worst mean stored PDE (when known)."""
    frames = [motion.n_frames // 2]
    if motion.pde.size and np.any(np.isfinite(motion.pde)):
        finite = np.isfinite(motion.pde)
        per_frame = np.where(finite, motion.pde, 0.0).sum(axis=1) / np.maximum(finite.sum(axis=1), 1)
        per_frame[~finite.any(axis=1)] = -np.inf
        frames.append(int(np.argmax(per_frame)))
    return sorted(set(frames))


def run_silhouette_config(out_dir: Path):
    """The `SilhouetteConfig` the run in `out_dir` tracked with (its config.json), or None when the
    run has no readable config.json (then the defaults are used, with a log line)."""
    import json

    from skintrack.cues.silhouette import SilhouetteConfig
    from skintrack.io_utils import dataclass_from_dict

    path = Path(out_dir) / "config.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return dataclass_from_dict(SilhouetteConfig, data["config"]["cues"]["silhouette"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        log.info("%s: no silhouette settings of the run (%s): measuring with the defaults", path,
                 " ".join(str(e).split())[:120])
        return None


def run_tracked_cameras(out_dir: Path) -> tuple[str, ...]:
    """The cameras the run in `out_dir` tracked with (its config.json `cameras`); () for all of them."""
    import json

    try:
        data = json.loads((Path(out_dir) / "config.json").read_text(encoding="utf-8"))
        cameras = data["config"]["cameras"]
    except (OSError, ValueError, KeyError, TypeError):
        return ()
    return tuple(str(c) for c in cameras) if isinstance(cameras, list) else ()


def _summaries(table: np.ndarray, cams: tuple[str, ...], ious, held_out: tuple[str, ...]):
    """Per-camera rows and "all" over the tracked cameras, then a row per held-out camera."""
    if not held_out:
        return summarize_pde(table, cams, ious)
    used = [k for k, c in enumerate(cams) if c not in held_out]
    rows = list(summarize_pde(table[:, used], tuple(cams[k] for k in used), None if ious is None else ious[:, used]))
    for name in held_out:
        k = cams.index(name)
        row = summarize_pde(table[:, [k]], (name,), None if ious is None else ious[:, [k]])[0]
        rows.append(dataclasses.replace(row, name=f"{name} held out"))
    return tuple(rows)


def evaluate_output(
    out: str | Path,
    gt: str | Path | None = None,
    take: str | Path | None = None,
    stride: int = 1,
    measure: bool = True,
    video: bool = False,
    model=None,
    keypoints: bool = False,
) -> Evaluation:
    """Evaluate a tracker output (its directory); writes only the overlay videos (when `video`).

    Args:
        out: the tracker's output directory (motion.npz inside).
        gt: ground-truth .npz, or None.
        take: the take's directory (default: the one recorded in motion.npz).
        stride: re-measure PDE on every stride-th frame.
        measure: re-measure PDE against the take (False: use motion.npz's figures, no images).
        video: write OUT/overlay_<camera>.mp4 (model outline and skeleton over the input).
        model: the motion's `BodyModel` if already loaded.
        keypoints: also compare the tracked joints with body keypoints detected in every camera and
            triangulated (`skintrack.evaluate.keypoints`; needs the `person` extra and the take).
    """
    if stride < 1:
        raise InputError(f"stride must be >= 1, got {stride}")
    motion = read_motion(out)
    out_dir = motion.path.parent
    if model is None:
        from skintrack.export import load_motion_model

        model = load_motion_model(motion)

    opened = None
    take_dir = take if take is not None else (motion.take or None)
    if (measure or video) and take_dir is not None:
        from skintrack.take.take import open_take

        try:
            opened = open_take(take_dir, truncate=True)
        except InputError as e:
            if take is not None:
                raise
            log.warning("cannot open the motion's take (%s): using the PDE stored in motion.npz", e)
    elif measure or video:
        log.warning("motion.npz names no take: using its stored PDE, no images")
    if video and opened is None:
        raise InputError("--video needs the take (give --take)")

    silhouettes = run_silhouette_config(out_dir)
    if keypoints and opened is None:
        raise InputError("the keypoint cross-check needs the take (give --take)")
    # Where the re-measure runs the person model on every frame anyway, the keypoint check shares its pass.
    collector = None
    if (keypoints and measure and stride == 1 and silhouettes is not None and silhouettes.method == "person"
            and not opened.has_masks):
        from skintrack.evaluate.keypoints import KeypointCollector

        collector = KeypointCollector(motion, opened.cameras)
    if opened is not None and (measure or video):
        m = measure_silhouettes(motion, model, opened, _report_frames(motion) if measure else (),
                                stride if measure else motion.n_frames + 1, out_dir if video else None,
                                silhouette_config=silhouettes,
                                on_person=None if collector is None else collector.add)
        if measure:
            cams, table, ious, source, images = m.camera_names, m.pde, m.iou, "take", m.images
        else:
            cams, table, ious, source, images = motion.camera_names, motion.pde, None, "motion.npz", ()
        videos = m.videos
    else:
        cams, table, ious, source, images, videos = motion.camera_names, motion.pde, None, "motion.npz", (), ()

    joints, gt_path = None, None
    if gt is not None:
        truth = read_ground_truth(gt)
        gt_path = truth.path
        n = min(truth.n_frames, motion.n_frames)
        if truth.n_frames != motion.n_frames:
            log.warning("ground truth has %d frames, the motion %d: comparing the first %d",
                        truth.n_frames, motion.n_frames, n)
        joints = joint_errors(
            motion.bone_names, motion.bone_heads_world[:n], truth.bone_names, truth.bone_heads_world[:n],
            parents=np.asarray(model.parents), dofs=tuple(model.dofs),
            pred_theta=motion.theta[:n], pred_dof_names=motion.dof_names,
            gt_theta=None if truth.theta is None else truth.theta[:n], gt_dof_names=truth.dof_names,
        )
    check = None
    if collector is not None:
        check = collector.result()
    elif keypoints:
        from skintrack.evaluate.keypoints import keypoint_crosscheck

        check = keypoint_crosscheck(motion, opened, stride, None if silhouettes is None else silhouettes.person)
    tracked = run_tracked_cameras(out_dir)
    held_out = tuple(c for c in cams if tracked and c not in tracked) if source == "take" else ()
    return Evaluation(motion, tuple(cams), table, ious, source, _summaries(table, tuple(cams), ious, held_out),
                      joints, gt_path, tuple(images), tuple(videos), held_out, check)


def _num(v: float, digits: int = 2):
    return None if not np.isfinite(v) else round(float(v), digits)


def metrics_dict(ev: Evaluation) -> dict:
    """The content of metrics.json (lengths in millimetres, angles in degrees, PDE in percent)."""
    d: dict = {
        "skintrack_version": __version__,
        "motion": str(ev.motion.path),
        "frames": ev.motion.n_frames,
        "fps": ev.motion.fps,
        "pde_source": ev.pde_source,
        "pde": {
            "summary": [
                {"camera": s.name, "frames": s.frames, "mean_percent": _num(s.mean, 3),
                 "std_percent": _num(s.std, 3), "max_percent": _num(s.max, 3), "mean_iou": _num(s.mean_iou, 4)}
                for s in ev.summaries
            ],
            "cameras": list(ev.camera_names),
            "held_out": list(ev.held_out),
            "per_frame_percent": [[_num(v, 3) for v in row] for row in ev.pde],
        },
    }
    if ev.keypoints is not None:
        k = ev.keypoints
        d["keypoints"] = {
            "frames": k.frames,
            "mean_mm": _num(1000 * k.mean_m),
            "per_joint_mm": {n: _num(1000 * v) for n, v in zip(k.names, k.per_joint_m)},
            "bones": dict(zip(k.names, k.bones)),
        }
    if ev.joints is not None:
        j = ev.joints
        d["joints"] = {
            "ground_truth": str(ev.gt_path),
            "bones": list(j.bone_names),
            "mpjpe_mm": _num(1000 * j.mpjpe),
            "pa_mpjpe_mm": _num(1000 * j.pa_mpjpe),
            "per_joint_mm": {n: _num(1000 * v) for n, v in zip(j.bone_names, j.per_joint)},
            "per_frame_mm": [_num(1000 * v) for v in j.per_frame],
            "pa_per_frame_mm": [_num(1000 * v) for v in j.pa_per_frame],
            "lost_threshold_mm": 1000 * j.lost_threshold,
            "lost_frames": [int(f) for f in j.lost_frames],
            "hinges": [{"bone": h.bone, "method": h.method, "mean_deg": _num(h.mean_deg),
                        "max_deg": _num(float(np.max(h.per_frame_deg)) if h.per_frame_deg.size else np.nan)}
                       for h in j.hinges],
        }
    return d


def _mm(metres: float) -> str:
    return "-" if not np.isfinite(metres) else f"{1000 * metres:.0f} mm"


def table_text(ev: Evaluation) -> str:
    """The console table: PDE per camera and overall (frames, mean %, st. dev. %), then joint errors."""
    lines = [f"PDE ({_SOURCE[ev.pde_source]}), "
             f"{ev.motion.n_frames} frames at {ev.motion.fps:g} fps"]
    lines.append(f"{'camera':<16}{'frames':>8}{'mean %':>10}{'st.dev %':>10}{'max %':>10}{'IoU':>8}")
    for s in ev.summaries:
        lines.append(f"{s.name:<16}{s.frames:>8d}{s.mean:>10.2f}{s.std:>10.2f}{s.max:>10.2f}"
                     f"{'' if not np.isfinite(s.mean_iou) else f'{s.mean_iou:.3f}':>8}")
    if ev.held_out:
        lines.append(f"held out: {', '.join(ev.held_out)}, which the tracking did not use ('all' leaves them out)")
    if ev.keypoints is not None:
        k = ev.keypoints
        lines.append("")
        lines.append(f"Keypoint cross-check over {k.frames} frames: tracked joints {1000 * k.mean_m:.0f} mm from the "
                     "joints triangulated from 2D body keypoints")
        lines.append("  " + ", ".join(f"{n} {_mm(v)}" for n, v in zip(k.names, k.per_joint_m)))
    if ev.joints is not None:
        j = ev.joints
        lines.append("")
        lines.append(f"Joint errors over {len(j.bone_names)} bones ({ev.gt_path.name}):")
        lines.append(f"  MPJPE {1000 * j.mpjpe:.1f} mm   PA-MPJPE {1000 * j.pa_mpjpe:.1f} mm   "
                     f"lost frames (> {1000 * j.lost_threshold:.0f} mm): {len(j.lost_frames)}")
        worst = np.argsort(j.per_joint)[::-1][:5]
        lines.append("  worst joints: " + ", ".join(f"{j.bone_names[i]} {1000 * j.per_joint[i]:.0f} mm"
                                                   for i in worst))
        for h in j.hinges:
            lines.append(f"  hinge {h.bone:<18} {h.mean_deg:6.1f} deg ({h.method})")
    return "\n".join(lines)


_CSS = """body{font-family:sans-serif;margin:24px;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:8px 0 18px}td,th{border:1px solid #ccc;padding:4px 10px;text-align:right}
th{background:#f2f2f2}td:first-child,th:first-child{text-align:left}img{margin:4px;border:1px solid #ccc}
figure{display:inline-block;margin:4px}figcaption{font-size:12px;color:#555}
.key span{padding:2px 8px;margin-right:6px}"""


def _cell(v: float, fmt: str = "{:.2f}") -> str:
    return "&ndash;" if not np.isfinite(v) else fmt.format(v)


def report_html(ev: Evaluation) -> str:
    """The self-contained HTML report."""
    m = ev.motion
    frames = np.arange(m.n_frames)
    h = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'><title>skintrack report</title>",
         f"<style>{_CSS}</style></head><body>", "<h1>skintrack capture report</h1>",
         f"<p>{escape(str(m.path))}: {m.n_frames} frames at {m.fps:g} fps, model {escape(m.model)}, take "
         f"{escape(m.take or 'unknown')}. skintrack {__version__}, "
         f"{datetime.datetime.now().strftime('%Y-%m-%d %H:%M')}.</p>",
         "<h2>Silhouette agreement (PDE)</h2>",
         "<p>PDE: pixels where the observed and the model silhouettes disagree, as a percentage of the observed "
         f"silhouette's pixels, per camera and frame ({_SOURCE[ev.pde_source]}).</p>",
         "<table><tr><th>camera</th><th>frames</th><th>mean %</th><th>st. dev. %</th><th>max %</th><th>IoU</th></tr>"]
    for s in ev.summaries:
        h.append(f"<tr><td>{escape(s.name)}</td><td>{s.frames}</td><td>{_cell(s.mean)}</td><td>{_cell(s.std)}</td>"
                 f"<td>{_cell(s.max)}</td><td>{_cell(s.mean_iou, '{:.3f}')}</td></tr>")
    h.append("</table>")
    if ev.pde.shape[1]:
        h.append(line_plot_svg(frames, [(c, ev.pde[:, i]) for i, c in enumerate(ev.camera_names)],
                               "PDE per frame", "frame", "PDE %"))
    if ev.joints is not None:
        j = ev.joints
        h += ["<h2>Joint errors</h2>",
              f"<p>Against {escape(str(ev.gt_path))}, over the {len(j.bone_names)} bones named alike in both. "
              "PA-MPJPE: after a per-frame similarity (Procrustes with scale) alignment.</p>",
              "<table><tr><th>metric</th><th>value</th></tr>",
              f"<tr><td>MPJPE</td><td>{1000 * j.mpjpe:.1f} mm</td></tr>",
              f"<tr><td>PA-MPJPE</td><td>{1000 * j.pa_mpjpe:.1f} mm</td></tr>",
              f"<tr><td>lost frames (MPJPE &gt; {1000 * j.lost_threshold:.0f} mm)</td><td>{len(j.lost_frames)} of "
              f"{j.per_frame.size}</td></tr>"]
        for hg in j.hinges:
            h.append(f"<tr><td>hinge {escape(hg.bone)} ({hg.method})</td><td>{hg.mean_deg:.1f}&deg;</td></tr>")
        h.append("</table>")
        h.append(line_plot_svg(frames[: j.per_frame.size], [("MPJPE", 1000 * j.per_frame),
                                                           ("PA-MPJPE", 1000 * j.pa_per_frame)],
                               "Joint error per frame", "frame", "mm", hline=1000 * j.lost_threshold))
        h.append(bar_plot_svg(j.bone_names, 1000 * j.per_joint, "Mean error per joint", "mm"))
        if j.hinges:
            h.append(line_plot_svg(frames[: j.per_frame.size], [(hg.bone, hg.per_frame_deg) for hg in j.hinges],
                                   "Hinge joint-angle error per frame", "frame", "degrees"))
    if ev.images:
        h += ["<h2>Silhouettes and overlays</h2>",
              "<p class='key'><span style='background:#dc2828;color:white'>observed only</span>"
              "<span style='background:#28aa3c;color:white'>model only</span>"
              "<span style='background:#969696;color:white'>both</span></p>"]
        for fi in ev.images:
            h.append(f"<h3>Frame {fi.frame}</h3><div>")
            for c, (cmp_img, over) in enumerate(zip(fi.comparison, fi.overlay)):
                cap = f"{ev.camera_names[c]}: PDE {_cell(fi.pde[c])} %"
                for img in (cmp_img, over):
                    uri = png_data_uri(fit_width(label(img, ev.camera_names[c]), IMAGE_WIDTH))
                    h.append(f"<figure><img src='{uri}' alt='{escape(cap)}'><figcaption>{escape(cap)}"
                             "</figcaption></figure>")
            h.append("</div>")
    if ev.videos:
        h.append("<p>Overlay videos: " + ", ".join(escape(p.name) for p in ev.videos) + " (beside this report).</p>")
    h.append("</body></html>")
    return "\n".join(h) + "\n"


def run_eval(out: str | Path, **options) -> Evaluation:
    """Evaluate (see `evaluate_output` for the options) and write OUT/metrics.json and OUT/report.html."""
    from skintrack.export.motion import motion_path
    from skintrack.io_utils import prepare_output_dir

    prepare_output_dir(motion_path(out).parent, "run folder")  # before the work, not after it
    ev = evaluate_output(out, **options)
    out_dir = ev.motion.path.parent
    write_json_atomic(out_dir / METRICS_FILE, metrics_dict(ev))
    write_text_atomic(out_dir / REPORT_FILE, report_html(ev))
    return ev
