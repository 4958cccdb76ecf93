"""Tracking a shared sample take of the independent generator (its own skinning, clothing texture,
multisampling, H.264): the cross-check of the project's own synthetic takes."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import shared_path

#: Frames tracked from the start of walk_131_01 (10 rest frames, 15 blending into the walk, then the walk).
FRAMES = 45
#: Mean MPJPE bound (mm) over those frames against the 104-bone ground truth. Measured 8.6 mm with the
#: trunk and neck limits of +-80 degrees; 15.4 mm with the anatomical ranges used before, against which the
#: tracked trunk hunched (spine01 flex at its bound).
MPJPE_MAX_MM = 12.0


@pytest.mark.slow
def test_sample_walk_tracks_within_bound(tmp_path):
    from skintrack.track.run import run_track

    take = shared_path("takes", "walk_131_01")
    gt = np.load(shared_path("takes", "walk_131_01_gt.npz"))
    glb = shared_path("models", "anny_neutral.glb")
    result = run_track(take, glb, tmp_path / "out", stop=FRAMES, exports=(), progress=False)
    motion = np.load(tmp_path / "out" / "motion.npz")
    names = list(gt["bone_names"])
    idx = [names.index(b) for b in motion["bone_names"]]
    err = np.linalg.norm(motion["bone_heads_world"] - gt["bone_heads_world"][motion["frame_indices"]][:, idx],
                         axis=2).mean(axis=1) * 1000
    assert len(result.frames) == FRAMES
    assert err.mean() < MPJPE_MAX_MM, err.round(1)
    assert err.max() < 50.0, err.round(1)
