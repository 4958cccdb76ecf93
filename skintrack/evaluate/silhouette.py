"""Silhouette agreement between the observed and the model silhouettes (Ballan & Cortelazzo 2008).

PDE (pixel disagreement error), as the paper defines it: for one camera and frame, the number of
pixels where the observed and the model silhouettes disagree (their XOR), as a percentage of the
observed silhouette's pixels. IoU is |observed AND model| / |observed OR model|.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from skintrack.errors import InputError


def _as_masks(observed: np.ndarray, model: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    obs = np.asarray(observed)
    mod = np.asarray(model)
    if obs.shape != mod.shape or obs.ndim < 2:
        raise InputError(f"silhouettes must have the same (..., H, W) shape, got {obs.shape} and {mod.shape}")
    return obs.astype(bool, copy=False), mod.astype(bool, copy=False)


def pde(observed: np.ndarray, model: np.ndarray) -> np.ndarray | float:
    """Pixel disagreement error in percent.

    Args:
        observed: (..., H, W) bool (or {0, 255} uint8) observed silhouette(s).
        model: (..., H, W) the model silhouette(s), same shape.

    Returns:
        (...) float64 percent: 100 * |observed XOR model| / |observed|; NaN where the observed
        silhouette is empty. A float for a single pair of masks.
    """
    obs, mod = _as_masks(observed, model)
    return pde_from_counts(np.count_nonzero(obs ^ mod, axis=(-2, -1)), np.count_nonzero(obs, axis=(-2, -1)))


def pde_from_counts(xor, area) -> np.ndarray | float:
    """PDE in percent from pixel counts: 100 * xor / area, NaN where the observed area is 0.

    Args:
        xor: (...) int pixels where the silhouettes disagree; area: (...) int observed silhouette pixels.
    """
    xor, area = np.asarray(xor), np.asarray(area)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(area > 0, 100.0 * xor / np.maximum(area, 1), np.nan)
    return float(out) if out.ndim == 0 else out


def iou(observed: np.ndarray, model: np.ndarray) -> np.ndarray | float:
    """Intersection over union of (..., H, W) silhouettes: (...) float64 in [0, 1], NaN if both are empty."""
    obs, mod = _as_masks(observed, model)
    inter = np.count_nonzero(obs & mod, axis=(-2, -1))
    union = np.count_nonzero(obs | mod, axis=(-2, -1))
    out = np.where(union > 0, inter / np.maximum(union, 1), np.nan)
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class PdeSummary:
    """A row of the paper's Table 1 for one camera, or for all cameras together.

    Attributes:
        name: camera name, or "all".
        frames: number of frames with a defined PDE (non-empty observed silhouette).
        mean: mean PDE, percent.
        std: standard deviation of the PDE over those frames, percent.
        max: largest PDE, percent.
        mean_iou: mean IoU over the same frames (NaN when IoU was not measured).
    """

    name: str
    frames: int
    mean: float
    std: float
    max: float
    mean_iou: float


def summarize_pde(
    pde_percent: np.ndarray, camera_names: tuple[str, ...], iou_values: np.ndarray | None = None
) -> tuple[PdeSummary, ...]:
    """Per-camera and overall statistics of a PDE table.

    Args:
        pde_percent: (F, C) float64 PDE per frame and camera, percent, NaN where undefined.
        camera_names: (C,) names.
        iou_values: optional (F, C) IoU per frame and camera.

    Returns:
        C summaries (one per camera, in order) followed by the overall one named "all", where the
        overall PDE of a frame is the mean over its cameras (as the paper reports a sequence).
    """
    table = np.asarray(pde_percent, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != len(camera_names):
        raise InputError(f"PDE table must be (F, {len(camera_names)}), got {table.shape}")
    ious = None if iou_values is None else np.asarray(iou_values, dtype=np.float64)
    if ious is not None and ious.shape != table.shape:
        raise InputError(f"IoU table must be {table.shape}, got {ious.shape}")

    def row(name: str, values: np.ndarray, iv: np.ndarray | None) -> PdeSummary:
        ok = np.isfinite(values)
        v = values[ok]
        if v.size == 0:
            return PdeSummary(name, 0, float("nan"), float("nan"), float("nan"), float("nan"))
        mi = float("nan") if iv is None or not np.any(np.isfinite(iv[ok])) else float(np.nanmean(iv[ok]))
        return PdeSummary(name, int(v.size), float(v.mean()), float(v.std()), float(v.max()), mi)

    rows = [row(n, table[:, c], None if ious is None else ious[:, c]) for c, n in enumerate(camera_names)]
    with warnings.catch_warnings():
        # A frame where every camera is undefined has a NaN mean; that is the intended result.
        warnings.simplefilter("ignore", RuntimeWarning)
        per_frame = np.nanmean(table, axis=1) if table.shape[1] else np.full(table.shape[0], np.nan)
        per_frame_iou = None if ious is None else np.nanmean(ious, axis=1)
    rows.append(row("all", per_frame, per_frame_iou))
    return tuple(rows)
