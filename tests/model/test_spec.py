import numpy as np
import pytest
import yaml

from skintrack.errors import InputError
from skintrack.model.load import load_model
from skintrack.model.spec import default_spec_path, read_spec
from tests.conftest import shared_path


def _papers_dofs_per_bone(feet: int) -> dict[str, int]:
    expected = {"root": 6, "spine05": 3, "spine03": 3, "spine01": 1, "neck01": 3, "head": 0}
    for side in "LR":
        expected |= {f"clavicle.{side}": 2, f"upperarm01.{side}": 3, f"lowerarm01.{side}": 1, f"wrist.{side}": 2,
                     f"upperleg01.{side}": 3, f"lowerleg01.{side}": 1, f"foot.{side}": feet, f"toe1-1.{side}": 1}
    return expected


def test_the_papers_46_dof_spec_ships():
    from skintrack.model.load import resolve_spec_path

    spec = read_spec(resolve_spec_path("anny_46dof"))
    assert spec.n_dofs == 46 and len(spec.tracked_bones) == 22
    assert {b.bone: len(b.dofs) for b in spec.bones} == _papers_dofs_per_bone(feet=2)


def test_the_default_is_the_finer_trunk():
    assert default_spec_path().name == "anny_59dof.yaml"


def test_anny_48dof_is_the_papers_46_dof_with_a_turn_of_each_foot():
    """anny_48dof.yaml: every DoF of anny_46dof.yaml unchanged, and foot.L/R.rot about the shank last."""
    from skintrack.model.load import resolve_spec_path

    spec = read_spec(resolve_spec_path("anny_48dof"))
    assert spec.n_dofs == 48
    assert len(spec.tracked_bones) == 22
    per_bone = {b.bone: len(b.dofs) for b in spec.bones}
    assert per_bone == _papers_dofs_per_bone(feet=3)
    paper = read_spec(resolve_spec_path("anny_46dof"))
    for b in paper.bones:
        dofs = spec.bone_spec(b.bone).dofs
        for old, new in zip(b.dofs, dofs):
            assert (old.name, old.kind, old.lower, old.upper) == (new.name, new.kind, new.lower, new.upper)
            np.testing.assert_array_equal(old.axis_model, new.axis_model)
        assert [d.name for d in dofs[len(b.dofs):]] == (["rot"] if b.bone.startswith("foot.") else [])
    assert [m.patterns for m in spec.merges] == [m.patterns for m in paper.merges]
    knee = spec.bone_spec("lowerleg01.L").dofs[0]
    assert knee.name == "flex" and knee.kind == "rot"
    assert knee.lower == pytest.approx(np.deg2rad(-10)) and knee.upper == pytest.approx(np.deg2rad(140))
    root = spec.bone_spec("root").dofs
    assert [d.kind for d in root] == ["trans"] * 3 + ["rot"] * 3
    assert root[0].lower == -10 and root[0].upper == 10  # metres, not converted
    np.testing.assert_allclose(np.linalg.norm([d.axis_model for b in spec.bones for d in b.dofs], axis=1), 1.0)


def _write(tmp_path, data, name="spec.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return p


def _base():
    return {"format": 1, "tracked": {"root": [{"name": "rx", "kind": "rot", "axis": "x", "limits": [-90, 90]}]}}


def _error(path) -> str:
    with pytest.raises(InputError) as e:
        read_spec(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_limits_min_greater_than_max(tmp_path):
    data = _base()
    data["tracked"]["root"][0]["limits"] = [30, -30]
    assert "min 30 > max -30" in _error(_write(tmp_path, data))


@pytest.mark.parametrize(
    "mutate, expected",
    [
        (lambda d: d.update(format=2), "format: 1"),
        (lambda d: d["tracked"]["root"][0].update(kind="spin"), "kind must be"),
        (lambda d: d["tracked"]["root"][0].update(axis="w"), "axis"),
        (lambda d: d["tracked"]["root"][0].update(axis=[0, 0, 0]), "axis"),
        (lambda d: d["tracked"]["root"].append({"name": "ry", "kind": "rot", "axis": "-x", "limits": [0, 1]}), "linearly dependent"),
        (lambda d: d["tracked"]["root"].append(dict(d["tracked"]["root"][0])), "duplicate DoF"),
        (lambda d: d["tracked"]["root"][0].pop("limits"), "missing key"),
        (lambda d: d.update(merge=[{"bones": "toe*", "into": "foot"}]), "not tracked"),
        (lambda d: d.update(extra=1), "unknown top-level"),
    ],
)
def test_bad_specs(tmp_path, mutate, expected):
    data = _base()
    mutate(data)
    assert expected in _error(_write(tmp_path, data))


def test_invalid_yaml_and_not_a_file(tmp_path):
    assert "not valid YAML" in _error(_write(tmp_path, "tracked: [unclosed"))
    assert "not a file" in _error(tmp_path)


def test_spec_naming_missing_bone_lists_closest(tmp_path):
    data = _base()
    data["tracked"]["lowerleg1.L"] = []
    path = _write(tmp_path, data)
    with pytest.raises(InputError) as e:
        load_model(shared_path("models", "anny_neutral.glb"), path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg
    assert "'lowerleg1.L' is not in the rig" in msg and "lowerleg01.L" in msg


def test_the_finer_packaged_spec_tracks_the_whole_trunk_and_neck():
    """anny_59dof (the default): five spine bones and two neck bones with 3 DoF each; the limbs as in
    anny_48dof."""
    from skintrack.model.load import load_model, resolve_spec_path

    path = shared_path("models", "anny_neutral.glb")
    fine, default = load_model(path), load_model(path, "anny_48dof")
    assert (fine.n_dofs, fine.n_bones, default.n_dofs, default.n_bones) == (59, 25, 48, 22)
    trunk = ("spine05", "spine04", "spine03", "spine02", "spine01", "neck01", "neck02")
    assert set(trunk) <= set(fine.bone_names) and not {"spine04", "spine02", "neck02"} & set(default.bone_names)
    for bone in trunk:
        assert [d for d in fine.dof_names if d.startswith(bone + ".")] == [f"{bone}.flex", f"{bone}.lbend",
                                                                           f"{bone}.twist"]
    limbs = [d for d in default.dof_names if not d.startswith(("spine", "neck"))]
    assert [d for d in fine.dof_names if not d.startswith(("spine", "neck"))] == limbs
    rows = [fine.dof_names.index(d) for d in limbs], [default.dof_names.index(d) for d in limbs]
    np.testing.assert_array_equal(fine.lower[rows[0]], default.lower[rows[1]])
    np.testing.assert_array_equal(fine.upper[rows[0]], default.upper[rows[1]])
    assert resolve_spec_path("anny_59dof").name == "anny_59dof.yaml"
