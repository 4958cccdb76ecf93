from __future__ import annotations

import numpy as np
import pytest

from skintrack.cli import main
from skintrack.cues.extract import CameraCues, CueConfig, CueExtractor, FrameCues
from skintrack.cues.silhouette import SilhouetteConfig
from skintrack.errors import InputError
from tests.conftest import shared_path
from tests.cues.synthetic import chroma_image, iou


def test_extractor_frames_in_order(rng):
    frames = [[chroma_image(rng) for _ in range(2)] for _ in range(3)]
    config = CueConfig(silhouette=SilhouetteConfig(method="chroma"))
    with CueExtractor(config, n_cameras=2) as extractor:
        first = extractor.process(0, [im for im, _ in frames[0]])
        second = extractor.process(1, [im for im, _ in frames[1]])
        jumped = extractor.process(5, [im for im, _ in frames[2]])
    assert isinstance(first, FrameCues) and len(first.cameras) == 2
    assert all(isinstance(c, CameraCues) for c in first.cameras)
    assert all(c.flow is None for c in first.cameras) and all(c.flow is None for c in jumped.cameras)
    assert all(c.flow is not None and c.flow.n_tracks > 50 for c in second.cameras)
    for cues, (_, truth) in zip(second.cameras, frames[1]):
        assert iou(cues.mask, truth) > 0.95
        assert cues.border.n_points > 100


def test_extractor_uses_given_masks(rng):
    image, truth = chroma_image(rng)
    with CueExtractor(CueConfig(flow=False), n_cameras=1) as extractor:
        cues = extractor.process(0, [image], [truth])
    assert np.array_equal(cues.cameras[0].mask > 0, truth) and cues.cameras[0].flow is None


def test_extractor_bad_input(rng):
    image, _ = chroma_image(rng)
    with CueExtractor(CueConfig(), n_cameras=2) as extractor:
        with pytest.raises(InputError, match="expected 2"):
            extractor.process(0, [image])
    with pytest.raises(InputError):
        CueExtractor(CueConfig(), n_cameras=0)


@pytest.mark.slow
def test_cli_writes_pictures(tmp_path):
    take = shared_path("takes", "walk_131_01")
    assert main(["cues", str(take), "--frame", "40", "-o", str(tmp_path / "out")]) == 0
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == sorted(f"{kind}_{c:02d}.png" for kind in ("mask", "border", "flow") for c in range(1, 5))


def test_cli_bad_input(tmp_path, capsys):
    assert main(["cues", str(tmp_path / "missing"), "--frame", "0", "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("skintrack: error:") and "\n" not in err
    assert main(["cues", str(tmp_path), "--frame", "0", "-o", str(tmp_path / "o"), "--hue-tolerance", "500"]) == 2
    err = capsys.readouterr().err.strip()
    assert "hue tolerance" in err and "\n" not in err
