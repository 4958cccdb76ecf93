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
