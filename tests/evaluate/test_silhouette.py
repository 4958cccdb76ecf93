"""PDE and IoU."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.evaluate.silhouette import iou, pde, summarize_pde


def test_pde_counts_xor_over_observed_area():
    obs = np.zeros((10, 10), bool)
    obs[2:6, 2:7] = True  # 20 pixels
    mod = np.zeros((10, 10), bool)
    mod[3:6, 2:8] = True  # 18 pixels; overlap 15; xor = 5 + 3
    assert pde(obs, mod) == pytest.approx(100.0 * 8 / 20)
    assert iou(obs, mod) == pytest.approx(15 / 23)
    assert pde(obs, obs) == 0.0 and iou(obs, obs) == 1.0


def test_pde_accepts_uint8_masks_and_stacks(rng):
    obs = rng.random((3, 2, 20, 30)) > 0.5
    mod = rng.random((3, 2, 20, 30)) > 0.5
    stacked = pde((obs * 255).astype(np.uint8), mod)
    assert stacked.shape == (3, 2)
    assert stacked[1, 1] == pytest.approx(100.0 * np.sum(obs[1, 1] != mod[1, 1]) / np.sum(obs[1, 1]))


def test_pde_empty_observed_is_nan_and_shape_mismatch_fails():
    assert np.isnan(pde(np.zeros((4, 4), bool), np.ones((4, 4), bool)))
    assert np.isnan(iou(np.zeros((4, 4), bool), np.zeros((4, 4), bool)))
    with pytest.raises(InputError, match="same"):
        pde(np.zeros((4, 4)), np.zeros((4, 5)))


def test_summary_per_camera_and_overall():
    table = np.array([[1.0, 3.0], [2.0, np.nan], [3.0, 5.0]])
    rows = summarize_pde(table, ("a", "b"), iou_values=np.full((3, 2), 0.9))
    assert [r.name for r in rows] == ["a", "b", "all"]
    assert rows[0].frames == 3 and rows[0].mean == pytest.approx(2.0)
    assert rows[0].std == pytest.approx(np.std([1, 2, 3]))
    assert rows[1].frames == 2 and rows[1].max == 5.0
    assert rows[2].mean == pytest.approx(np.mean([2.0, 2.0, 4.0]))
    assert rows[2].mean_iou == pytest.approx(0.9)
    with pytest.raises(InputError):
        summarize_pde(table, ("a",))
