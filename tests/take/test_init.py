import json

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.geometry import so3
from skintrack.take import Placement, read_init, write_init
from tests.conftest import shared_path
from tests.tolerances import ROTATION_ATOL


def test_round_trip(rng, tmp_path):
    M = np.eye(4)
    M[:3, :3] = so3.exp(rng.normal(size=3))
    M[:3, 3] = rng.normal(size=3)
    write_init(tmp_path / "init.json", M)
    back = read_init(tmp_path / "init.json")
    assert isinstance(back, Placement) and back.pose == "rest"
    assert np.allclose(back.world_from_model, M, atol=ROTATION_ATOL, rtol=0)
    data = json.loads((tmp_path / "init.json").read_text())
    assert np.allclose(data["world_from_model"]["rotation"][1], M[1, :3])  # row-major


@pytest.mark.parametrize("take", ["walk_131_01", "cartwheel_49_08"])
def test_reads_shared_init(take):
    placement = read_init(shared_path("takes", take, "init.json"))
    R = placement.world_from_model[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    # The model's +Y (up, glTF) is the world's +Z (up, the sample takes).
    assert np.allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-9)


@pytest.mark.parametrize(
    "world_from_model, match",
    [
        ({"rotation": np.diag([1.0, 1.0, -1.0]).tolist(), "translation": [0, 0, 0]}, "not a rotation"),
        ({"rotation": (1.01 * np.eye(3)).tolist(), "translation": [0, 0, 0]}, "not a rotation"),
        ({"rotation": np.eye(3).ravel().tolist(), "translation": [0, 0, 0]}, "must be 3x3"),
        ({"rotation": np.eye(3).tolist(), "translation": [0, 0]}, "3 numbers"),
        ({"rotation": np.eye(3).tolist(), "translation": ["a", 0, 0]}, "must be numbers"),
    ],
)
def test_validation(tmp_path, world_from_model, match):
    path = tmp_path / "init.json"
    path.write_text(json.dumps({"world_from_model": world_from_model, "pose": "rest"}))
    with pytest.raises(InputError, match=match) as e:
        read_init(path)
    assert str(e.value).startswith(str(path)) and "\n" not in str(e.value)


def test_other_errors(tmp_path):
    path = tmp_path / "init.json"
    path.write_text(json.dumps({"world_from_model": {"rotation": np.eye(3).tolist(), "translation": [0, 0, 0]},
                                "pose": "t-pose"}))
    with pytest.raises(InputError, match="pose must be one of rest"):
        read_init(path)
    path.write_text("{")
    with pytest.raises(InputError, match="not valid JSON"):
        read_init(path)
    path.write_text("{}")
    with pytest.raises(InputError, match="missing 'world_from_model'"):
        read_init(path)
    with pytest.raises(InputError, match="does not exist"):
        read_init(tmp_path / "none.json")
