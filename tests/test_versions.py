"""The versions line names what is really installed."""

import platform

import numpy as np

from skintrack.versions import installed_versions, versions_line


def test_versions_line_names_the_installed_builds():
    line = versions_line()
    assert line.startswith(f"Python {platform.python_version()}; ")
    assert f"numpy {np.__version__}" in line
    assert "not-a-distribution" not in installed_versions(("numpy", "not-a-distribution"))


def test_version_option_prints_the_line_and_only_then_reads_the_metadata(monkeypatch, capsys):
    import pytest

    from skintrack import cli, versions

    monkeypatch.setattr(versions, "versions_line", lambda: (_ for _ in ()).throw(AssertionError("read")))
    cli.build_parser()  # other commands do not pay for the metadata
    monkeypatch.setattr(versions, "versions_line", lambda: "Python 3; numpy 9")
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out == f"skintrack {cli.__version__} (Python 3; numpy 9)\n"
