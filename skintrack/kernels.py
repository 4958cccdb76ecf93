"""The tracker's numba kernels: their argument types, written once, and compiling them ahead.

numba compiles a kernel at its first call for each new combination of argument types (dtype,
dimensions, layout, read-only flag) and keeps the machine code in its cache (`cache=True`: under
$NUMBA_CACHE_DIR, else in `__pycache__` beside the module). So the first run after an install spent
about 10 s compiling, one kernel after another on one core, in the middle of its first frame.

`compile_ahead` looks up which of the kernels of a tracking run (`GROUPS`) the cache lacks and compiles
those in other processes (`python -m skintrack.kernels NAME ...`, one per group, as many as there are
cores), while the run opens its take and model and decimates the mesh; `CompileAhead.wait` then
loads them before the first kernel is called. With a warm cache the kernels are loaded from it in a
thread meanwhile.

The types must be the ones the run's calls produce, or the kernel is compiled again at its call:
inputs a kernel only reads from a rig go in read-only (`readonly`), whichever importer made the rig
and whether it is a subset, so that every model gives the same types. `tests/test_kernels.py` runs a
track and checks that every kernel it called has its types listed here.
"""

from __future__ import annotations

import importlib
import logging
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


def readonly(a: np.ndarray, dtype) -> np.ndarray:
    """`a` as a C-contiguous array of `dtype`, viewed read-only (the caller's array keeps its flags)."""
    view = np.ascontiguousarray(a, dtype=dtype).view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True)
class Kernel:
    """A numba kernel (`module`.`name`) and the argument types (codes, see `_numba_type`) a run calls it with."""

    module: str
    name: str
    args: tuple[str, ...]

    @property
    def qualified(self) -> str:
        return f"{self.module}.{self.name}"

    def dispatcher(self):
        return getattr(importlib.import_module(self.module), self.name)

    def signature(self) -> tuple:
        """The argument types as numba types (imports numba)."""
        return tuple(_numba_type(code) for code in self.args)


def _numba_type(code: str):
    """A numba type from a short code: "f8", "i8", "u1", "b1" scalars; "f8[2]" a C-contiguous writable 2-D array,
    "f8[3A]" any layout, "ro f8[2]" read-only."""
    from numba import types

    dtypes = {"f8": types.float64, "f4": types.float32, "i8": types.int64, "i4": types.int32, "u1": types.uint8,
              "b1": types.boolean}
    readonly_flag = code.startswith("ro ")
    code = code.removeprefix("ro ")
    if "[" not in code:
        return dtypes[code]
    dtype, dims = code[:-1].split("[")
    layout = "A" if dims.endswith("A") else "C"
    return types.Array(dtypes[dtype], int(dims.rstrip("A")), layout, readonly=readonly_flag)


def _k(module: str, name: str, args: str) -> Kernel:
    return Kernel(module, name, tuple(a.strip() for a in args.split(",")))


_SKIN = "ro i8[2], ro f8[2], ro f8[2], ro i8[1], i8[1], b1[1], f8[2], f8[2]"  # bones .. heads of a SkinState

#: The kernels a tracking run calls, in groups that share jitted helpers (a group compiles in one
#: process; each of the two is about half of the compile time).
GROUPS: tuple[tuple[Kernel, ...], ...] = (
    (
        _k("skintrack.track.surface_projection", "_surface_residuals",
           f"f8[3A], {_SKIN}, i8[2], f8[2], i8[1], f8[2], f8[1], f8[2], b1, f8[3], f8[2], f8[2], b1, f8[2], f8[3]"),
        _k("skintrack.track.surface_projection", "_vertex_pixels",
           f"f8[3A], {_SKIN}, i8[1], i8[1], f8[3], f8[2], f8[2], b1, f8[2], f8[3]"),
        _k("skintrack.track.surface_projection", "_combined_rows", "f8[3], i8[1], f8[2], f8[2]"),
        _k("skintrack.model.skinning", "_row_jacobian", f"f8[3], {_SKIN}, i8[2], f8[2], f8[3], f8[3]"),
        _k("skintrack.model.kinematics", "_compose", "f8[4], ro f8[3], ro i8[1], f8[4]"),
        _k("skintrack.model.skinning", "_skin_frames", "f8[4], ro i8[2], ro f8[2], ro f8[2], f8[3]"),
    ),
    (
        _k("skintrack.track.matching", "_camera_matches_kernel",
           "f8[2], f8[2], i8[1], i4[2], f8, f8, f8[2], f8[2], i8[1], f8, f8, f8, i8[1], f8[2], f8[2], i8, i8[1], "
           "f8[2], f8[2], i8"),
        _k("skintrack.render.raster", "_raster_kernel", "f8[2], ro i8[2], f8, b1, f4[2], i4[2], f4[3], b1"),
        _k("skintrack.render.raster", "_extent_kernel", "f8[2], f8"),
        _k("skintrack.render.visibility", "_visible_kernel", "f8[2], f4[2], f8, f8, b1[1]"),
        _k("skintrack.render.visibility", "_silhouette_edge_vertices", "f8[2], i8[2], i8[1], i8[2], i8[1], b1[1], f8"),
        _k("skintrack.render.visibility", "_outline_kernel", "f8[2], i8[1], i4[2], f8, f8, b1[1], f8[2]"),
        _k("skintrack.cues.hls", "_hls_kernel", "ro u1[3], u1[3]"),
        _k("skintrack.cues.hls", "_hue_table_kernel", "f8, f8, b1[3]"),
        _k("skintrack.cues.hls", "_key_table_kernel", "b1[1], i8[1], b1[3], u1[1]"),
        _k("skintrack.cues.hls", "_key_lookup_kernel", "ro u1[3], u1[1], u1[2]"),
    ),
)

KERNELS: dict[str, Kernel] = {k.qualified: k for group in GROUPS for k in group}


def is_cached(kernel: Kernel) -> bool | None:
    """Whether numba's cache holds `kernel` at its listed types for this machine; None where that cannot
    be told (numba's cache internals, read here, changed): the caller then leaves compiling to the call."""
    try:
        dispatcher = kernel.dispatcher()
        cache = dispatcher._cache
        key = cache._index_key(kernel.signature(), dispatcher.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception as e:  # noqa: BLE001 -- private numba API: any change means "cannot tell"
        log.debug("cannot tell whether %s is cached (%s: %s)", kernel.qualified, type(e).__name__, e)
        return None


@dataclass
class CompileAhead:
    """Kernels being compiled in other processes (each with the file of its stderr); `wait` before the
    first kernel call."""

    kernels: tuple[Kernel, ...]
    processes: list
    started: float
    loader: threading.Thread | None = None

    def wait(self) -> None:
        """Wait for the compiling processes, then load their kernels into this process (from numba's
        cache; a kernel a process failed to cache is compiled here, as its first call would have)."""
        if self.loader is not None:
            self.loader.join()
            self.loader = None
        if not self.kernels:
            return
        failed = 0
        for p, err in self.processes:
            p.wait()
            err.seek(0)
            last = err.read().decode(errors="replace").strip().splitlines()[-1:]
            err.close()
            if p.returncode != 0:
                failed += 1
                log.warning("compiling numba kernels ahead failed (exit %d): %s", p.returncode, " ".join(last))
        waited = time.perf_counter()
        _load(self.kernels)
        log.info("compiled %d numba kernels ahead in %d processes: %.1f s (once after an install; numba caches "
                 "them)%s", len(self.kernels), len(self.processes), time.perf_counter() - self.started,
                 f", {failed} process(es) failed" if failed else "")
        log.debug("loading them took %.2f s", time.perf_counter() - waited)
        self.kernels = ()


def compile_ahead(groups: tuple[tuple[Kernel, ...], ...] = GROUPS, processes: int | None = None) -> CompileAhead:
    """Start compiling the kernels of `groups` that numba's cache lacks, in up to `processes` processes
    (default: the usable cores, at most one per group). Returns at once; call `wait()` before the
    kernels are used. Nothing is started when every kernel is cached (or where that cannot be told)."""
    cached = {k.qualified: is_cached(k) for group in groups for k in group}
    missing = [[k for k in group if cached[k.qualified] is False] for group in groups]
    missing = [g for g in missing if g]
    started = time.perf_counter()
    if not missing:
        # All cached: loaded in a thread while the take opens (numba's first load also sets up its
        # target, about 0.3 s that the first kernel call would otherwise spend).
        ready = [k for group in groups for k in group if cached[k.qualified]]
        loader = threading.Thread(target=_load, args=(ready,), name="load-kernels", daemon=True)
        loader.start()
        return CompileAhead((), [], started, loader)
    n = max(1, min(len(missing), processes or _usable_cores()))
    batches: list[list[Kernel]] = [[] for _ in range(n)]
    for i, group in enumerate(missing):
        batches[i % n].extend(group)
    log.info("first run after an install: compiling %d numba kernels in %d background processes while the take "
             "opens", sum(len(b) for b in batches), n)
    env = dict(os.environ)  # this skintrack, also where it is imported from a source tree, not installed
    package_root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH", "")) if p)
    procs, ahead = [], []
    for batch in batches:
        err = tempfile.TemporaryFile()  # noqa: SIM115 -- closed by wait(); a file, not a pipe, never blocks
        try:
            procs.append((subprocess.Popen([sys.executable, "-m", "skintrack.kernels",
                                            *(k.qualified for k in batch)],
                                           stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, env=env),
                          err))
            ahead.extend(batch)
        except OSError as e:  # no interpreter to start (an embedded one): the kernels compile at their calls
            err.close()
            log.info("numba kernels not compiled ahead (%s): they compile at their first call", e)
    return CompileAhead(tuple(ahead), procs, started)


def _load(kernels) -> None:
    """Load `kernels` from numba's cache into this process (compiled here where one is not there after all)."""
    for k in kernels:
        try:
            k.dispatcher().compile(k.signature())
        except Exception as e:  # noqa: BLE001 -- a kernel not loaded here is compiled at its first call
            log.debug("%s not loaded ahead (%s: %s)", k.qualified, type(e).__name__, e)


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def main(argv: list[str]) -> int:
    """Compile the named kernels (`Kernel.qualified`) at their listed types into numba's cache."""
    for name in argv:
        kernel = KERNELS[name]
        kernel.dispatcher().compile(kernel.signature())
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
