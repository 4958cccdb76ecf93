"""`skintrack batch` against the same takes run one after another, with a worker killed mid-batch.

Renders N short takes of the built-in subject (procedural stepping, half-size images, different
lengths and textures), then:
1. runs `skintrack track` and `skintrack eval` for each take, one after another (as a user would);
2. runs `skintrack batch` on a LocalCluster of 2 workers over the same takes, and SIGKILLs the worker
   process of the first take seen with 3 finished frames;
3. compares every batch motion with its single run's (max |dtheta|), and prints the catalogue and
   both wall times.

    python benchmarks/bench_batch.py -o /tmp/bench_batch [--takes 8] [--seconds 1.5]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def render_takes(root: Path, n: int, seconds: float) -> list[Path]:
    from skintrack.model.load import load_model
    from skintrack.synth.procedural import stepping_motion
    from skintrack.synth.take_writer import SynthConfig, render_take

    model = load_model("builtin")
    takes = []
    for k in range(n):
        out = root / f"take{k}"
        if not (out / "gt.npz").is_file():
            theta = stepping_motion(model, seconds=seconds * (1.0 + 0.1 * (k % 3)), fps=21.0, rest_frames=3,
                                    blend_frames=4)
            cfg = SynthConfig(model="builtin", motion="procedural", output=str(out), image_scale=0.5, codec="png",
                              rest_frames=3, blend_frames=4, seed=k)
            render_take(model, theta, cfg, progress=False)
        takes.append(out)
    return takes


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "skintrack.cli", "-q", *args]


def main() -> int:
    from skintrack.track.checkpoint import finished_frames

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--out", required=True, help="work folder (takes, single runs, batch)")
    ap.add_argument("--takes", type=int, default=8, help="number of takes (default 8)")
    ap.add_argument("--seconds", type=float, default=1.5, help="seconds of stepping per take (default 1.5)")
    ap.add_argument("--workers", type=int, default=2, help="batch workers (default 2)")
    ap.add_argument("--eval-stride", type=int, default=1, help="skintrack eval --stride (default 1)")
    args = ap.parse_args()
    root = Path(args.out)
    takes = render_takes(root / "takes", args.takes, args.seconds)
    manifest = root / "manifest.csv"
    manifest.write_text("take,model\n" + "".join(f"{t},builtin\n" for t in takes))

    t0 = time.perf_counter()
    for t in takes:
        out = root / "single" / t.name
        subprocess.run(cli("track", str(t), "--model", "builtin", "-o", str(out), "--no-progress"), check=True)
        subprocess.run(cli("eval", str(out), "--stride", str(args.eval_stride)), check=True, stdout=subprocess.DEVNULL)
    sequential = time.perf_counter() - t0

    batch_out = root / "batch"
    t0 = time.perf_counter()
    proc = subprocess.Popen(cli("batch", str(manifest), "-o", str(batch_out), "--workers", str(args.workers),
                                "--eval-stride", str(args.eval_stride), "--no-progress"))
    killed = None
    while proc.poll() is None and killed is None:
        for t in takes:
            try:
                record = json.loads((batch_out / t.name / "batch.json").read_text())
            except (OSError, ValueError):
                continue
            if record.get("status") == "running" and finished_frames(batch_out / t.name) >= 3:
                os.kill(int(record["pid"]), signal.SIGKILL)
                killed = t.name
                print(f"killed the worker of {t.name} (pid {record['pid']}) after "
                      f"{finished_frames(batch_out / t.name)} frames", flush=True)
                break
        time.sleep(0.01)
    rc = proc.wait()
    batched = time.perf_counter() - t0

    print(f"\n{'take':<8}{'frames':>7}{'max |dtheta|':>14}  batch status")
    with open(batch_out / "catalogue.csv") as f:
        rows = {r["name"]: r for r in csv.DictReader(f)}
    worst = 0.0
    for t in takes:
        single = np.load(root / "single" / t.name / "motion.npz")["theta"]
        batch = np.load(batch_out / t.name / "motion.npz")["theta"]
        d = float(np.max(np.abs(single - batch))) if single.shape == batch.shape else float("inf")
        worst = max(worst, d)
        print(f"{t.name:<8}{len(single):>7}{d:>14.3g}  {rows[t.name]['status']}"
              f"{' (its worker killed)' if t.name == killed else ''}")
    print("\ncatalogue.csv:\n" + (batch_out / "catalogue.csv").read_text())
    print(f"one after another: {sequential:.1f} s; batch on {args.workers} workers: {batched:.1f} s "
          f"(ratio {sequential / batched:.2f}); batch exit code {rc}; motions equal: {worst <= 1e-9} "
          f"(max |dtheta| {worst:.3g})")
    return 0 if rc == 0 and worst <= 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
