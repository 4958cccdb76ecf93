import numpy as np

from skintrack.cli import main
from skintrack.take import write_init
from tests.conftest import shared_path
from tests.take.synthetic import make_take


def test_info(tmp_path, capsys):
    make_take(tmp_path, n_cameras=2, n_frames=5)
    write_init(tmp_path / "init.json", np.eye(4))
    assert main(["take", "info", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "cameras 2, fps 25, frames 5" in out
    assert "64x48" in out and "60.00" in out and "videos/02.mp4" in out
    assert "init: subject in rest pose" in out


def test_check_ok_and_problems(tmp_path, capsys):
    make_take(tmp_path, n_cameras=2, n_frames=[5, 4])
    assert main(["take", "check", str(tmp_path)]) == 2
    out = capsys.readouterr().out
    assert "different frame counts" in out
    assert main(["take", "check", "--truncate", str(tmp_path)]) == 0
    assert "decoded 4 of 4 frames; ok" in capsys.readouterr().out


def test_bad_input_is_one_line_exit_2(tmp_path, capsys):
    assert main(["take", "info", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("skintrack: error: ") and "take folder does not exist" in err
    make_take(tmp_path, n_cameras=2, n_frames=[5, 4])
    assert main(["take", "info", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--truncate" in err


def test_check_shared_take_info(capsys):
    folder = shared_path("takes", "cartwheel_49_08")
    assert main(["take", "info", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "cameras 4, fps 21, frames 109" in out and "753.00" in out


def test_a_closed_output_pipe_ends_quietly(tmp_path):
    """`skintrack take info TAKE | head -0`: the reader is gone before we write; no traceback."""
    import subprocess
    import sys

    make_take(tmp_path, n_cameras=2, n_frames=5)
    proc = subprocess.Popen([sys.executable, "-m", "skintrack.cli", "take", "info", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # before the command has imported anything, let alone printed
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
