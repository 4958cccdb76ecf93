"""Mutation fuzzing of skintrack's file readers, each case in a worker process with memory and time limits.

Every parser (a `Target`) reads a seed folder in which one file was replaced by a mutation of a real one:
byte flips, cuts, repeats, numbers swapped for huge, negative, inf or NaN values, deep nesting and, for
YAML, alias bombs; a glb keeps its container valid while its JSON chunk is mutated. A case ends as

- ``ok``: the file was read; ``error``: skintrack refused it with an `InputError` (what the command
  line prints as one line, exit code 2), whose message is at most `MAX_MESSAGE` characters;
- ``traceback``: any other exception, or a refusal whose message is too long;
- ``hang``: no answer within the time limit; ``crash``: the worker died (a signal, an abort).

The worker is one long-lived process (`python benchmarks/fuzz.py --worker`) with an address-space limit,
restarted after a hang or crash. Each distinct failure (kind, exception, the innermost skintrack frame)
is saved once with the file that caused it under ``OUT/PARSER/<id>/`` (the case folder, ``case.txt``
with the traceback); ``python benchmarks/fuzz.py --replay OUT/PARSER/<id>`` runs it again in-process.

Seeds are written by skintrack's own writers (a glb and a BVH of the built-in model, EasyMocap, TOML and JSON
calibrations of its ring rig, init.json, take.json, an H.264 video, a Qualisys file), and the real files of
``../shared/data`` are used beside them where present (the Anny models, a BVH clip, the real take's
Qualisys calibration).

Run: python benchmarks/fuzz.py PARSER N [--seed S] [--out DIR] [--timeout S] [--memory-mb M]
     (PARSER: one of TARGETS, or "all")
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import re
import resource
import select
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

SHARED = REPO.parent / "shared" / "data"
#: Longest refusal message that counts as one short line (the bad value quoted as an excerpt at most).
MAX_MESSAGE = 1200


# ----------------------------------------------------------------------------------------------- seeds


def _cameras(n: int = 2):
    """n cameras of skintrack's ring rig at 64 x 48 pixels (tiny videos are quick to decode)."""
    from skintrack.synth.rigs import PAPER_SIZE, ring_rig

    return ring_rig(n, scale=64 / PAPER_SIZE[0])


def _videos(folder: Path, names, frames: int = 4) -> None:
    import numpy as np

    from skintrack.take import VideoWriter

    (folder / "videos").mkdir(parents=True, exist_ok=True)
    for c, name in enumerate(names):
        with VideoWriter(folder / "videos" / f"{name}.mp4", 25.0, preset="ultrafast", keyframe_interval=3) as w:
            for f in range(frames):
                w.write(np.full((48, 64, 3), 20 + 30 * f + 5 * c, np.uint8))


def _qca_text(cams) -> str:
    """A Qualisys .qca.txt for `cams` as QTM writes it: sensor units of 1/64 px, centres in mm, the
    rotation M = diag(1, -1, -1) R (`skintrack.camera.formats.qualisys`)."""
    import numpy as np

    rows = []
    for c in cams:
        M = np.diag([1.0, -1.0, -1.0]) @ c.R
        x, y, z = (float(v) for v in c.center_world * 1000.0)
        rot = " ".join(f'r{i + 1}{j + 1}="{float(M[i, j])!r}"' for i in range(3) for j in range(3))
        k = (c.K * 64).tolist()
        rows.append(
            f'<camera active="1" avg-residual="0.4" model="none" serial="{c.name}">\n'
            f'<fov_video bottom="{c.height - 1}" left="0" right="{c.width - 1}" top="0"/>\n'
            f'<transform {rot} x="{x!r}" y="{y!r}" z="{z!r}"/>\n'
            f'<intrinsic centerPointU="{k[0][2]!r}" centerPointV="{k[1][2]!r}" focalLengthU="{k[0][0]!r}" '
            f'focalLengthV="{k[1][1]!r}" radialDistortion1="-0.05" radialDistortion2="0.01" radialDistortion3="0" '
            f'tangentalDistortion1="0.0006" tangentalDistortion2="0.0007" skew="0"/>\n</camera>\n')
    return ("<?xml version='1.0' encoding='ASCII'?>\n<calibration type=\"regular\">\n<cameras>\n"
            + "".join(rows) + "</cameras>\n</calibration>\n")


def _builtin_motion(path: Path):
    """The built-in model and a two-frame motion of it (a `Motion` named `path`), for the writers."""
    import numpy as np

    from skintrack.export.motion import Motion
    from skintrack.model.load import load_model

    model = load_model("builtin")
    theta = np.zeros((2, model.n_dofs))
    theta[1] = np.clip(0.2, model.lower, model.upper)  # a second pose, every DoF moved within its limits
    motion = Motion(tuple(model.bone_names), model.joints(theta), theta, tuple(model.dof_names), 25.0,
                    np.full((2, 1), np.nan), np.eye(4), "builtin", "", "", None, ("cam0",), path)
    return model, motion


def write_seeds(root: Path) -> dict[str, list[tuple[Path, str]]]:
    """Seed folders for every target: {target: [(folder, file in it to mutate), ...]}."""
    from skintrack.camera.formats.easymocap import write_easymocap_calibration
    from skintrack.camera.formats.skintrack_json import write_json_calibration
    from skintrack.camera.formats.toml_calibration import write_toml_calibration
    from skintrack.export.bvh import write_bvh
    from skintrack.export.gltf import write_glb
    from skintrack.take.init import write_init

    import numpy as np

    cams = _cameras(2)
    names = [c.name for c in cams]
    seeds: dict[str, list[tuple[Path, str]]] = {}

    def folder(name: str) -> Path:
        p = root / name
        p.mkdir(parents=True, exist_ok=True)
        return p

    glb = folder("glb")
    model, motion = _builtin_motion(glb / "motion.npz")
    write_glb(glb / "model.glb", model, motion)  # the built-in model's mesh, skin and skeleton
    seeds["glb"] = [(glb, "model.glb")]
    for name in ("anny_neutral.glb", "anny_female_short.glb"):
        if (SHARED / "models" / name).exists():
            f = folder(f"glb_{name[:-4]}")
            shutil.copy(SHARED / "models" / name, f / "model.glb")
            seeds["glb"].append((f, "model.glb"))

    spec = folder("spec")
    shutil.copy(REPO / "skintrack" / "data" / "builtin_46dof.yaml", spec / "spec.yaml")
    seeds["spec"] = [(spec, "spec.yaml")]

    bvh = folder("bvh")
    write_bvh(bvh / "motion.bvh", model, motion)
    seeds["bvh"] = [(bvh, "motion.bvh")]
    clip = SHARED / "motions" / "cmu_09_11_run.bvh"
    if clip.exists():
        f = folder("bvh_cmu")
        lines = clip.read_text().splitlines()
        end = next(i for i, line in enumerate(lines) if line.startswith("Frame Time")) + 1
        head = [re.sub(r"^Frames:.*", "Frames: 20", line) for line in lines[:end]]
        (f / "motion.bvh").write_text("\n".join(head + lines[end:end + 20]) + "\n")
        seeds["bvh"].append((f, "motion.bvh"))

    easy = folder("easymocap")
    write_easymocap_calibration(easy, cams)
    seeds["intri"] = [(easy, "intri.yml")]
    seeds["extri"] = [(easy, "extri.yml")]

    toml = folder("toml")
    write_toml_calibration(toml / "calibration.toml", cams)  # with its [metadata] table
    seeds["toml"] = [(toml, "calibration.toml")]

    js = folder("json")
    write_json_calibration(js / "calibration.json", cams)
    seeds["json"] = [(js, "calibration.json")]

    init = folder("init")
    M = np.eye(4)
    M[:3, 3] = [0.1, -0.2, 0.0]
    write_init(init / "init.json", M)
    seeds["init"] = [(init, "init.json")]

    take = folder("take")
    write_json_calibration(take / "calibration.json", cams)
    _videos(take, names)
    (take / "take.json").write_text(json.dumps({
        "format": "skintrack-take", "version": 1, "calibration": "calibration.json", "fps": 25,
        "cameras": {n: {"video": f"videos/{n}.mp4", "frame_offset": i} for i, n in enumerate(names)}}, indent=1))
    seeds["take"] = [(take, "take.json")]

    mp4 = folder("mp4")
    write_easymocap_calibration(mp4, cams)
    _videos(mp4, names, frames=6)
    seeds["mp4"] = [(mp4, f"videos/{names[0]}.mp4")]

    qca = folder("qualisys")
    (qca / "Calib.qca.txt").write_text(_qca_text(cams))
    seeds["qualisys"] = [(qca, "Calib.qca.txt")]
    real = SHARED / "real" / "pose2sim_single" / "calibration" / "Calib.qca.txt"
    if real.exists():
        f = folder("qualisys_real")
        shutil.copy(real, f / "Calib.qca.txt")
        seeds["qualisys"].append((f, "Calib.qca.txt"))

    p2s = folder("pose2sim")
    (p2s / "calibration").mkdir(exist_ok=True)
    write_toml_calibration(p2s / "calibration" / "Calib_board.toml", cams)
    _videos(p2s, names)
    (p2s / "Config.toml").write_text('[project]\nframe_rate = 25\n')
    seeds["pose2sim"] = [(p2s, "calibration/Calib_board.toml")]
    p2s_q = folder("pose2sim_qca")
    (p2s_q / "calibration").mkdir(exist_ok=True)
    (p2s_q / "calibration" / "Calib.qca.txt").write_text(_qca_text(cams))
    _videos(p2s_q, names)
    seeds["pose2sim"].append((p2s_q, "calibration/Calib.qca.txt"))

    manifest = folder("manifest")
    (manifest / "takes" / "walk").mkdir(parents=True, exist_ok=True)
    (manifest / "batch.csv").write_text(
        "take,model,name,gt,init,cameras,start,stop,fit_shape,no_flow,robust\n"
        'takes/walk,builtin,walk,,auto,"cam0,cam1",0,20,off,yes,cauchy\n'
        "takes/walk,builtin,walk_again,,,,,,,no,\n")
    seeds["manifest"] = [(manifest, "batch.csv")]
    return seeds


# ---------------------------------------------------------------------------------------------- targets


def _read_glb(folder: Path) -> None:
    """The glTF reader, then the reduction to the tracked skeleton (which refuses the built-in model's
    export, a rig already reduced: that seed exercises the reader)."""
    from skintrack.model.gltf import read_gltf
    from skintrack.model.load import load_model

    read_gltf(folder / "model.glb")
    load_model(folder / "model.glb")


def _read_spec(folder: Path) -> None:
    from skintrack.model.load import load_model

    load_model("builtin", folder / "spec.yaml")


def _read_bvh(folder: Path) -> None:
    from skintrack.synth.bvh import joint_positions, read_bvh

    joint_positions(read_bvh(folder / "motion.bvh"))


def _read_take(folder: Path) -> None:
    """Open the folder as a take (layout, calibration, videos) and decode every frame."""
    from skintrack.take.take import open_take

    take = open_take(folder, truncate=True)
    for _ in take.frames(0, take.n_frames, masks=False):
        pass


def _read_calibration(file: str) -> Callable[[Path], None]:
    def read(folder: Path) -> None:
        from skintrack.camera.calibration import read_calibration

        read_calibration(folder / file)
    return read


def _read_easymocap(folder: Path) -> None:
    from skintrack.camera.formats.easymocap import read_easymocap_calibration

    read_easymocap_calibration(folder / "intri.yml", folder / "extri.yml")


def _read_init(folder: Path) -> None:
    from skintrack.take.init import read_init

    read_init(folder / "init.json")


def _read_manifest(folder: Path) -> None:
    """A `skintrack batch` manifest, every row through `skintrack track`'s own parser."""
    from skintrack.batch.manifest import read_manifest

    read_manifest(folder / "batch.csv")


def _selftest(folder: Path) -> None:
    """Not a parser: does what folder/action.txt says (ok, raise, hang, abort), to test the harness."""
    action = (folder / "action.txt").read_text().strip()
    if action == "raise":
        raise KeyError("raised on purpose")
    if action == "hang":
        time.sleep(3600)
    if action == "abort":
        os.abort()


@dataclass(frozen=True)
class Target:
    """A parser under test: `read(folder)` reads the case folder as a command would."""

    name: str
    read: Callable[[Path], None]
    text: bool  # the mutated file is text (text mutations apply)
    yaml: bool = False


TARGETS = {t.name: t for t in (
    Target("glb", _read_glb, text=False),
    Target("spec", _read_spec, text=True, yaml=True),
    Target("bvh", _read_bvh, text=True),
    Target("intri", _read_easymocap, text=True, yaml=True),
    Target("extri", _read_easymocap, text=True, yaml=True),
    Target("toml", _read_calibration("calibration.toml"), text=True),
    Target("json", _read_calibration("calibration.json"), text=True),
    Target("init", _read_init, text=True),
    Target("take", _read_take, text=True),
    Target("mp4", _read_take, text=False),
    Target("qualisys", _read_calibration("Calib.qca.txt"), text=True),
    Target("pose2sim", _read_take, text=True),
    Target("manifest", _read_manifest, text=True),
)}
#: The harness's own check (`_selftest`), run by the tests, not part of "all".
SELFTEST = Target("selftest", _selftest, text=True)


# -------------------------------------------------------------------------------------------- mutations

_NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
_HOSTILE_NUMBERS = [b"1e308", b"-1e308", b"1e999", b"inf", b"-inf", b"nan", b"NaN", b"0", b"-1", b"-0", b"1.5",
                    b"99999999999999999999999999", b"4294967296", b"2147483648", b"-2147483649", b"1e-320",
                    b"65536", b"100000", b"3", b""]
_TOKENS = [b"\x00", b"\xff", b"\xc3\x28", b"{", b"}", b"[", b"]", b'"', b"'", b":", b",", b"\n", b"-", b"!!",
           b"&a", b"*a", b"<", b">", b"/>", b"=", b"#", b"null", b"true", b"~", b"..", b"/", b"%YAML:1.0\n"]


def _nesting(rng: random.Random, yaml: bool) -> bytes:
    depth = rng.choice([50, 1000, 20000, 200000])
    kind = rng.randrange(3)
    if kind == 0:
        return b"[" * depth + b"]" * (depth if rng.random() < 0.5 else 0)
    if kind == 1:
        return b'{"a":' * depth + b"1" + b"}" * depth
    return (b"- " * depth + b"x\n") if yaml else (b"a = [" + b"[" * depth + b"]" * depth + b"]\n")


def _alias_bomb(rng: random.Random) -> bytes:
    levels = rng.randrange(3, 10)
    lines = [b'a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels):
        lines.append(b"a%d: &a%d [" % (i, i) + b",".join([b"*a%d" % (i - 1)] * 9) + b"]")
    return b"\n".join(lines) + b"\n"


def mutate(data: bytes, rng: random.Random, text: bool, yaml: bool) -> bytes:
    """One to four random mutations of `data`."""
    out = bytearray(data)
    for _ in range(1 if rng.random() < 0.6 else rng.randint(2, 4)):
        ops = ["flip", "token", "cut", "repeat"] + (["truncate"] if rng.random() < 0.3 else [])
        if text:
            ops += ["number"] * 6 + ["nest", "swap_lines", "long", "drop_line", "repeat_line"]
            if yaml:
                ops += ["alias_in_value", "alias"]
        op = rng.choice(ops)
        n = len(out)
        if op == "flip" and n:
            for _ in range(rng.randint(1, 8)):
                out[rng.randrange(n)] ^= 1 << rng.randrange(8)
        elif op == "token":
            pos = rng.randrange(n + 1)
            out[pos:pos + rng.randint(0, 2)] = rng.choice(_TOKENS)
        elif op == "cut" and n:
            a = rng.randrange(n)
            del out[a:a + rng.randint(1, max(1, n // rng.choice([2, 10, 100])))]
        elif op == "repeat" and n:
            a = rng.randrange(n)
            chunk = bytes(out[a:a + rng.randint(1, max(1, n // 10))])
            pos = rng.randrange(n + 1)
            out[pos:pos] = chunk * rng.choice([1, 2, 50])
        elif op == "truncate" and n:
            del out[rng.randrange(n):]
        elif op == "number":
            numbers = list(_NUMBER.finditer(bytes(out)))
            if numbers:
                m = rng.choice(numbers)
                out[m.start():m.end()] = rng.choice(_HOSTILE_NUMBERS)
        elif op == "nest":
            pos = rng.randrange(n + 1)
            out[pos:pos] = _nesting(rng, yaml)
        elif op == "swap_lines":
            lines = bytes(out).split(b"\n")
            if len(lines) > 2:
                i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
                lines[i], lines[j] = lines[j], lines[i]
                out = bytearray(b"\n".join(lines))
        elif op in ("drop_line", "repeat_line"):
            lines = bytes(out).split(b"\n")
            i = rng.randrange(len(lines))
            lines[i:i + 1] = [] if op == "drop_line" else [lines[i]] * rng.choice([2, 3, 1000])
            out = bytearray(b"\n".join(lines))
        elif op == "long":
            pos = rng.randrange(n + 1)
            out[pos:pos] = rng.choice([b"x", b"/", b"9", b"\xe2\x82\xac"]) * rng.choice([300, 5000, 100000])
        elif op == "alias":
            out[0:0] = _alias_bomb(rng)
        elif op == "alias_in_value":
            # An alias bomb as a value: its anchors defined at the top of the document (key aN: &aN
            # [...]), a number of the document replaced by an alias of the last level.
            bomb = _alias_bomb(rng)
            last = bomb.rstrip(b"\n").rsplit(b"\n", 1)[-1].split(b":")[0]  # b"aN"
            numbers = list(_NUMBER.finditer(bytes(out)))
            if numbers:
                m = rng.choice(numbers)
                out[m.start():m.end()] = b"*" + last
                out[0:0] = bomb
    return bytes(out)


def mutate_glb(data: bytes, rng: random.Random) -> bytes:
    """Mutate a glb's JSON chunk as text (the container's lengths kept right), or its bytes anywhere."""
    if len(data) < 20 or data[:4] != b"glTF" or rng.random() < 0.25:
        return mutate(data, rng, text=False, yaml=False)
    json_len = struct.unpack_from("<I", data, 12)[0]
    doc = data[20:20 + json_len]
    rest = data[20 + json_len:]
    if rng.random() < 0.2 and len(rest) > 8:
        # Flip bytes inside the binary chunk (accessors then read garbage, not a broken container).
        body = bytearray(rest)
        for _ in range(rng.randint(1, 16)):
            body[8 + rng.randrange(len(body) - 8)] = rng.randrange(256)
        rest = bytes(body)
    else:
        doc = mutate(doc, rng, text=True, yaml=False)
    doc += b" " * (-len(doc) % 4)
    total = 12 + 8 + len(doc) + len(rest)
    return data[:8] + struct.pack("<I", total) + struct.pack("<I", len(doc)) + b"JSON" + doc + rest


# ----------------------------------------------------------------------------------------------- worker


def _signature(exc: BaseException) -> str:
    """The exception's type and its innermost frame inside skintrack (else the innermost frame)."""
    frames = traceback.extract_tb(exc.__traceback__)
    own = [f for f in frames if "/skintrack/" in f.filename.replace(os.sep, "/")]
    where = (own or frames or [None])[-1]
    place = f"{Path(where.filename).name}:{where.lineno}" if where is not None else "?"
    return f"{type(exc).__name__} at {place}"


def run_case(target: str, folder: Path) -> dict:
    """Read one case in this process: {"kind": ok|error|traceback, "signature", "message"}."""
    import logging

    from skintrack.errors import InputError

    logging.disable(logging.CRITICAL)
    try:
        (SELFTEST if target == SELFTEST.name else TARGETS[target]).read(Path(folder))
    except InputError as e:
        message = str(e)
        if len(message) > MAX_MESSAGE or "\n" in message:
            return {"kind": "traceback", "signature": f"long InputError message at {_signature(e).split(' at ')[-1]}",
                    "message": f"({len(message)} characters) {message[:2000]}"}
        return {"kind": "error", "signature": "", "message": message}
    except BaseException as e:  # noqa: BLE001 - classifying every escape is the point
        if isinstance(e, KeyboardInterrupt):
            raise
        return {"kind": "traceback", "signature": _signature(e),
                "message": "".join(traceback.format_exception(e))[-4000:]}
    return {"kind": "ok", "signature": "", "message": ""}


def worker_main(memory_mb: int) -> int:
    """Serve cases read from stdin (a JSON line each), answering a JSON line each on stdout."""
    limit = memory_mb * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import skintrack.model.load  # noqa: F401 - warm imports before the first case's clock starts
    import skintrack.take.take  # noqa: F401

    out = sys.stdout
    sys.stdout = sys.stderr  # anything a reader prints must not garble the answers
    for line in sys.stdin:
        request = json.loads(line)
        result = run_case(request["target"], Path(request["folder"]))
        out.write(json.dumps(result) + "\n")
        out.flush()
    return 0


class Worker:
    """The worker process, restarted after a hang or crash."""

    def __init__(self, memory_mb: int):
        self.memory_mb = memory_mb
        self.proc: subprocess.Popen | None = None

    def _start(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--worker", "--memory-mb", str(self.memory_mb)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1,
            env={**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"})

    def ask(self, target: str, folder: Path, timeout: float) -> dict:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        assert self.proc is not None and self.proc.stdin is not None and self.proc.stdout is not None
        try:
            self.proc.stdin.write(json.dumps({"target": target, "folder": str(folder)}) + "\n")
            self.proc.stdin.flush()
        except BrokenPipeError:
            return self._died()
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            self.close()
            return {"kind": "hang", "signature": f"no answer in {timeout:g} s", "message": ""}
        line = self.proc.stdout.readline()
        if not line:
            return self._died()
        return json.loads(line)

    def _died(self) -> dict:
        assert self.proc is not None
        code = self.proc.wait()
        self.proc = None
        return {"kind": "crash", "signature": f"worker exit code {code}", "message": ""}

    def close(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None


# ---------------------------------------------------------------------------------------------- driver


@dataclass(frozen=True)
class Summary:
    """One target's cases by outcome, and the distinct failures {signature: reproducer folder or None}."""

    target: str
    counts: dict
    failures: dict
    seconds: float

    def row(self) -> str:
        c = self.counts
        return (f"| {self.target} | {sum(c.values())} | {c.get('ok', 0)} | {c.get('error', 0)} | "
                f"{c.get('traceback', 0)} | {c.get('hang', 0)} | {c.get('crash', 0)} | {self.seconds:.0f} s |")


def fuzz(target: str, n: int, seed: int = 0, out: Path | None = None, timeout: float = 20.0,
         memory_mb: int = 3072, seeds_root: Path | None = None, worker: Worker | None = None,
         progress: bool = False, seeds: dict | None = None) -> Summary:
    """Run `n` mutated cases of `target`; save a reproducer of each distinct failure under `out`.

    Args:
        seeds_root: a work folder (default a temporary one); seeds: `write_seeds`'s answer, if written
            already (else written under `seeds_root`); worker: a `Worker` to reuse.
    """
    rng = random.Random(f"{target}:{seed}")
    own_tmp = seeds_root is None
    seeds_root = Path(tempfile.mkdtemp(prefix="skintrack-fuzz-")) if seeds_root is None else seeds_root
    own_worker = worker is None
    worker = worker or Worker(memory_mb)
    counts: dict[str, int] = {}
    failures: dict[str, Path | None] = {}
    t0 = time.perf_counter()
    try:
        mine = (seeds or write_seeds(seeds_root / "seeds"))[target]
        spec = TARGETS[target]
        for i in range(n):
            seed_dir, file = mine[i % len(mine)]
            case = seeds_root / "case"
            if case.exists():
                shutil.rmtree(case)
            shutil.copytree(seed_dir, case)
            data = (seed_dir / file).read_bytes()
            mutated = (mutate_glb(data, rng) if file.endswith(".glb")
                       else mutate(data, rng, spec.text, spec.yaml))
            (case / file).write_bytes(mutated)
            result = worker.ask(target, case, timeout)
            counts[result["kind"]] = counts.get(result["kind"], 0) + 1
            if result["kind"] not in ("ok", "error"):
                sig = f"{result['kind']}: {result['signature']}"
                if sig not in failures:
                    failures[sig] = None
                    if out is not None:
                        dest = out / target / hashlib.sha1(sig.encode()).hexdigest()[:10]
                        if dest.exists():
                            shutil.rmtree(dest)
                        shutil.copytree(case, dest)
                        (dest / "case.txt").write_text(f"{target}\n{sig}\nfile: {file}\n\n{result['message']}\n")
                        failures[sig] = dest
            if progress and (i + 1) % 100 == 0:
                print(f"  {target}: {i + 1}/{n} cases, {counts}", file=sys.stderr, flush=True)
    finally:
        if own_worker:
            worker.close()
        if own_tmp:
            shutil.rmtree(seeds_root, ignore_errors=True)
    return Summary(target, counts, failures, time.perf_counter() - t0)


def replay(case_dir: Path) -> int:
    """Run a saved reproducer in this process and print what happens."""
    target = (case_dir / "case.txt").read_text().splitlines()[0]
    result = run_case(target, case_dir)
    print(f"{target}: {result['kind']} {result['signature']}\n{result['message']}")
    return 0 if result["kind"] in ("ok", "error") else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("parser", nargs="?", help=f"one of {', '.join(TARGETS)}, or all")
    parser.add_argument("n", nargs="?", type=int, default=2000, help="cases per parser (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    parser.add_argument("--out", type=Path, default=Path("fuzz-out"), help="where reproducers go (default %(default)s)")
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds a case may take (default %(default)s)")
    parser.add_argument("--memory-mb", type=int, default=3072, help="worker address-space limit (default %(default)s)")
    parser.add_argument("--replay", type=Path, metavar="CASE_DIR", help="run one saved reproducer in-process")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker_main(args.memory_mb)
    if args.replay:
        return replay(args.replay)
    if args.parser is None or (args.parser != "all" and args.parser not in TARGETS):
        parser.error(f"PARSER must be one of {', '.join(TARGETS)} or all")
    names = list(TARGETS) if args.parser == "all" else [args.parser]
    print("| parser | cases | read | refused (one line) | tracebacks | hangs | crashes | time |")
    print("|---|---|---|---|---|---|---|---|")
    bad = 0
    summaries = []
    work = Path(tempfile.mkdtemp(prefix="skintrack-fuzz-"))
    seeds = write_seeds(work / "seeds")
    try:
        for name in names:
            summaries.append(fuzz(name, args.n, args.seed, args.out, args.timeout, args.memory_mb, seeds_root=work,
                                  progress=True, seeds=seeds))
            print(summaries[-1].row(), flush=True)
            bad += len(summaries[-1].failures)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    for s in summaries:
        for sig, where in s.failures.items():
            print(f"{s.target}: {sig} -> {where}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
