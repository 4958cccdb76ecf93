"""Output paths checked before the work, stale temporaries of killed writers removed, streamed arrays."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.io_utils import (prepare_output_dir, prepare_output_file, remove_stale_temps, save_npz_streamed,
                                temp_prefix, write_text_atomic)


def test_an_output_folder_that_is_a_file_or_cannot_be_made_is_refused(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="exists and is not a folder"):
        prepare_output_dir(tmp_path / "file")
    with pytest.raises(InputError, match="cannot be created or written in"):
        prepare_output_dir("/proc/skintrack-test")
    with pytest.raises(InputError, match="is a folder"):
        prepare_output_file(tmp_path)
    assert prepare_output_dir(tmp_path / "a" / "b").is_dir()


def test_an_unwritable_output_folder_is_refused(tmp_path, monkeypatch):
    """As root the permission bits do not stop a write, so the refusal is simulated where they would."""
    import tempfile

    target = tmp_path / "ro"
    target.mkdir()
    os.chmod(target, 0o555)
    if os.geteuid() == 0:
        def refuse(*args, **kwargs):
            raise PermissionError(13, "Permission denied")
        monkeypatch.setattr(tempfile, "mkstemp", refuse)
    try:
        with pytest.raises(InputError, match=r"cannot be created or written in \(Permission denied\)"):
            prepare_output_dir(target)
    finally:
        os.chmod(target, 0o755)


def test_the_cli_says_so_in_one_line_with_exit_code_2(tmp_path):
    (tmp_path / "file").write_text("x")
    run = subprocess.run([sys.executable, "-m", "skintrack.cli", "track", str(tmp_path), "--model", "builtin",
                          "-o", str(tmp_path / "file")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "not a folder" in run.stderr, run.stderr


def test_temporaries_of_a_killed_writer_are_removed_by_the_next_writer(tmp_path):
    target = tmp_path / "motion.bvh"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".motion.bvh.tmp{dead.pid}.abc.bvh"
    stale.write_text("half")
    stale_dir = tmp_path / f".motion.bvh.tmp{dead.pid}.xyz"
    stale_dir.mkdir()
    live = tmp_path / f".motion.bvh.tmp{os.getppid()}.def.bvh"  # a running process's: left alone
    live.write_text("in progress")
    other = tmp_path / f".joints.csv.tmp{dead.pid}.ghi.csv"  # another target's: left for its writer
    other.write_text("x")
    write_text_atomic(target, "done")
    assert target.read_text() == "done"
    assert not stale.exists() and not stale_dir.exists() and live.exists() and other.exists()
    assert remove_stale_temps(tmp_path / "joints.csv") == [other]
    assert temp_prefix(target) == f".motion.bvh.tmp{os.getpid()}."


def test_a_killed_atomic_write_leaves_only_a_temporary_that_the_next_run_removes(tmp_path):
    code = ("import os, signal, sys; from skintrack.io_utils import atomic_path\n"
            "with atomic_path(sys.argv[1]) as tmp:\n    tmp.write_text('partial')\n    os.kill(os.getpid(), signal.SIGKILL)\n")
    target = tmp_path / "report.html"
    run = subprocess.run([sys.executable, "-c", code, str(target)], timeout=60)
    assert run.returncode == -9 and not target.exists()
    assert len(list(tmp_path.glob(".report.html.tmp*"))) == 1
    write_text_atomic(target, "whole")
    assert target.read_text() == "whole" and not list(tmp_path.glob(".report.html.tmp*"))


def test_an_array_written_in_chunks_equals_the_whole(tmp_path):
    rng = np.random.default_rng(0)
    big = rng.normal(size=(10, 7, 3)).astype(np.float32)
    chunks = (big[s:s + 3] for s in range(0, 10, 3))
    save_npz_streamed(tmp_path / "m.npz", {"a": np.arange(5), "b": np.array(["x", "y"])},
                      {"v": (big.shape, np.float32, chunks)})
    with np.load(tmp_path / "m.npz") as z:
        assert sorted(z.files) == ["a", "b", "v"]
        assert np.array_equal(z["v"], big) and z["v"].dtype == np.float32 and list(z["b"]) == ["x", "y"]
        assert np.array_equal(z["a"], np.arange(5))
    with pytest.raises(ValueError, match="rows written"):
        save_npz_streamed(tmp_path / "m.npz", {"a": np.arange(3)}, {"w": ((11, 7, 3), np.float32, iter([big]))})
    with np.load(tmp_path / "m.npz") as z:  # the failed write left the archive as it was
        assert sorted(z.files) == ["a", "b", "v"] and len(z["a"]) == 5
    with pytest.raises(ValueError):  # no pickles
        save_npz_streamed(tmp_path / "p.npz", {"o": np.array([object()], dtype=object)}, {})
    assert not (tmp_path / "p.npz").exists()


def test_written_files_and_videos_get_a_new_files_permissions(tmp_path):
    from skintrack.take import VideoWriter

    umask = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
        with VideoWriter(tmp_path / "v.mp4", 25.0, preset="ultrafast") as w:
            w.write(np.zeros((16, 16, 3), np.uint8))
        with VideoWriter(tmp_path / "frames", 25.0, codec="png") as w:
            w.write(np.zeros((16, 16, 3), np.uint8))
    finally:
        os.umask(umask)
    assert oct((tmp_path / "a.txt").stat().st_mode & 0o777) == oct(0o644)
    assert oct((tmp_path / "v.mp4").stat().st_mode & 0o777) == oct(0o644)  # was 0600 (mkstemp's)
    assert oct((tmp_path / "frames").stat().st_mode & 0o777) == oct(0o755)
