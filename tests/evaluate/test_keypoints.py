"""The keypoint cross-check's summaries: frames and joints never triangulated are left out."""

import numpy as np
import pytest

from skintrack.evaluate.keypoints import KeypointCheck


def test_summaries_leave_out_what_was_not_triangulated():
    d = np.array([[0.02, np.nan], [0.04, np.nan], [np.nan, np.nan]])
    check = KeypointCheck(("left_knee", "left_wrist"), ("lowerleg01.L", "wrist.L"), d)
    np.testing.assert_allclose(check.per_joint_m[0], 0.03)
    assert np.isnan(check.per_joint_m[1])
    assert check.mean_m == pytest.approx(0.03) and check.frames == 2
    empty = KeypointCheck(("a",), ("b",), np.full((2, 1), np.nan))
    assert np.isnan(empty.mean_m) and empty.frames == 0
