"""Recovered and lost frames of a finished run, read from its diagnostics.json and config.json."""

from __future__ import annotations

import json

import numpy as np

from skintrack.evaluate.run_frames import read_run_frames


def _write_run(out, pde, recovered, loss=None, method="chroma"):
    out.mkdir(parents=True, exist_ok=True)
    per_frame = [{"frame": 10 + i, "pde": row, "n_silhouette": [100, 100], "recovered": rec, "seconds": 0.1}
                 for i, (row, rec) in enumerate(zip(pde, recovered))]
    (out / "diagnostics.json").write_text(json.dumps({"per_frame": per_frame}))
    if loss is not None:
        (out / "config.json").write_text(json.dumps({"config": {"loss": loss,
                                                                "cues": {"silhouette": {"method": method}}}}))


def test_a_spike_and_a_frame_over_the_ceiling_look_lost(tmp_path):
    pde = [[3.0, 3.0]] * 6 + [[9.0, 9.0]] + [[3.0, 3.0]] * 3 + [[20.0, None]]
    recovered = [False] * 7 + [True] + [False] * 3
    _write_run(tmp_path / "run", pde, recovered)
    r = read_run_frames(tmp_path / "run")
    np.testing.assert_array_equal(r.frame_indices, np.arange(10, 21))
    assert r.lost.tolist() == [False] * 6 + [True] + [False] * 3 + [True]
    assert r.recovered.tolist() == recovered and r.n_recovered == 1 and r.n_lost == 2
    assert "running median" in r.reasons[6] and "ceiling" in r.reasons[10] and r.reasons[0] is None


def test_the_runs_own_loss_settings_are_used(tmp_path):
    pde = [[3.0, 3.0]] * 4 + [[20.0, 20.0]]
    loss = {"window": 15, "min_history": 3, "pde_factor": 100.0, "pde_margin": 2.5, "pde_ceiling": 15.0,
            "person_pde_ceiling": 30.0, "collapse_fraction": 0.4}
    _write_run(tmp_path / "chroma", pde, [False] * 5, loss, "chroma")
    _write_run(tmp_path / "person", pde, [False] * 5, loss, "person")
    assert read_run_frames(tmp_path / "chroma").lost[-1]  # over the 15 % ceiling
    assert not read_run_frames(tmp_path / "person").lost[-1]  # the person ceiling is 30 %, no spike test


def test_a_run_without_diagnostics_has_no_flags(tmp_path):
    assert read_run_frames(tmp_path) is None
    (tmp_path / "diagnostics.json").write_text("{not json")
    assert read_run_frames(tmp_path) is None


def test_frames_the_second_pass_gave_are_flagged_and_reported(tmp_path):
    from skintrack.evaluate.report import Evaluation, _tracking_text

    pde = [[3.0, 3.0]] * 8
    _write_run(tmp_path / "run", pde, [False] * 8)
    diagnostics = json.loads((tmp_path / "run" / "diagnostics.json").read_text())
    diagnostics["second_pass"] = {"stretches": [[12, 15, 16]], "frames_replaced": [14, 15]}
    (tmp_path / "run" / "diagnostics.json").write_text(json.dumps(diagnostics))
    r = read_run_frames(tmp_path / "run")
    assert r.tracked_back.tolist() == [False] * 4 + [True, True] + [False] * 2 and r.n_tracked_back == 2
    assert r.first(5).tracked_back.tolist() == [False] * 4 + [True]
    ev = Evaluation.__new__(Evaluation)
    object.__setattr__(ev, "run_frames", r)
    text, _ = _tracking_text(ev)
    assert "2 frames took their pose from the second pass" in text and "(4–5)" in text
    _write_run(tmp_path / "plain", pde, [False] * 8)  # no second pass: none flagged
    assert not read_run_frames(tmp_path / "plain").tracked_back.any()
