"""The tracking options of `skintrack track` (and bench) become the TrackConfig they describe."""

import argparse

import pytest

from skintrack.commands.track import add_tracking_options, tracking_config
from skintrack.errors import InputError
from skintrack.track.tracker import TrackConfig


def _config(*argv):
    p = argparse.ArgumentParser()
    add_tracking_options(p)
    return tracking_config(p.parse_args(list(argv)))


def test_defaults_are_the_track_config_defaults():
    cfg = _config()
    d = TrackConfig()
    assert cfg.fit_shape == d.fit_shape == "auto" and cfg.recovery_search == d.recovery_search and cfg.recovery
    assert cfg.solver.silhouette.border_offset_px == d.solver.silhouette.border_offset_px == 0.5
    assert cfg.keyed_border_offset_px == d.keyed_border_offset_px == 0.0


def test_fit_shape_and_wide_recovery():
    cfg = _config("--fit-shape", "--wide-recovery")
    assert cfg.fit_shape == "on"  # the option alone
    assert cfg.recovery_search.directions and cfg.recovery_search.passes == 2
    assert _config("--fit-shape", "off").fit_shape == "off" and _config("--fit-shape", "auto").fit_shape == "auto"
    with pytest.raises(SystemExit):
        _config("--fit-shape", "sometimes")
    with pytest.raises(InputError, match="fit_shape"):
        TrackConfig(fit_shape=True)


def test_rematches():
    assert _config().solver.rematches == TrackConfig().solver.rematches == 0
    cfg = _config("--static-matches", "--rematches", "1", "--rounds", "4")
    assert cfg.solver.rematches == 1 and cfg.solver.outer_iterations == 4


def test_static_matches():
    assert _config().solver.dynamic_matches and TrackConfig().solver.dynamic_matches
    assert not _config("--static-matches").solver.dynamic_matches
