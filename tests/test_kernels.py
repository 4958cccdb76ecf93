"""The numba kernels compiled ahead (`skintrack.kernels`): the listed types are the ones a run calls."""

from __future__ import annotations

import inspect
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from skintrack import kernels


def test_readonly_is_a_view_and_leaves_the_callers_array_writable():
    a = np.arange(6, dtype=np.int32).reshape(2, 3)
    v = kernels.readonly(a, np.int64)
    assert v.dtype == np.int64 and v.flags.c_contiguous and not v.flags.writeable
    assert a.flags.writeable
    b = np.zeros((3, 2))
    w = kernels.readonly(b, np.float64)
    assert np.shares_memory(w, b) and b.flags.writeable and not w.flags.writeable


def test_every_listed_kernel_exists_with_as_many_types_as_parameters():
    assert len(kernels.KERNELS) == sum(len(g) for g in kernels.GROUPS)
    for k in kernels.KERNELS.values():
        d = k.dispatcher()
        assert hasattr(d, "compile"), k.qualified
        assert len(k.signature()) == len(inspect.signature(d.py_func).parameters), k.qualified


#: In a fresh interpreter with an empty numba cache: compile ahead, then track, recording every
#: compilation of a skintrack function called from Python (not those inlined into another kernel).
_SCRIPT = r"""
import json, sys
from numba.core import event
from skintrack import kernels

depth, compiled = [0], []
class Listener(event.Listener):
    def on_start(self, ev):
        if depth[0] == 0:
            f = ev.data["dispatcher"].py_func
            compiled.append(f"{f.__module__}.{f.__qualname__}")
        depth[0] += 1
    def on_end(self, ev):
        depth[0] -= 1
event.register("numba:compile", Listener())

missing = [k.qualified for k in kernels.KERNELS.values() if kernels.is_cached(k) is False]
ahead = kernels.compile_ahead()
n_processes = len(ahead.processes)
ahead.wait()
cached_after = [k.qualified for k in kernels.KERNELS.values() if kernels.is_cached(k)]
before_track = list(compiled)
del compiled[:]
from skintrack.track.run import run_track
from skintrack.track.tracker import TrackConfig
run_track(sys.argv[1], "builtin", sys.argv[2] + "/plain", stop=3, progress=False, exports=())
run_track(sys.argv[1], "builtin", sys.argv[2] + "/fitted", stop=2, config=TrackConfig(fit_shape="on"),
          progress=False, exports=())
print(json.dumps({"missing": missing, "processes": n_processes, "cached_after": cached_after,
                  "before_track": before_track, "during_track": sorted(set(compiled))}))
"""


@pytest.mark.slow
def test_a_run_after_compiling_ahead_compiles_no_kernel(tmp_path):
    from skintrack.model.load import load_model
    from skintrack.synth.procedural import stepping_motion
    from skintrack.synth.take_writer import SynthConfig, render_take

    model = load_model("builtin")
    theta = stepping_motion(model, seconds=0.3, fps=21.0, rest_frames=2, blend_frames=2)
    cfg = SynthConfig(model="builtin", motion="procedural", output=str(tmp_path / "take"), image_scale=0.25,
                      codec="png", rest_frames=2, blend_frames=2, texture_size=256)
    render_take(model, theta, cfg, progress=False)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba_cache"))
    env.pop("NUMBA_DISABLE_JIT", None)
    root = str(Path(kernels.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    done = subprocess.run([sys.executable, "-c", _SCRIPT, str(tmp_path / "take"), str(tmp_path / "out")],
                          env=env, capture_output=True, text=True, timeout=280, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert sorted(report["missing"]) == sorted(kernels.KERNELS), "an empty cache lacks every kernel"
    assert report["processes"] == min(len(kernels.GROUPS), kernels._usable_cores())
    assert sorted(report["cached_after"]) == sorted(kernels.KERNELS)
    assert report["before_track"] == [], "compiled ahead in other processes, loaded from the cache here"
    listed = set(kernels.KERNELS)
    # The built-in subject's mesh is built by its own kernel as the model loads (a user's glTF has none).
    compiled = [name for name in report["during_track"]
                if name.startswith("skintrack.") and not name.startswith("skintrack.model._builtin_shape.")]
    # A kernel compiled at its call is one whose listed types differ from the call's (or one not listed).
    assert [n for n in compiled if n in listed] == [], "types in skintrack/kernels.py differ from the calls"
    assert [n for n in compiled if n not in listed] == [], "a kernel the run calls is not in skintrack/kernels.py"


def test_without_an_interpreter_to_start_the_kernels_are_left_to_their_calls(monkeypatch):
    import subprocess as sp

    def no_interpreter(*args, **kwargs):
        raise FileNotFoundError("no such interpreter")

    monkeypatch.setattr(kernels, "is_cached", lambda kernel: False)
    monkeypatch.setattr(sp, "Popen", no_interpreter)
    ahead = kernels.compile_ahead()
    assert ahead.processes == [] and ahead.kernels == ()
    ahead.wait()  # nothing to wait for, nothing raised
