"""The report's plots, drawn with matplotlib's SVG backend and returned as inline ``<svg>`` text.

`pde_plot_svg` (PDE per frame per camera), `joint_error_plot_svg` (MPJPE / PA-MPJPE per frame with
the lost threshold), `joint_bar_plot_svg` (mean error per joint) and `hinge_plot_svg` (hinge angle
errors per frame). The per-frame plots shade the frames the tracker recovered and the frames it
still flags as lost (`FrameMarks`, from `skintrack.evaluate.run_frames`): lost frames shaded red, recovered
frames as a green band along the top.

Each figure is a `matplotlib.figure.Figure` of its own (no pyplot and its current figure), drawn under
`matplotlib.rc_context` with text kept as SVG text and a fixed hash salt, so the same input gives
byte-identical SVG; rc_context swaps the process-wide rcParams, so a lock keeps threads from drawing
under each other's settings. Matplotlib is imported only inside these functions, so
`skintrack track` does not pay for it. Measured (benchmarks/bench_report_plots.py, 2 shared cores at
load 2-3): importing matplotlib costs 0.6-0.9 s and a 1000-frame, 4-camera PDE plot 0.17 s and 103 kB
(the first plot of a process 0.7-1.0 s, loading the font cache), against 0.013 s and 49 kB for the
hand-written SVG plot this replaced; hand-written is faster and smaller, but the sample walk's four
plots (130 frames) took 1.4 s in a fresh process, import included, and 0.1 MB, small next to its
re-measure pass (10 s at stride 5) and its PNG images (3.2 MB), so no plot is kept hand-written:
matplotlib gives the tick layout, legends and frame marks for free. The silhouettes' colour key stays hand-written HTML (see `report.py`).
"""

from __future__ import annotations

import io
import re
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

#: Series colours (colour-blind friendly, Okabe-Ito).
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000")
#: Shading of the frames the tracker recovered and of those it still flags as lost.
RECOVERED_COLOUR = "#2ca02c"
LOST_COLOUR = "#d62728"
#: Height of the recovered frames' band at the top of a per-frame plot, a fraction of the axes.
RECOVERED_BAND = 0.06
#: Figure width and per-frame plot height, inches (at 100 % zoom about 860 px wide).
WIDTH_IN = 9.0
HEIGHT_IN = 3.2
#: Held while a figure is drawn under `_rc` (rcParams are global to the process).
_RC_LOCK = threading.Lock()
#: Font sizes, points.
FONT_SIZE = 11
TITLE_SIZE = 12


@dataclass(frozen=True, eq=False)
class FrameMarks:
    """Frames to mark on the per-frame plots.

    Attributes:
        recovered: (K,) int64 frames whose estimate the tracker's recovery search replaced.
        lost: (L,) int64 frames the tracker's loss test still flags on the final estimate.
    """

    recovered: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    lost: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def _rc(name: str) -> dict:
    """rcParams of every report figure; the plot's `name` salts the SVG ids: reproducible, and
    different between the plots of one page."""
    return {
        "svg.fonttype": "none",  # text stays <text>: small, selectable, crisp
        "svg.hashsalt": f"skintrack-{name}",
        "font.family": "sans-serif",
        "font.sans-serif": ["DejaVu Sans", "Arial", "Helvetica"],
        "font.size": FONT_SIZE,
        "axes.titlesize": TITLE_SIZE,
        "axes.titleweight": "bold",
        "axes.labelsize": FONT_SIZE,
        "xtick.labelsize": FONT_SIZE,
        "ytick.labelsize": FONT_SIZE,
        "legend.fontsize": FONT_SIZE,
        "axes.grid": True,
        "grid.color": "#dddddd",
        "grid.linewidth": 0.8,
        "axes.axisbelow": True,
    }


_PROLOG = re.compile(r"\A.*?(?=<svg\b)", re.DOTALL)
_GROUP_ID = re.compile(r'<g id="([^"]*)">')


def _svg_text(fig, name: str) -> str:
    """The figure as an ``<svg>`` element to inline in HTML: no XML prolog or doctype, no metadata
    (date, creator: the same input gives the same bytes).

    The ``<g id=...>`` names matplotlib gives every group (figure_1, axes_1, ...) would repeat between
    the plots of one page, where ids must be unique: they get the plot's `name` as a prefix. The ids
    that are referred to (clip paths, markers) are hashes salted with the plot's name (`_rc`).
    """
    buf = io.StringIO()
    fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None, "Format": None, "Type": None})
    svg = _PROLOG.sub("", buf.getvalue(), count=1)
    return _GROUP_ID.sub(lambda m: f'<g id="{name}-{m.group(1)}">', svg).strip() + "\n"


def _runs(frames: np.ndarray) -> list[tuple[int, int]]:
    """Runs of consecutive values of sorted unique (K,) int64 `frames`: [(first, last), ...]."""
    f = np.unique(np.asarray(frames, dtype=np.int64))
    if f.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(f) > 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [f.size - 1]])
    return [(int(f[a]), int(f[b])) for a, b in zip(starts, ends)]


def _shade(ax, marks: FrameMarks | None) -> None:
    """Mark the lost frames as full-height red shading and the recovered frames as a green band along
    the top of the axes (each frame f spans f +- 0.5), one legend entry each. Two full-height shadings
    would mix into a third colour where a frame is both (recovered, yet still lost), which the legend
    would not explain. The k-th run of consecutive frames is the SVG group "<plot>-recovered-<k>" (or
    "<plot>-lost-<k>")."""
    if marks is None:
        return
    for k, (a, b) in enumerate(_runs(marks.lost)):
        ax.axvspan(a - 0.5, b + 0.5, color=LOST_COLOUR, alpha=0.2, lw=0, zorder=0, gid=f"lost-{k}",
                   label=f"lost (tracker): {len(np.unique(marks.lost))}" if k == 0 else None)
    for k, (a, b) in enumerate(_runs(marks.recovered)):
        ax.axvspan(a - 0.5, b + 0.5, ymin=1.0 - RECOVERED_BAND, ymax=1.0, color=RECOVERED_COLOUR, alpha=0.9, lw=0,
                   zorder=1.5, gid=f"recovered-{k}",
                   label=f"recovered: {len(np.unique(marks.recovered))}" if k == 0 else None)


def _isolated(y: np.ndarray) -> np.ndarray:
    """(N,) bool: finite entries of (N,) float64 `y` with no finite neighbour (a line cannot show them)."""
    ok = np.isfinite(y)
    left = np.concatenate([[False], ok[:-1]])
    right = np.concatenate([ok[1:], [False]])
    return ok & ~left & ~right


def _frame_plot(
    x: np.ndarray,
    series: Sequence[tuple[str, np.ndarray]],
    title: str,
    ylabel: str,
    name: str,
    marks: FrameMarks | None,
    extra=None,
    n_frames: int | None = None,
) -> str:
    """A per-frame line plot as SVG text.

    Args:
        x: (N,) frame numbers (int64 or float64), increasing.
        series: (label, y (N,) float64) pairs; NaN entries leave gaps, isolated points get a dot. The
            line of series i is the SVG group with id "<name>-series-<i>".
        title, ylabel: text.
        name: the plot's name (SVG id prefix and hash salt).
        marks: frames to shade, or None.
        extra: optional callable(ax) drawing more (a threshold line, markers) before the legend.
        n_frames: the x axis spans frames 0 to n_frames - 1 (default: the range of `x`).
    """
    import matplotlib
    from matplotlib.figure import Figure

    x = np.asarray(x, dtype=np.float64)
    with _RC_LOCK, matplotlib.rc_context(_rc(name)):
        fig = Figure(figsize=(WIDTH_IN, HEIGHT_IN), layout="constrained")
        ax = fig.add_subplot()
        for i, (label, y) in enumerate(series):
            y = np.asarray(y, dtype=np.float64)
            colour = PALETTE[i % len(PALETTE)]
            ax.plot(x, y, color=colour, lw=1.5, label=label, gid=f"series-{i}")
            lone = _isolated(y)
            if lone.any():
                ax.plot(x[lone], y[lone], ls="none", marker="o", ms=3, color=colour, gid=f"points-{i}")
        if extra is not None:
            extra(ax)
        _shade(ax, marks)  # after the lines, so that the legend lists the lines first; drawn below them
        if n_frames is not None:
            ax.set_xlim(-0.5, max(n_frames, 1) - 0.5)
        elif x.size:
            ax.set_xlim(float(x.min()) - 0.5, float(x.max()) + 0.5)
        if marks is not None and len(marks.recovered):
            ax.margins(y=0.05 + RECOVERED_BAND)  # headroom: the band must not hide the top of the data
        ax.set_ylim(bottom=0.0)
        ax.set_title(title, loc="left")
        ax.set_xlabel("frame")
        ax.set_ylabel(ylabel)
        # At the right, beside the data (above the axes, in rows, matplotlib fills the columns first,
        # which scrambles the order); the labels are kept short so that the axes keep most of the width.
        fig.legend(loc="outside right upper", frameon=False)
        return _svg_text(fig, name)


def pde_plot_svg(frames: np.ndarray, pde_percent: np.ndarray, camera_names: Sequence[str],
                 marks: FrameMarks | None = None, n_frames: int | None = None) -> str:
    """PDE per frame, one line per camera (the paper's Fig. 4), as an ``<svg>`` element.

    Args:
        frames: (N,) int64 frame numbers of the rows.
        pde_percent: (N, C) float64 PDE, percent; NaN: not measured.
        camera_names: (C,) legend labels.
        marks: recovered / lost frames to shade, or None.
        n_frames: the motion's length: the x axis spans all its frames even where only some were
            measured (default: the range of `frames`).
    """
    pde_percent = np.asarray(pde_percent, dtype=np.float64).reshape(len(frames), -1)
    series = [(str(c), pde_percent[:, i]) for i, c in enumerate(camera_names)]
    return _frame_plot(frames, series, "PDE per frame", "PDE (%)", "pde", marks, n_frames=n_frames)


def joint_error_plot_svg(frames: np.ndarray, mpjpe_mm: np.ndarray, pa_mpjpe_mm: np.ndarray, threshold_mm: float,
                         over_threshold: np.ndarray = (), marks: FrameMarks | None = None) -> str:
    """Joint error per frame against ground truth, with the lost threshold, as an ``<svg>`` element.

    Args:
        frames: (N,) int64 frame numbers.
        mpjpe_mm, pa_mpjpe_mm: (N,) float64 MPJPE and PA-MPJPE per frame, millimetres.
        threshold_mm: the lost threshold (a dashed line).
        over_threshold: (L,) int64 positions in `frames` whose MPJPE exceeds it (markers on the line,
            the SVG group "joints-over-threshold"; the threshold line is "joints-threshold").
        marks: recovered / lost frames (the tracker's own test) to shade, or None.
    """
    x = np.asarray(frames, dtype=np.float64)
    y = np.asarray(mpjpe_mm, dtype=np.float64)
    over = np.asarray(over_threshold, dtype=np.int64)

    def extra(ax):
        ax.axhline(threshold_mm, color="#aa0000", ls=(0, (5, 4)), lw=1.2, gid="threshold",
                   label=f"threshold {threshold_mm:.0f} mm")
        if over.size:
            ax.plot(x[over], y[over], ls="none", marker="v", ms=5, color="#aa0000", gid="over-threshold",
                    label=f"MPJPE > {threshold_mm:.0f} mm: {over.size}")

    return _frame_plot(frames, [("MPJPE", y), ("PA-MPJPE", pa_mpjpe_mm)], "Joint error per frame", "error (mm)",
                       "joints", marks, extra)


def hinge_plot_svg(frames: np.ndarray, series: Sequence[tuple[str, np.ndarray]],
                   marks: FrameMarks | None = None) -> str:
    """Hinge joint-angle error per frame, one line per hinge bone, as an ``<svg>`` element.

    Args:
        frames: (N,) int64 frame numbers.
        series: (bone name, (N,) float64 absolute angle error, degrees) pairs.
        marks: recovered / lost frames to shade, or None.
    """
    return _frame_plot(frames, series, "Hinge joint-angle error per frame", "error (degrees)", "hinges", marks)


def joint_bar_plot_svg(names: Sequence[str], values_mm: np.ndarray) -> str:
    """Mean error per joint as labelled horizontal bars (first joint on top), as an ``<svg>`` element.

    Args:
        names: (N,) joint names.
        values_mm: (N,) float64 mean error, millimetres; NaN: no bar (zero length), labelled "n/a".
            Bar i is the SVG group "per-joint-bar-<i>".
    """
    import matplotlib
    from matplotlib.figure import Figure

    values = np.asarray(values_mm, dtype=np.float64)
    ok = np.isfinite(values)
    with _RC_LOCK, matplotlib.rc_context(_rc("per-joint")):
        fig = Figure(figsize=(WIDTH_IN, 1.0 + 0.24 * max(len(names), 1)), layout="constrained")
        ax = fig.add_subplot()
        y = np.arange(len(names))
        bars = ax.barh(y, np.where(ok, values, 0.0), height=0.7, color=PALETTE[0])
        for i, bar in enumerate(bars):
            bar.set_gid(f"bar-{i}")
        ax.bar_label(bars, labels=[f"{v:.1f}" if k else "n/a" for v, k in zip(values, ok)], padding=3,
                     fontsize=FONT_SIZE - 1)
        ax.set_yticks(y, [str(n) for n in names])
        ax.set_ylim(len(names) - 0.5, -0.5)
        top = float(values[ok].max()) if ok.any() else 1.0
        ax.set_xlim(0.0, 1.12 * top if top > 0 else 1.0)  # room for the value labels
        ax.grid(axis="y", visible=False)
        ax.set_title("Mean error per joint", loc="left")
        ax.set_xlabel("error (mm)")
        return _svg_text(fig, "per-joint")
