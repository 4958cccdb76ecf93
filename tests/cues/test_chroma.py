"""Exact order statistics of the chroma key estimate."""

import numpy as np
import pytest


def test_percentiles_from_counts_equal_numpy_on_the_data():
    from skintrack.cues.chroma import _percentile_of_counts

    rng = np.random.default_rng(3)
    levels = np.arange(256.0)
    for n in (1, 2, 7, 1000):
        x = rng.integers(0, 256, n)
        counts = np.bincount(x, minlength=256)
        for q in (0.0, 1.0, 37.5, 50.0, 99.0, 100.0):
            assert _percentile_of_counts(levels, counts, q) == pytest.approx(np.percentile(x, q), abs=1e-12)
        med = np.median(x)
        dev = np.abs(levels - med)  # unsorted values: the MAD's
        assert _percentile_of_counts(dev, counts, 50.0) == pytest.approx(np.median(np.abs(x - med)), abs=1e-12)
