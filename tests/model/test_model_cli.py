import yaml

from skintrack.cli import main
from tests.conftest import shared_path


def test_model_info(capsys):
    path = shared_path("models", "anny_neutral.glb")
    assert main(["model", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "degrees of freedom: 59" in out and "tracked bones: 25" in out and "foot.L.rot" in out
    assert "subject height: 1.626 m" in out
    assert "14898 vertices, 27420 triangles" in out
    assert "lowerleg01.L.flex" in out and "root.tx" in out
    assert "toe1-1.L <- toe1-2.L, toe2-1.L" in out and "wrist.R <- finger1-1.R" in out


def _expect_error(capsys, argv, *fragments):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("skintrack: error: ") and "\n" not in err
    for f in fragments:
        assert f in err
    return err


def test_model_info_bad_input(tmp_path, capsys):
    _expect_error(capsys, ["model", "info", str(tmp_path)], str(tmp_path), "not a file")
    _expect_error(capsys, ["model", "info", str(tmp_path / "nope.glb")], "does not exist")
    txt = tmp_path / "model.obj"
    txt.write_text("v 0 0 0\n")
    _expect_error(capsys, ["model", "info", str(txt)], "expected a .glb or .gltf")


def test_model_info_bad_spec(tmp_path, capsys):
    model = shared_path("models", "anny_neutral.glb")
    spec = tmp_path / "rig.yaml"
    spec.write_text(yaml.safe_dump({"format": 1, "tracked": {"root": [], "wirst.L": []}}))
    _expect_error(capsys, ["model", "info", str(model), "--rig", str(spec)], str(spec), "'wirst.L'", "wrist.L")
    spec.write_text(yaml.safe_dump({"format": 1, "tracked": {"root": [
        {"name": "rx", "kind": "rot", "axis": "x", "limits": [10, -10]}]}}))
    _expect_error(capsys, ["model", "info", str(model), "--rig", str(spec)], str(spec), "min 10 > max -10")


def test_model_info_builtin_missing(monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "skintrack.model.builtin", None)  # makes the import fail
    _expect_error(capsys, ["model", "info", "builtin"], "built-in subject is not available")


def test_load_model_builtin_branch(monkeypatch, tmp_path, rng):
    """load_model('builtin') builds skintrack.model.builtin's rig with the given (or packaged) spec."""
    import sys
    import types

    from skintrack.model.load import load_model
    from tests.model import synthetic

    fake = types.ModuleType("skintrack.model.builtin")
    fake.build_builtin_rig = lambda: synthetic.random_rig(rng)
    monkeypatch.setitem(sys.modules, "skintrack.model.builtin", fake)
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump(synthetic.SPEC))
    model = load_model("builtin", spec)
    assert model.rig.source == "synthetic" and model.n_dofs == synthetic.spec().n_dofs
