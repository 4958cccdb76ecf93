"""The benchmark's outputs: bench.json, bench.md (the paper's Table 1, the variant table, the targets).

Targets (issue 7): exact model with 4 cameras, PDE <= 3 % and MPJPE <= 20 mm on every motion and no
lost frames; mismatched model PDE <= 8 %, MPJPE <= 35 mm; two cameras MPJPE <= 40 mm on the walk;
tracking at >= 5 frames/s end to end.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

from skintrack.bench.config import WARMUP_FRAMES
from skintrack.bench.results import BenchResult, VariantResult
from skintrack.io_utils import write_json_atomic, write_text_atomic

EXACT_PDE_MAX = 3.0
EXACT_MPJPE_MAX_MM = 20.0
MISMATCHED_PDE_MAX = 8.0
MISMATCHED_MPJPE_MAX_MM = 35.0
TWO_CAMERAS_WALK_MPJPE_MAX_MM = 40.0
SPEED_MIN_FPS = 5.0
#: Motion type whose two-camera run is checked.
WALK = "walk"

BENCH_JSON = "bench.json"
BENCH_MD = "bench.md"


@dataclass(frozen=True)
class TargetCheck:
    """One target of the issue: the requirement in words, "met" / "not met" / "not measured", the figure."""

    target: str
    status: str
    figure: str


def _f(v: float, digits: int = 2) -> str:
    return "–" if not math.isfinite(v) else f"{v:.{digits}f}"


def _ok(v: float, limit: float) -> bool:
    return math.isfinite(v) and v <= limit


def _worst(rows: tuple[VariantResult, ...], attr: str) -> VariantResult:
    """The row with the largest `attr` (a non-finite value counts as the largest)."""
    return max(rows, key=lambda r: math.inf if not math.isfinite(getattr(r, attr)) else getattr(r, attr))


def check_targets(result: BenchResult) -> tuple[TargetCheck, ...]:
    """The issue's targets checked against the rows of `result`."""
    out = []
    exact = result.rows("default")
    text = (f"exact model, 4 cameras: PDE <= {EXACT_PDE_MAX:g}% and MPJPE <= {EXACT_MPJPE_MAX_MM:g} mm on every "
            "motion type, no lost frames")
    if exact:
        wp, wm = _worst(exact, "pde_mean"), _worst(exact, "mpjpe_mean_mm")
        lost = sum(r.lost_frames for r in exact)
        met = all(_ok(r.pde_mean, EXACT_PDE_MAX) and _ok(r.mpjpe_mean_mm, EXACT_MPJPE_MAX_MM) and r.lost_frames == 0
                  for r in exact)
        out.append(TargetCheck(text, "met" if met else "not met",
                               f"worst PDE {_f(wp.pde_mean)}% ({wp.motion}), worst MPJPE {_f(wm.mpjpe_mean_mm, 1)} mm "
                               f"({wm.motion}), {lost} lost frames over {len(exact)} motions"))
    else:
        out.append(TargetCheck(text, "not measured", "no default run"))

    for name, label in (("mismatched", "mismatched model, shape not fitted"),
                        ("mismatched_fit", "mismatched model, shape check and fit (the default)")):
        mism = result.rows(name)
        text = f"{label}: PDE <= {MISMATCHED_PDE_MAX:g}%, MPJPE <= {MISMATCHED_MPJPE_MAX_MM:g} mm"
        if mism:
            wp, wm = _worst(mism, "pde_mean"), _worst(mism, "mpjpe_mean_mm")
            met = all(_ok(r.pde_mean, MISMATCHED_PDE_MAX) and _ok(r.mpjpe_mean_mm, MISMATCHED_MPJPE_MAX_MM)
                      for r in mism)
            out.append(TargetCheck(text, "met" if met else "not met",
                                   f"worst PDE {_f(wp.pde_mean)}% ({wp.motion}), worst MPJPE "
                                   f"{_f(wm.mpjpe_mean_mm, 1)} mm ({wm.motion})"))
        else:
            out.append(TargetCheck(text, "not measured", f"no {name} run (--ablations --mismatched-model)"))

    walk2 = tuple(r for r in result.rows("cameras_2") if r.motion_type == WALK)
    text = f"two cameras: MPJPE <= {TWO_CAMERAS_WALK_MPJPE_MAX_MM:g} mm on the walk"
    if walk2:
        w = _worst(walk2, "mpjpe_mean_mm")
        out.append(TargetCheck(text, "met" if _ok(w.mpjpe_mean_mm, TWO_CAMERAS_WALK_MPJPE_MAX_MM) else "not met",
                               f"MPJPE {_f(w.mpjpe_mean_mm, 1)} mm ({w.motion})"))
    else:
        out.append(TargetCheck(text, "not measured", "no two-camera run on a walk (--ablations)"))

    text = f"speed: >= {SPEED_MIN_FPS:g} frames/s end to end"
    if exact:
        slow = min(exact, key=lambda r: r.fps_end_to_end if math.isfinite(r.fps_end_to_end) else -math.inf)
        frames = sum(r.tracked_frames for r in exact)
        seconds = sum(r.track_seconds for r in exact)
        overall = frames / seconds if seconds > 0 else math.nan
        met = all(math.isfinite(r.fps_end_to_end) and r.fps_end_to_end >= SPEED_MIN_FPS for r in exact)
        steal = (f", host steal {_f(slow.host_steal_percent, 1)} %" if math.isfinite(slow.host_steal_percent)
                 else "")
        out.append(TargetCheck(text, "met" if met else "not met",
                               f"slowest {_f(slow.fps_end_to_end)} frames/s ({slow.motion}{steal}), "
                               f"all default runs {_f(overall)} frames/s"))
    else:
        out.append(TargetCheck(text, "not measured", "no default run"))
    return tuple(out)


def _json_value(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_value(x) for x in v]
    return v


def bench_dict(result: BenchResult) -> dict:
    """The content of bench.json (non-finite figures as null)."""
    return _json_value({
        "machine": asdict(result.machine),
        "settings": result.settings,
        "variants": result.variant_descriptions,
        "seconds_total": result.seconds_total,
        "warmup_seconds": result.warmup_seconds,
        "results": [asdict(r) for r in result.results],
        "targets": [asdict(t) for t in check_targets(result)],
        "failures": [asdict(f) for f in result.failures],
    })


def _row_cells(r: VariantResult) -> list[str]:
    return [str(r.frames), _f(r.pde_mean), _f(r.pde_std), _f(r.mpjpe_mean_mm, 1), _f(r.mpjpe_p95_mm, 1),
            _f(r.pa_mpjpe_mm, 1), str(r.lost_frames), _f(r.fps_end_to_end), _f(r.fps_tracker),
            _f(r.iterations_per_frame, 1), _f(1000.0 * r.cpu_seconds_per_frame, 0), _f(r.host_steal_percent, 1)]


_METRIC_HEAD = ["frames", "PDE mean %", "PDE st. dev. %", "MPJPE mean mm", "MPJPE p95 mm", "PA-MPJPE mm",
                "lost frames", "fps end to end", "fps tracker", "iterations / frame", "CPU ms / frame",
                "host steal %"]


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def _warmup_sentence(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "No run was timed here (every run reused), so there was no warm-up."
    return (f"Before the first timed run, {WARMUP_FRAMES} frames were tracked untimed ({seconds:.1f} s): on a fresh "
            "install that compiles the numba kernels and builds the cached meshes, which the first run's "
            "frames/s would otherwise count.")


def bench_markdown(result: BenchResult) -> str:
    """bench.md: the paper's Table 1 (default variant), the variant table, every run, the targets."""
    m, s = result.machine, result.settings
    lost_mm = result.results[0].lost_threshold_mm if result.results else 100.0
    lines = [
        "# skintrack benchmark (synthetic takes, paper rig)",
        "",
        f"Machine: {m.cpu_count} CPUs, {m.platform} ({m.processor}), Python {m.python}, skintrack "
        f"{m.skintrack_version}; started {m.started}" + (f", load average {m.load_average[0]:g}" if m.load_average
                                                         else "") + f"; whole run {result.seconds_total / 60:.1f} min.",
        f"Takes: {s.get('fps', 21):g} fps, image scale {s.get('image_scale', 1):g}, model {s.get('model')}; "
        f"scored frames are the clip's (the first {s.get('rest_frames')} rest and {s.get('blend_frames')} blend "
        f"frames are tracked, not scored). A frame is lost when its MPJPE exceeds {lost_mm:g} mm. "
        "PDE: the tracker's per-frame figure against the observed silhouettes, mean over cameras. "
        "CPU ms / frame: the track step's CPU time (all threads) per tracked frame; host steal: the share of "
        "the machine's CPU time its hypervisor took for others meanwhile (a shared machine's speed varies "
        "by the hour; these two tell that from slower code). Figures come from one run each. "
        + _warmup_sentence(result.warmup_seconds),
        "",
        "## Table 1: exact model, 4 cameras, flow + silhouettes",
        "",
    ]
    default = result.rows("default")
    lines += _table(["motion type", "motion", *_METRIC_HEAD],
                    [[r.motion_type, r.motion, *_row_cells(r)] for r in default])
    variants = [v for v in result.variant_descriptions if v != "default"]
    if variants:
        motions = list(dict.fromkeys((r.motion, r.motion_type) for r in result.results))
        by_key = {(r.motion, r.variant): r for r in result.results}
        lines += ["", "## Variants: PDE mean % / MPJPE mean mm (lost frames)", ""]
        body = []
        for v in ["default", *variants]:
            cells = [f"{v}: {result.variant_descriptions.get(v, '')}"]
            for name, _ in motions:
                r = by_key.get((name, v))
                if r is None:
                    cells.append("–")
                    continue
                cells.append(f"{_f(r.pde_mean)} / {_f(r.mpjpe_mean_mm, 1)}" + (f" ({r.lost_frames})" if r.lost_frames
                                                                               else ""))
            body.append(cells)
        lines += _table(["variant", *[f"{t} ({n})" for n, t in motions]], body)
        lines += ["", "## Every run", ""]
        lines += _table(["motion", "variant", *_METRIC_HEAD], [[r.motion, r.variant, *_row_cells(r)]
                                                              for r in result.results])
    timed = [r for r in default if r.stage_ms]
    if timed:
        from skintrack.track.checkpoint import STAGES

        lines += ["", "## Where a frame's time goes (default variant, ms a frame)", "",
                  "Means over the tracked frames (diagnostics.json `stage_ms_mean`). decode and cues run in "
                  "the prefetch thread, a frame ahead, beside the rest: wait is the solving thread's wait "
                  "for them, so a frame costs about wait + flow_match + solve + render + recovery.", ""]
        lines += _table(["motion", *STAGES], [[r.motion, *(_f(r.stage_ms.get(s), 1) if r.stage_ms.get(s) is not None
                                                            else "–" for s in STAGES)] for r in timed])
    independent = result.rows("independent")
    if independent:
        lines += ["", "## Takes skintrack did not make (an independent generator; default settings)", "",
                  "Listed by the manifest " + str(s.get("independent")) + "; every frame scored (their own "
                  "rest and blend frames too), each with the model the manifest names.", ""]
        lines += _table(["take", *_METRIC_HEAD], [[r.motion, *_row_cells(r)] for r in independent])
    if result.failures:
        lines += ["", "## Failed runs", ""]
        lines += [f"- {f.motion} / {f.variant}: {f.message}" for f in result.failures]
    lines += ["", "## Targets", ""]
    lines += [f"- {t.target}: **{t.status}** ({t.figure})" for t in check_targets(result)]
    return "\n".join(lines) + "\n"


def write_outputs(result: BenchResult, out: str | Path) -> tuple[Path, Path]:
    """Write OUT/bench.json and OUT/bench.md; returns their paths."""
    out = Path(out)
    write_json_atomic(out / BENCH_JSON, bench_dict(result))
    write_text_atomic(out / BENCH_MD, bench_markdown(result))
    return out / BENCH_JSON, out / BENCH_MD
