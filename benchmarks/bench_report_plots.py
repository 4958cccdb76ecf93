"""Cost of the report's matplotlib plots: python benchmarks/bench_report_plots.py [--against REV]

Prints the import time of matplotlib (in a fresh interpreter, numpy already imported), then the time and
size of a 1000-frame, 4-camera PDE plot (first call, which loads the font cache, and the median of the
next ones) and of the other report plots. `--against REV` also times the hand-written SVG line plot of
skintrack/evaluate/plots.py at git revision REV (read with `git show`), for the comparison quoted in that
module's docstring.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_IMPORT = ("import time, numpy; t = time.perf_counter(); import matplotlib; from matplotlib.figure import Figure; "
           "import matplotlib.backends.backend_svg; print(time.perf_counter() - t)")


def median_time(fn, repeats: int = 5) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def data(n: int = 1000, cams: int = 4, seed: int = 3):
    """(n,) frames, (n, cams) PDE with a gap, recovered and lost frames."""
    rng = np.random.default_rng(seed)
    pde = np.abs(5 + np.cumsum(rng.normal(0, 0.3, (n, cams)), axis=0))
    pde[400:420, 1] = np.nan
    return np.arange(n), pde, np.array([100, 101, 500, 730]), np.array([101, 102, 103, 731])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", metavar="REV", default=None,
                        help="also time the hand-written line plot of skintrack/evaluate/plots.py at git revision REV")
    args = parser.parse_args()

    imports = [float(subprocess.run([sys.executable, "-c", _IMPORT], capture_output=True, text=True,
                                    check=True).stdout) for _ in range(3)]
    print(f"import matplotlib (+ Figure, SVG backend): {statistics.median(imports):.2f} s (median of 3)")

    from skintrack.evaluate import plots

    x, pde, recovered, lost = data()
    marks = plots.FrameMarks(recovered, lost)
    names = ["01", "02", "03", "04"]
    t = time.perf_counter()
    plots.pde_plot_svg(x, pde, names, marks)
    first = time.perf_counter() - t
    warm, svg = median_time(lambda: plots.pde_plot_svg(x, pde, names, marks))
    print(f"PDE plot, 1000 frames x 4 cameras: first {first:.2f} s, then {warm:.3f} s, {len(svg) / 1000:.0f} kB")
    mpjpe = pde[:, 0] * 3
    t_j, svg_j = median_time(lambda: plots.joint_error_plot_svg(x, mpjpe, mpjpe / 2, 100.0,
                                                                np.flatnonzero(mpjpe > 100), marks))
    print(f"joint error plot, 1000 frames: {t_j:.3f} s, {len(svg_j) / 1000:.0f} kB")
    bones = [f"bone{i:02d}" for i in range(22)]
    t_b, svg_b = median_time(lambda: plots.joint_bar_plot_svg(bones, np.linspace(5, 40, 22)))
    print(f"per-joint bars, 22 joints: {t_b:.3f} s, {len(svg_b) / 1000:.0f} kB")
    t_h, svg_h = median_time(lambda: plots.hinge_plot_svg(x, [(f"hinge{i}", pde[:, i % 4]) for i in range(5)], marks))
    print(f"hinge plot, 1000 frames x 5 hinges: {t_h:.3f} s, {len(svg_h) / 1000:.0f} kB")

    if args.against:
        source = subprocess.run(["git", "-C", str(ROOT), "show", f"{args.against}:skintrack/evaluate/plots.py"],
                                capture_output=True, text=True, check=True).stdout
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "old_plots.py"
            path.write_text(source, encoding="utf-8")
            spec = importlib.util.spec_from_file_location("old_plots", path)
            old = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(old)
        t_old, svg_old = median_time(lambda: old.line_plot_svg(x, [(c, pde[:, i]) for i, c in enumerate(names)],
                                                               "PDE per frame", "frame", "PDE %"))
        print(f"hand-written PDE plot at {args.against}, 1000 frames x 4 cameras: {t_old:.3f} s, "
              f"{len(svg_old) / 1000:.0f} kB")


if __name__ == "__main__":
    main()
