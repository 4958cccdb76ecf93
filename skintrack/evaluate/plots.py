"""Small self-contained SVG plots for the HTML report (no plotting library).

`line_plot_svg` draws one or more series over a shared x axis (NaN values break a line);
`bar_plot_svg` draws labelled horizontal bars. Both return an ``<svg>`` element as text.
"""

from __future__ import annotations

import math
from html import escape
from typing import Sequence

import numpy as np

#: Series colours (colour-blind friendly, Okabe-Ito).
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000")


def nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    """About `n` round tick values (1, 2, 5 x 10^k steps) covering [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return np.array([0.0, 1.0])
    if hi <= lo:
        hi = lo + (abs(lo) if lo else 1.0)
    raw = (hi - lo) / max(n, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw)
    start = math.floor(lo / step) * step
    stop = math.ceil(hi / step) * step
    return np.arange(round((stop - start) / step) + 1) * step + start


def _fmt(v: float) -> str:
    return f"{v:.0f}" if abs(v - round(v)) < 1e-9 and abs(v) < 1e6 else f"{v:.3g}"


def line_plot_svg(
    x: np.ndarray,
    series: Sequence[tuple[str, np.ndarray]],
    title: str,
    xlabel: str,
    ylabel: str,
    width: int = 760,
    height: int = 280,
    hline: float | None = None,
) -> str:
    """An SVG line plot.

    Args:
        x: (N,) float64 abscissae (e.g. frame indices).
        series: (label, y (N,) float64) pairs; NaN entries leave gaps.
        title, xlabel, ylabel: text.
        width, height: pixels.
        hline: optional horizontal reference line (dashed), e.g. a threshold.
    """
    x = np.asarray(x, dtype=np.float64)
    ys = [np.asarray(y, dtype=np.float64) for _, y in series]
    left, right, top, bottom = 62, 150, 30, 44
    pw, ph = width - left - right, height - top - bottom
    finite = np.concatenate([y[np.isfinite(y)] for y in ys] + ([np.array([hline])] if hline is not None else []))
    y_lo = min(0.0, float(finite.min())) if finite.size else 0.0
    y_hi = float(finite.max()) if finite.size else 1.0
    yt = nice_ticks(y_lo, y_hi)
    x0, x1 = (float(x.min()), float(x.max())) if x.size else (0.0, 1.0)
    if x1 <= x0:
        x1 = x0 + 1.0
    xt = nice_ticks(x0, x1)
    xt = xt[(xt >= x0 - 1e-9) & (xt <= x1 + 1e-9)]
    y0, y1 = float(yt[0]), float(yt[-1])

    def px(v):
        return left + (v - x0) / (x1 - x0) * pw

    def py(v):
        return top + ph - (v - y0) / (y1 - y0) * ph

    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="11">',
        f'<rect width="{width}" height="{height}" fill="white"/>',
        f'<text x="{left}" y="18" font-size="13" font-weight="bold">{escape(title)}</text>',
    ]
    for v in yt:
        out.append(f'<line x1="{left}" x2="{left + pw}" y1="{py(v):.1f}" y2="{py(v):.1f}" stroke="#ddd"/>')
        out.append(f'<text x="{left - 6}" y="{py(v) + 4:.1f}" text-anchor="end">{_fmt(v)}</text>')
    for v in xt:
        out.append(f'<line x1="{px(v):.1f}" x2="{px(v):.1f}" y1="{top + ph}" y2="{top + ph + 4}" stroke="#333"/>')
        out.append(f'<text x="{px(v):.1f}" y="{top + ph + 16}" text-anchor="middle">{_fmt(v)}</text>')
    out.append(f'<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="none" stroke="#333"/>')
    out.append(f'<text x="{left + pw / 2}" y="{height - 8}" text-anchor="middle">{escape(xlabel)}</text>')
    out.append(
        f'<text transform="translate(14 {top + ph / 2}) rotate(-90)" text-anchor="middle">{escape(ylabel)}</text>'
    )
    if hline is not None:
        out.append(f'<line x1="{left}" x2="{left + pw}" y1="{py(hline):.1f}" y2="{py(hline):.1f}" '
                   'stroke="#c00" stroke-dasharray="5 4"/>')
    for i, ((label, _), y) in enumerate(zip(series, ys)):
        colour = PALETTE[i % len(PALETTE)]
        ok = np.isfinite(y)
        # Split the series at gaps into polylines.
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            pts = " ".join(f"{px(x[k]):.1f},{py(y[k]):.1f}" for k in range(a, b))
            if b - a == 1:
                out.append(f'<circle cx="{px(x[a]):.1f}" cy="{py(y[a]):.1f}" r="1.5" fill="{colour}"/>')
            else:
                out.append(f'<polyline points="{pts}" fill="none" stroke="{colour}" stroke-width="1.4"/>')
        ly = top + 12 + 16 * i
        out.append(f'<line x1="{left + pw + 12}" x2="{left + pw + 32}" y1="{ly}" y2="{ly}" stroke="{colour}" '
                   'stroke-width="2"/>')
        out.append(f'<text x="{left + pw + 37}" y="{ly + 4}">{escape(label)}</text>')
    out.append("</svg>")
    return "\n".join(out)


def bar_plot_svg(labels: Sequence[str], values: np.ndarray, title: str, xlabel: str, width: int = 760) -> str:
    """An SVG horizontal bar chart: labels (N,), values (N,) float64 >= 0 (NaN drawn as no bar)."""
    values = np.asarray(values, dtype=np.float64)
    bar, gap, left, top, bottom, right = 14, 4, 150, 30, 40, 30
    height = top + bottom + len(labels) * (bar + gap)
    pw = width - left - right
    finite = values[np.isfinite(values)]
    xt = nice_ticks(0.0, float(finite.max()) if finite.size else 1.0)
    x1 = float(xt[-1])
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="11">',
        f'<rect width="{width}" height="{height}" fill="white"/>',
        f'<text x="{left}" y="18" font-size="13" font-weight="bold">{escape(title)}</text>',
    ]
    base = top + len(labels) * (bar + gap)
    for v in xt:
        xp = left + v / x1 * pw
        out.append(f'<line x1="{xp:.1f}" x2="{xp:.1f}" y1="{top}" y2="{base}" stroke="#ddd"/>')
        out.append(f'<text x="{xp:.1f}" y="{base + 14}" text-anchor="middle">{_fmt(v)}</text>')
    for i, (label, v) in enumerate(zip(labels, values)):
        y = top + i * (bar + gap)
        out.append(f'<text x="{left - 6}" y="{y + bar - 3}" text-anchor="end">{escape(label)}</text>')
        if np.isfinite(v):
            out.append(f'<rect x="{left}" y="{y}" width="{max(v, 0.0) / x1 * pw:.1f}" height="{bar}" '
                       f'fill="{PALETTE[0]}"/>')
            out.append(f'<text x="{left + max(v, 0.0) / x1 * pw + 4:.1f}" y="{y + bar - 3}">{v:.1f}</text>')
    out.append(f'<text x="{left + pw / 2}" y="{height - 8}" text-anchor="middle">{escape(xlabel)}</text>')
    out.append("</svg>")
    return "\n".join(out)
