"""`skintrack eval` measures with the silhouettes the run used (its config.json), not the defaults."""

from __future__ import annotations

import dataclasses
import json

import pytest

from skintrack.cues.chroma import ChromaConfig
from skintrack.cues.extract import CueConfig
from skintrack.cues.silhouette import SilhouetteConfig
from skintrack.errors import InputError
from skintrack.evaluate.report import run_silhouette_config
from skintrack.io_utils import dataclass_from_dict
from skintrack.track.tracker import TrackConfig


def test_the_runs_silhouette_settings_are_read_back(tmp_path):
    silhouette = SilhouetteConfig(method="person", chroma=ChromaConfig(key_hue_deg=120.0))
    config = TrackConfig(cues=dataclasses.replace(CueConfig(), silhouette=silhouette), cameras=("a", "b"))
    (tmp_path / "config.json").write_text(json.dumps({"config": dataclasses.asdict(config)}))
    assert run_silhouette_config(tmp_path) == silhouette
    assert dataclass_from_dict(TrackConfig, dataclasses.asdict(config)) == config  # tuples, nesting
    assert run_silhouette_config(tmp_path / "elsewhere") is None


def test_bad_values_are_refused_by_the_class():
    with pytest.raises(InputError, match="SilhouetteConfig"):
        dataclass_from_dict(SilhouetteConfig, {"method": "magic"})
    with pytest.raises(InputError, match="expected an object"):
        dataclass_from_dict(SilhouetteConfig, [1, 2])


def test_cameras_the_run_did_not_use_are_reported_as_held_out(tmp_path):
    import numpy as np

    from skintrack.evaluate.report import _summaries, run_tracked_cameras

    config = TrackConfig(cameras=("c1", "c2", "c4"))
    (tmp_path / "config.json").write_text(json.dumps({"config": dataclasses.asdict(config)}))
    assert run_tracked_cameras(tmp_path) == ("c1", "c2", "c4")
    assert run_tracked_cameras(tmp_path / "none") == ()
    table = np.array([[10.0, 12.0, 30.0, 14.0], [10.0, 12.0, 50.0, 14.0]])
    ious = np.array([[0.9, 0.88, 0.6, 0.86], [0.9, 0.88, 0.4, 0.86]])
    rows = _summaries(table, ("c1", "c2", "c3", "c4"), ious, ("c3",))
    assert [r.name for r in rows] == ["c1", "c2", "c4", "all", "c3 held out"]
    assert rows[3].mean == pytest.approx(12.0)  # "all" leaves the held-out camera out
    assert rows[4].mean == pytest.approx(40.0) and rows[4].mean_iou == pytest.approx(0.5)
    assert [r.name for r in _summaries(table, ("c1", "c2", "c3", "c4"), ious, ())][-1] == "all"
