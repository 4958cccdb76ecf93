"""What `skintrack bench` runs: the motion table, the take kinds, the tracking variants, the settings.

Motion table: each BVH clip of the shared motion folder mapped to one of the paper's motion types
(Ballan & Cortelazzo 2008, Table 1) with the clip time span that shows the interesting part. The
start times come from measurements on the clips (see data/motions/README.md): the walking stretch of
131_01, the spins of 55_01, the hops and jumps, both cartwheels of 49_08, the longest handstand phase of
85_14 (20.4-21.4 s) and the low ground stretch of 85_04 (hips below 0.35 of body height from 4 s).

Take kinds: the synthetic takes a motion needs (the exact subject, the mismatched subject, motion blur,
strong noise). Variants: how a take is tracked (cues, cameras, which model).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from skintrack.errors import InputError, require_dir
from skintrack.track.tracker import TrackConfig

#: Paper motion types, in the order the tables list them; "other" for clips not in the table.
MOTION_TYPES: tuple[str, ...] = (
    "walk", "pirouette & jump", "somersault / cartwheel", "hand stand", "press-up / ground motion", "run", "other",
)


@dataclass(frozen=True)
class MotionEntry:
    """One clip of the motion table.

    Attributes:
        file: BVH file name.
        motion_type: one of MOTION_TYPES.
        start: clip time (seconds, after a dropped T-pose frame) of the first frame used.
        seconds: duration used in the full benchmark (None: to the clip's end).
    """

    file: str
    motion_type: str
    start: float
    seconds: float | None


MOTION_TABLE: tuple[MotionEntry, ...] = (
    MotionEntry("cmu_131_01_walk.bvh", "walk", 3.5, 4.0),
    MotionEntry("cmu_55_01_dance_whirl.bvh", "pirouette & jump", 1.0, 4.0),
    MotionEntry("cmu_131_03_hop.bvh", "pirouette & jump", 2.0, 4.0),
    MotionEntry("cmu_01_01_forward_jumps.bvh", "pirouette & jump", 1.0, 4.0),
    MotionEntry("cmu_49_08_cartwheels.bvh", "somersault / cartwheel", 0.0, 4.5),
    MotionEntry("cmu_85_14_breakdance_flips_neo.bvh", "hand stand", 19.5, 3.5),
    MotionEntry("cmu_85_04_breakdance_footwork_neo.bvh", "press-up / ground motion", 4.0, 4.0),
    MotionEntry("cmu_09_11_run.bvh", "run", 0.0, None),
)
#: Clips of the --quick run (walk and one acrobatic motion).
QUICK_FILES: tuple[str, ...] = ("cmu_131_01_walk.bvh", "cmu_49_08_cartwheels.bvh")
#: Clip durations (seconds) of --quick: the default variant, and the other variants.
QUICK_SECONDS = 2.0
QUICK_VARIANT_SECONDS = 1.0
#: Frames tracked untimed before the first timed run (`runner.WarmUp`). On a fresh install the first
#: run compiles the numba kernels and decimates the model (both cached on disk afterwards): the
#: benchmark walk's first run on a new machine gave 3.97 frames/s, and 7.34 tracked again at once.
WARMUP_FRAMES = 3


@dataclass(frozen=True)
class BenchMotion:
    """A clip to benchmark: name (file stem), path, motion type, start and duration (seconds)."""

    name: str
    path: Path
    motion_type: str
    start: float
    seconds: float | None


@dataclass(frozen=True)
class TakeKind:
    """A synthetic take of a motion.

    Attributes:
        name: folder name under OUT/takes/<motion>/.
        mismatched: rendered from the mismatched subject instead of the tracked one.
        noise: Gaussian sensor noise sigma on 0-255.
        blur: sub-frames averaged per frame (1: no motion blur).
    """

    name: str
    mismatched: bool = False
    noise: float = 2.0
    blur: int = 1


TAKE_KINDS: dict[str, TakeKind] = {
    k.name: k for k in (TakeKind("exact"), TakeKind("mismatched", mismatched=True), TakeKind("blur", blur=4),
                        TakeKind("noise", noise=8.0))
}


@dataclass(frozen=True)
class Variant:
    """A way of tracking a take.

    Attributes:
        name: folder name under OUT/runs/<motion>/ and row label.
        group: "default", "ablation", "robustness" or "beyond" (our additions to the paper, each
            switched off in turn).
        take: the TakeKind name tracked.
        description: one line for the tables.
        cameras: camera names to use (empty: all); the runner tracks a take holding only these.
        use_flow, use_silhouettes: the cues (None: as the base tracking configuration says).
        prediction, recovery: the start pose and lost-frame recovery (None: as the base says).
        fit_shape: the shape step, "auto", "on" or "off" (`TrackConfig.fit_shape`; None: as the base says).
    """

    name: str
    group: str
    take: str
    description: str
    cameras: tuple[str, ...] = ()
    use_flow: bool | None = None
    use_silhouettes: bool | None = None
    prediction: str | None = None
    recovery: bool | None = None
    fit_shape: str | None = None

    def track_config(self, base: TrackConfig) -> TrackConfig:
        """The TrackConfig of this variant on top of `base` (the command line's tracking options).

        The camera subset is not part of it: see `runner.camera_subset_take`.
        """
        changes: dict = {}
        if self.use_flow is not None:
            changes["use_flow"] = self.use_flow
        if self.use_silhouettes is not None:
            changes["use_silhouettes"] = self.use_silhouettes
        if self.prediction is not None:
            changes["prediction"] = self.prediction
        if self.recovery is not None:
            changes["recovery"] = self.recovery
        if self.fit_shape is not None:
            changes["fit_shape"] = self.fit_shape
        return dataclasses.replace(base, **changes)


# Cameras of the paper rig stand at the room's corners: 01 (+x,+y), 02 (-x,+y), 03 (-x,-y), 04 (+x,-y).
# 01 and 03 face each other (their silhouettes are near mirror images), so the two-camera variant
# uses 01 and 02, about 110 degrees apart seen from the room centre.
VARIANTS: tuple[Variant, ...] = (
    Variant("default", "default", "exact", "exact model, 4 cameras, flow + silhouettes"),
    Variant("silhouettes_only", "ablation", "exact", "silhouettes only", use_flow=False, use_silhouettes=True),
    Variant("flow_only", "ablation", "exact", "flow only", use_flow=True, use_silhouettes=False),
    Variant("cameras_3", "ablation", "exact", "3 cameras (01, 02, 03)", cameras=("01", "02", "03")),
    Variant("cameras_2", "ablation", "exact", "2 cameras (01, 02)", cameras=("01", "02")),
    Variant("mismatched", "ablation", "mismatched", "mismatched model (take from another subject), shape as loaded "
            "(--fit-shape off)", fit_shape="off"),
    Variant("mismatched_fit", "ablation", "mismatched", "mismatched model, the default shape check and fit at the "
            "first frame (--fit-shape auto)", fit_shape="auto"),
    Variant("blur", "robustness", "blur", "motion blur (4 sub-frames)"),
    Variant("noise", "robustness", "noise", "strong sensor noise (sigma 8)"),
    Variant("previous_pose", "beyond", "exact", "start from theta(t-1) (the paper), no constant-velocity prediction",
            prediction="previous"),
    Variant("no_recovery", "beyond", "exact", "no lost-frame detection and recovery", recovery=False),
)
VARIANTS_BY_NAME: dict[str, Variant] = {v.name: v for v in VARIANTS}


@dataclass(frozen=True)
class BenchConfig:
    """Everything `run_bench` needs (the command line's options).

    Attributes:
        motions: folder of BVH clips.
        model: tracked subject (.glb/.gltf or "builtin").
        out: output folder.
        quick: the short run (QUICK_FILES, QUICK_SECONDS; other variants QUICK_VARIANT_SECONDS).
        seconds: clip duration for every motion (None: the motion table's, or the quick one).
        mismatched_model: subject the "mismatched" takes are rendered from (None: no mismatched variant).
        ablations, robustness, beyond: also run those variant groups.
        only: motion names (file stems) or motion types to keep (empty: all).
        variants: variant names to run, whatever their group (empty: default plus the groups asked for).
        track: base tracking configuration (variants change cues and cameras on top of it).
        image_scale: image size factor of the paper rig (1: 1034 x 778).
        fps: take frame rate.
        rest_frames, blend_frames: frames in the rest pose, then blending into the clip (not scored).
        seed: seed of the synthetic takes.
        progress: show progress bars.
        independent: a manifest CSV of takes skintrack did not make (`bench.independent`), tracked with
            `track` and reported in a section of their own; None: none.
    """

    motions: Path
    model: str
    out: Path
    quick: bool = False
    seconds: float | None = None
    mismatched_model: str | None = None
    ablations: bool = False
    robustness: bool = False
    beyond: bool = False
    only: tuple[str, ...] = ()
    variants: tuple[str, ...] = ()
    track: TrackConfig = dataclasses.field(default_factory=TrackConfig)
    image_scale: float = 1.0
    fps: float = 21.0
    rest_frames: int = 5
    blend_frames: int = 15
    seed: int = 0
    progress: bool = True
    independent: Path | None = None

    def __post_init__(self) -> None:
        if self.seconds is not None and not self.seconds > 0:
            raise InputError(f"--seconds must be > 0, got {self.seconds}")
        if not self.image_scale > 0:
            raise InputError(f"--image-scale must be > 0, got {self.image_scale}")
        if self.rest_frames < 1 or self.blend_frames < 0:
            raise InputError("--rest-frames must be >= 1 and --blend-frames >= 0")


def entry_for(file_name: str) -> MotionEntry:
    """The motion table's entry of a BVH file name; unknown files are "other", from 0 s, 4 s long."""
    for e in MOTION_TABLE:
        if e.file == file_name:
            return e
    return MotionEntry(file_name, "other", 0.0, 4.0)


def select_motions(config: BenchConfig) -> tuple[BenchMotion, ...]:
    """The clips of `config.motions` to benchmark, in motion-type order, with their time spans."""
    folder = require_dir(config.motions, "motion folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".bvh" and p.is_file())
    if not files:
        raise InputError("holds no .bvh files", folder)
    if config.quick and not config.only:
        quick = [p for p in files if p.name in QUICK_FILES]
        files = quick if quick else files[:2]
    if config.only:
        names = {p.stem for p in files} | {entry_for(p.name).motion_type for p in files}
        unknown = [n for n in config.only if n.removesuffix(".bvh") not in names]
        if unknown:
            raise InputError(f"--only: no motion or motion type {', '.join(unknown)} "
                             f"(have {', '.join(sorted(p.stem for p in files))})", folder)
        wanted = {n.removesuffix(".bvh") for n in config.only}
        files = [p for p in files if p.stem in wanted or entry_for(p.name).motion_type in wanted]
    out = []
    for p in files:
        e = entry_for(p.name)
        seconds = config.seconds if config.seconds is not None else QUICK_SECONDS if config.quick else e.seconds
        out.append(BenchMotion(p.stem, p, e.motion_type, e.start, seconds))
    order = {f: i for i, f in enumerate(e.file for e in MOTION_TABLE)}
    out.sort(key=lambda m: (MOTION_TYPES.index(m.motion_type), order.get(m.path.name, len(order)), m.name))
    return tuple(out)


def select_variants(config: BenchConfig) -> tuple[Variant, ...]:
    """The variants to run: `config.variants` by name, else default plus the groups asked for.

    A mismatched-model variant needs `config.mismatched_model`; without it, it is left out of the
    groups, and asking for it by name is an error.
    """
    if config.variants:
        unknown = [n for n in config.variants if n not in VARIANTS_BY_NAME]
        if unknown:
            raise InputError(f"--variants: no variant {', '.join(unknown)} (choose from {', '.join(VARIANTS_BY_NAME)})")
        chosen = [v for v in VARIANTS if v.name in config.variants]
        if config.mismatched_model is None and any(v.take == "mismatched" for v in chosen):
            raise InputError("--variants: the mismatched-model variants need --mismatched-model")
        return tuple(chosen)
    out = []
    for v in VARIANTS:
        wanted = {"default": True, "ablation": config.ablations, "robustness": config.robustness,
                  "beyond": config.beyond}
        if not wanted[v.group]:
            continue
        if v.take == "mismatched" and config.mismatched_model is None:
            continue
        out.append(v)
    return tuple(out)


def variant_seconds(config: BenchConfig, motion: BenchMotion, variant: Variant) -> float | None:
    """Clip duration tracked for `variant` of `motion` (the quick run tracks the non-default ones shorter)."""
    if config.quick and variant.name != "default" and config.seconds is None:
        return QUICK_VARIANT_SECONDS if motion.seconds is None else min(motion.seconds, QUICK_VARIANT_SECONDS)
    return motion.seconds
