"""Tracking-failure detection and recovery.

* `detect_loss` is a pure test on the run's history: the latest frame's PDE spikes against the running
  median of the frames before it (or passes an absolute ceiling), or the number of correspondences
  collapses against its running median.
* `recover` re-initialises one frame from a neighbouring frame's pose by a wider search than the
  tracker's local one: several start hypotheses (the previous pose; the previous pose with each limb
  chain reset to the rest pose, mirrored from the other side, or its first bone pointed along one of 14
  directions; the whole body turned about world up by +-30 degrees), screened by a low-resolution PDE,
  the best of them refined with `solve_frame` on silhouettes only with more outer rounds; the lowest
  PDE wins, and a pass that lowered it is searched again from its winner.

Mirroring copies the DoF values of the opposite chain: the DoF specs give right-side axes as the mirror
images (pseudo-vectors) of the left ones, so equal values mean mirrored poses.
"""

from __future__ import annotations

import dataclasses
import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from skintrack.conventions import WORLD_UP
from skintrack.errors import InputError
from skintrack.geometry import so3
from skintrack.geometry.so3 import rotation_about
from skintrack.track.autoinit import downsample_masks, world_up
from skintrack.track.correspondence import Correspondences
from skintrack.track.scene import Scene
from skintrack.track.solver import SolverConfig, solve_frame
from skintrack.track.views import pooled_pde, render_views, views_pde

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LossConfig:
    """When a frame counts as lost."""

    #: Frames before the latest one whose median is the reference.
    window: int = 15
    #: Fewer earlier frames than this: only the absolute ceiling applies.
    min_history: int = 3
    #: PDE spike: the latest mean PDE exceeds this factor x the running median (dimensionless)...
    pde_factor: float = 1.8
    #: ...and the median + this margin (percent points). Lower (either): more frames re-searched, slower.
    #: Measurements: docs/history/settings.md.
    pde_margin: float = 2.5
    #: ...or the latest mean PDE exceeds this ceiling whatever the history (percent): a slow drift is never
    #: a spike. Lower: more frames re-searched, slower. Measurements: docs/history/settings.md.
    pde_ceiling: float = 15.0
    #: The ceiling with person silhouettes (`for_silhouettes`), percent: their outlines are soft and real
    #: cameras less exact than renders, so a well-placed model stays higher. Measurements: docs/history/settings.md.
    person_pde_ceiling: float = 30.0
    #: Correspondence collapse: the latest count falls below this fraction of the median.
    collapse_fraction: float = 0.4
    #: A missed part: in at least `missed_part_cameras` cameras the largest region of the observed silhouette
    #: that the model leaves uncovered (`views.missed_parts`) is at least this share of the observed silhouette
    #: (percent; about a forearm's share of a body's silhouette). A limb lost inside the body is never a PDE
    #: spike, and its slow drift moves the running median with it. 0: off. Lower: more frames re-searched.
    #: Measurements: docs/history/settings.md.
    missed_part_percent: float = 2.0
    #: ...in at least this many cameras (one camera alone also sees the outline's misfit where a limb turns).
    missed_part_cameras: int = 2
    #: Width (pixels of the tracked images, at which the views are rendered) of the disc whose opening
    #: removes the outline's thin misfit first.
    missed_part_opening_px: int = 7

    def __post_init__(self) -> None:
        if self.window < 1 or self.min_history < 1:
            raise InputError("window and min_history must be >= 1")
        if self.person_pde_ceiling <= 0.0:
            raise InputError("person_pde_ceiling must be > 0")
        if self.pde_factor < 1.0 or self.pde_margin < 0.0 or self.pde_ceiling <= 0.0:
            raise InputError("pde_factor must be >= 1, pde_margin >= 0 and pde_ceiling > 0")
        if not 0.0 <= self.collapse_fraction < 1.0:
            raise InputError(f"collapse_fraction must lie in [0, 1), got {self.collapse_fraction}")
        if self.missed_part_percent < 0.0 or self.missed_part_cameras < 1 or self.missed_part_opening_px < 1:
            raise InputError("missed_part_percent must be >= 0, missed_part_cameras and missed_part_opening_px >= 1")

    def for_silhouettes(self, method: str) -> "LossConfig":
        """The settings for silhouettes from `method`: with "person" the ceiling is `person_pde_ceiling`."""
        return dataclasses.replace(self, pde_ceiling=self.person_pde_ceiling) if method == "person" else self


def loss_reason(pde_history: np.ndarray, n_correspondences: np.ndarray | None,
                config: LossConfig = LossConfig(), missed: np.ndarray | None = None) -> str | None:
    """Why the latest frame looks lost, or None.

    Args:
        pde_history: (F, C) float64 per-frame, per-camera PDE (percent), latest frame last; NaN where a
            camera's observed silhouette is empty.
        n_correspondences: (F,) or (F, C) int correspondences per frame (per camera), or None.
        missed: (C,) float64 the latest frame's missed parts per camera (percent, `views.missed_parts`;
            NaN where not measured), or None.
    """
    pde = np.asarray(pde_history, dtype=np.float64)
    if pde.ndim != 2 or pde.shape[0] == 0:
        raise InputError(f"pde_history must be (F, C) with F >= 1, got shape {pde.shape}")
    # Only the latest frame and the `window` frames before it are read: a history of any length costs
    # the same (a mean of every frame, per frame of a run, was quadratic: 125 s for 3000 frames).
    recent = pde[-(config.window + 1):]
    with np.errstate(all="ignore"):
        mean = np.array([np.nanmean(r) if np.any(np.isfinite(r)) else np.nan for r in recent])
    latest = mean[-1]
    if np.isfinite(latest) and latest > config.pde_ceiling:
        return f"PDE {latest:.1f}% above the ceiling {config.pde_ceiling:.0f}%"
    before = mean[max(0, len(mean) - 1 - config.window):-1]
    before = before[np.isfinite(before)]
    if len(before) >= config.min_history and np.isfinite(latest):
        med = float(np.median(before))
        if latest > config.pde_factor * med and latest > med + config.pde_margin:
            return f"PDE {latest:.1f}% against a running median of {med:.1f}%"
    if n_correspondences is not None:
        n = np.asarray(n_correspondences, dtype=np.float64)
        if n.ndim == 2:
            n = n.sum(axis=1)
        if n.ndim != 1 or n.shape[0] != pde.shape[0]:
            raise InputError(f"n_correspondences must be (F,) or (F, C) with F = {pde.shape[0]}, got {n.shape}")
        n = n[-(config.window + 1):]
        prev = n[max(0, len(n) - 1 - config.window):-1]
        if len(prev) >= config.min_history:
            med = float(np.median(prev))
            if med > 0 and n[-1] < config.collapse_fraction * med:
                return f"{int(n[-1])} correspondences against a running median of {med:.0f}"
    if missed is not None and config.missed_part_percent > 0.0:
        missed = np.asarray(missed, dtype=np.float64)
        if missed.shape != (pde.shape[1],):
            raise InputError(f"missed must be ({pde.shape[1]},), one value per camera, got {missed.shape}")
        with np.errstate(invalid="ignore"):
            over = np.flatnonzero(missed >= config.missed_part_percent)
        if len(over) >= config.missed_part_cameras:
            return (f"a part of the silhouette missed in {len(over)} cameras (largest "
                    f"{float(np.nanmax(missed)):.1f}% of the silhouette)")
    return None


def detect_loss(pde_history: np.ndarray, n_correspondences: np.ndarray | None,
                config: LossConfig = LossConfig(), missed: np.ndarray | None = None) -> bool:
    """True when the latest frame of the history looks lost (see `loss_reason`)."""
    return loss_reason(pde_history, n_correspondences, config, missed) is not None


def loss_reasons(pde: np.ndarray, n_correspondences: np.ndarray | None,
                 config: LossConfig = LossConfig(), missed: np.ndarray | None = None) -> tuple[str | None, ...]:
    """Why each frame of a run still looks lost on its final estimate, or None, as the tracker tests it
    (every frame after the run's first against the frames before it).

    Args:
        pde: (F, C) float64 per-frame, per-camera PDE (percent), in tracking order.
        n_correspondences: (F,) or (F, C) silhouette correspondences per frame, or None.
        missed: (F, C) float64 each frame's missed parts (percent, NaN where not measured), or None.
    """
    pde = np.asarray(pde, dtype=np.float64)
    n = None if n_correspondences is None else np.asarray(n_correspondences)
    if missed is not None and np.shape(missed) != pde.shape:
        raise InputError(f"missed must be {pde.shape} like the PDE, got {np.shape(missed)}")
    return (None,) + tuple(loss_reason(pde[: i + 1], None if n is None else n[: i + 1], config,
                                       None if missed is None else missed[i])
                           for i in range(1, len(pde)))


@dataclass(frozen=True)
class RecoveryConfig:
    """The hypotheses and the refinement of `recover`."""

    #: First bones of the limb chains reset or mirrored (each with all its descendants): whole arms and
    #: legs, and their distal parts from the elbow and the knee.
    limb_roots: tuple[str, ...] = ("upperarm01.L", "upperarm01.R", "upperleg01.L", "upperleg01.R",
                                   "lowerarm01.L", "lowerarm01.R", "lowerleg01.L", "lowerleg01.R")
    #: Also try each chain mirrored from the other side (bone names ending .L / .R).
    mirror: bool = True
    #: Also try each chain's first bone pointed along 14 directions of its parent's frame (the 6 axes, 8 cube
    #: diagonals; the rest straight), for a limb lost far from its rest pose and its mirror (overhead in a hand stand).
    directions: bool = False
    #: Search passes: a pass that lowers the PDE is searched again from its winner (several limbs lost). Higher:
    #: slower. `--wide-recovery` sets directions and 2 passes. Measurements: docs/history/settings.md.
    passes: int = 1
    #: Turns of the whole body about world up tried (degrees).
    heading_offsets_deg: tuple[float, ...] = (-30.0, 30.0)
    #: World up (3,), or None to derive it from the cameras.
    up_world: tuple[float, float, float] | None = WORLD_UP
    #: Raster scale (relative to the image) at which the starts are screened by their PDE.
    screen_scale: float = 0.25
    #: Starts refined after the screening, best first (the previous pose, and the last good frame's where
    #: `recover` is given it, always). Higher: a wider search, slower.
    max_refined: int = 6
    #: Outer rounds of each refined start. Measurements: docs/history/settings.md.
    outer_iterations: int = 10
    #: Raster scale (relative to the image) of the refinement's silhouette correspondences.
    raster_scale: float = 0.5
    #: Temporal-prior sigma of the refinement per rotation DoF (radians; wider than tracking's: a start is a guess).
    prior_sigma_rotation: float = 1.0
    #: The same per translation DoF (metres).
    prior_sigma_translation: float = 0.5
    #: Raster scale at which the refined hypotheses' PDE is compared.
    score_scale: float = 0.5
    #: Threads refining the hypotheses; the result does not depend on it. Higher: faster where cores are
    #: free (while a frame is re-searched the cue thread waits). Notes: docs/history/settings.md.
    workers: int = 2

    def __post_init__(self) -> None:
        if self.max_refined < 1 or self.outer_iterations < 1 or self.passes < 1 or self.workers < 1:
            raise InputError("max_refined, outer_iterations, passes and workers must be >= 1")
        for name in ("screen_scale", "raster_scale", "score_scale"):
            s = getattr(self, name)
            if not 0.0 < s <= 1.0:
                raise InputError(f"{name} must lie in (0, 1], got {s}")


@dataclass(frozen=True, eq=False)
class RecoveryCandidate:
    """One start hypothesis.

    Attributes:
        name: "previous", "reset:<bone>", "mirror:<bone>", "point:<bone>:<k>" or "turn:<degrees>"; in a
            later pass prefixed with the earlier passes' winners ("reset:lowerleg01.L then mirror:...").
        theta_start: (D,) float64 start pose.
        screen_pde: pooled PDE (percent) of the start at `screen_scale`.
        theta: (D,) float64 refined pose, or None when it was not refined.
        pde: pooled PDE (percent) of the refined pose at `score_scale` (NaN when not refined).
    """

    name: str
    theta_start: np.ndarray
    screen_pde: float
    theta: np.ndarray | None
    pde: float


@dataclass(frozen=True, eq=False)
class RecoveryResult:
    """The best refined hypothesis.

    Attributes:
        theta: (D,) float64 recovered pose; pde: (C,) float64 its per-camera PDE at `score_scale`.
        hypothesis: the winning hypothesis's name; candidates: every hypothesis, refined ones first by PDE.
    """

    theta: np.ndarray
    pde: np.ndarray
    hypothesis: str
    candidates: tuple[RecoveryCandidate, ...]

    @property
    def mean_pde(self) -> float:
        return float(np.nanmean(self.pde))


def chain_dofs(model, bone_name: str) -> np.ndarray:
    """(K,) int64 indices of the DoFs of `bone_name` and all its descendants."""
    names = model.bone_names
    if bone_name not in names:
        raise InputError(f"the model has no bone {bone_name!r}")
    top = names.index(bone_name)
    parents = np.asarray(model.parents)
    inside = np.zeros(len(names), dtype=bool)
    inside[top] = True
    for b in range(top + 1, len(names)):  # parents[b] < b: one pass in topological order
        inside[b] = parents[b] >= 0 and inside[parents[b]]
    return np.array([j for j, d in enumerate(model.dofs) if inside[d.bone]], dtype=np.int64)


def _other_side(name: str) -> str | None:
    if name.endswith(".L"):
        return name[:-2] + ".R"
    if name.endswith(".R"):
        return name[:-2] + ".L"
    return None


def mirrored_chain(model, theta: np.ndarray, bone_name: str) -> np.ndarray | None:
    """theta (D,) with the chain under `bone_name` given the values of the opposite side's chain, or
    None when the model has no matching opposite chain."""
    other = _other_side(bone_name)
    if other is None or other not in model.bone_names:
        return None
    index = {n: j for j, n in enumerate(model.dof_names)}
    out = np.array(theta, dtype=np.float64)
    for j in chain_dofs(model, bone_name):
        bone, short = model.dof_names[j].rsplit(".", 1)
        twin = _other_side(bone)
        k = index.get(f"{twin}.{short}") if twin is not None else None
        if k is None:
            return None
        out[j] = theta[k]
    return model.clip(out)


def turned_about_up(model, world_from_model: np.ndarray, theta: np.ndarray, angle: float,
                    up_world: np.ndarray) -> np.ndarray | None:
    """theta (D,) with the whole body turned by `angle` radians about world up through the root joint.

    Args:
        world_from_model: (4, 4) float64; up_world: (3,) unit world up.
    Returns None when the root's rotational DoFs cannot express a free rotation (fewer than 3).
    """
    roots = np.flatnonzero(np.asarray(model.parents) < 0)
    if len(roots) != 1:
        return None
    root = int(roots[0])
    rot = np.array([j for j, d in enumerate(model.dofs) if d.bone == root and d.kind == "rot"], dtype=np.int64)
    if len(rot) < 3:
        return None
    A = np.stack([model.dofs[j].axis for j in rot], axis=1)  # (3, K): omega = A theta_rot
    if np.linalg.matrix_rank(A) < 3:
        return None
    theta = np.asarray(theta, dtype=np.float64)
    P = model.rig.model_from_bone_rest[root][:3, :3]
    omega = A @ theta[rot]
    up_model = np.asarray(world_from_model, dtype=np.float64)[:3, :3].T @ up_world
    Q = rotation_about(up_model, angle)
    omega_new = so3.log(P.T @ Q @ P @ so3.exp(omega))
    out = theta.copy()
    out[rot] = np.linalg.lstsq(A, omega_new, rcond=None)[0]
    return model.clip(out)


#: Directions tried by `pointed_chain` (unit vectors in the parent bone's frame).
_DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
                       + [[x, y, z] for x in (1, -1) for y in (1, -1) for z in (1, -1)], dtype=np.float64)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)


def pointed_chain(model, theta: np.ndarray, bone_name: str, direction_parent: np.ndarray) -> np.ndarray | None:
    """theta (D,) with bone `bone_name` pointed along direction_parent (3,) (a unit vector in its parent's
    frame) by the smallest rotation from its rest direction, and the rest of its chain at rest.

    None when the bone has no child to point with, fewer than 3 rotational DoFs, or no parent.
    """
    names = model.bone_names
    b = names.index(bone_name)
    p = int(model.parents[b])
    children = [c for c in range(model.n_bones) if model.parents[c] == b]
    rot = np.array([j for j, d in enumerate(model.dofs) if d.bone == b and d.kind == "rot"], dtype=np.int64)
    if p < 0 or not children or len(rot) < 3:
        return None
    A = np.stack([model.dofs[j].axis for j in rot], axis=1)  # omega = A theta_rot
    if np.linalg.matrix_rank(A) < 3:
        return None
    rest = model.rig.model_from_bone_rest
    P = (np.linalg.inv(rest[p]) @ rest[b])[:3, :3]  # parent_from_bone_rest rotation
    tip = (np.linalg.inv(rest[b]) @ rest[children[0]])[:3, 3]  # child head in the bone's rest frame
    d = P @ (tip / np.linalg.norm(tip))  # rest direction in the parent's frame
    t = np.asarray(direction_parent, dtype=np.float64)
    t = t / np.linalg.norm(t)
    axis = np.cross(d, t)
    s_, c_ = np.linalg.norm(axis), float(np.dot(d, t))
    if s_ < 1e-9:
        Q = np.eye(3) if c_ > 0 else so3.exp(np.pi * _any_normal(d))
    else:
        Q = so3.exp(axis / s_ * np.arctan2(s_, c_))
    out = np.array(theta, dtype=np.float64)
    out[chain_dofs(model, bone_name)] = 0.0
    out[rot] = np.linalg.lstsq(A, so3.log(P.T @ Q @ P), rcond=None)[0]
    return model.clip(out)


def _any_normal(v: np.ndarray) -> np.ndarray:
    """A unit vector normal to v (3,)."""
    a = np.eye(3)[int(np.argmin(np.abs(v)))]
    n = np.cross(v, a)
    return n / np.linalg.norm(n)


def start_hypotheses(model, world_from_model: np.ndarray, theta_prev: np.ndarray, up_world: np.ndarray,
                     config: RecoveryConfig = RecoveryConfig()) -> tuple[tuple[str, np.ndarray], ...]:
    """The named start poses (D,) `recover` screens, "previous" first; a start equal to an earlier one
    (a chain already at rest or already symmetric) is left out."""
    theta_prev = model.clip(np.asarray(theta_prev, dtype=np.float64))
    out = [("previous", theta_prev)]

    def add(name: str, theta: np.ndarray) -> None:
        if not any(np.allclose(theta, t, rtol=0.0, atol=1e-9) for _, t in out):
            out.append((name, theta))

    for bone in config.limb_roots:
        if bone not in model.bone_names:
            log.debug("no limb chain %s in the model", bone)
            continue
        reset = theta_prev.copy()
        reset[chain_dofs(model, bone)] = 0.0
        add(f"reset:{bone}", reset)
        if config.mirror:
            mirrored = mirrored_chain(model, theta_prev, bone)
            if mirrored is not None:
                add(f"mirror:{bone}", mirrored)
        if config.directions:
            for k, t in enumerate(_DIRECTIONS):
                pointed = pointed_chain(model, theta_prev, bone, t)
                if pointed is not None:
                    add(f"point:{bone}:{k}", pointed)
    for deg in config.heading_offsets_deg:
        turned = turned_about_up(model, world_from_model, theta_prev, np.deg2rad(deg), up_world)
        if turned is not None:
            add(f"turn:{deg:+g}", turned)
    return tuple(out)


def recover(
    scene: Scene,
    theta_prev: np.ndarray,
    borders: Sequence,
    masks: Sequence[np.ndarray],
    config: RecoveryConfig = RecoveryConfig(),
    theta_last: np.ndarray | None = None,
    solver: SolverConfig | None = None,
) -> RecoveryResult:
    """Re-initialise one frame's pose from a neighbouring frame's pose with a wide search.

    Args:
        scene: the run's `Scene` (model, C cameras, placement, floor); hypotheses are screened, refined
            and scored with its solver mesh and its floor, as the tracker that judges the winner does.
        theta_prev: (D,) float64 the pose to start from (the last good frame's, or the lost estimate).
        borders: C `BorderMap`s of the frame's observed silhouettes (or None for a camera).
        masks: C (H, W) bool or uint8 observed silhouettes of the frame, full resolution.
        solver: the tracker's solver settings (robust loss, inner iterations, silhouette matching...;
            default `SolverConfig()`): the refinement uses them with its own rounds, raster scale and
            prior (`RecoveryConfig`).
        theta_last: (D,) float64 the last good frame's pose, where `theta_prev` is the lost estimate:
            refined too in the first pass ("last frame"), whatever its screening. In a fast motion it
            screens worst of all (it is a frame behind) while the lost estimate has gone wrong on the way.
    """
    model, cameras = scene.model, scene.cameras
    theta_prev = np.asarray(theta_prev, dtype=np.float64)
    if theta_prev.shape != (model.n_dofs,) or not np.all(np.isfinite(theta_prev)):
        raise InputError(f"theta_prev must be a finite ({model.n_dofs},) pose, got shape {theta_prev.shape}")
    if not (len(cameras) == len(borders) == len(masks)) or len(cameras) == 0:
        raise InputError(f"need one border and one mask per camera: {len(cameras)} cameras, "
                         f"{len(borders)} borders, {len(masks)} masks")
    for cam, m in zip(cameras, masks):
        if np.shape(m) != (cam.height, cam.width):
            raise InputError(f"mask of camera {cam.name} is {np.shape(m)}, expected ({cam.height}, {cam.width})")
    masks = [np.asarray(m) != 0 for m in masks]
    up = world_up(cameras, config.up_world)
    small = downsample_masks(masks, config.screen_scale)
    score_masks = downsample_masks(masks, config.score_scale)
    solver_cfg = dataclasses.replace(solver if solver is not None else SolverConfig(), outer_iterations=config.outer_iterations,
                                     raster_scale=config.raster_scale,
                                     prior_sigma_rotation=config.prior_sigma_rotation,
                                     prior_sigma_translation=config.prior_sigma_translation)
    best, candidates, names = None, [], []
    start_from = theta_prev
    extra = None
    if theta_last is not None:
        theta_last = np.asarray(theta_last, dtype=np.float64)
        if theta_last.shape != (model.n_dofs,) or not np.all(np.isfinite(theta_last)):
            raise InputError(f"theta_last must be a finite ({model.n_dofs},) pose, got shape {theta_last.shape}")
        extra = ("last frame", model.clip(theta_last))
    for _ in range(config.passes):
        prefix = "".join(f"{n} then " for n in names)
        found, tried = _search(scene, start_from, borders, small, score_masks, up, config, solver_cfg, prefix,
                               extra if not names else None)
        candidates.extend(tried)
        if best is not None and found.score >= best.score:
            break
        best = found
        names.append(found.name)
        start_from = found.theta
    candidates.sort(key=lambda c: (c.theta is None, c.pde if c.theta is not None else c.screen_pde))
    theta, pde = best.theta, best.pde
    name = names[-1]
    log.info("recovery: %s wins with PDE %.1f%% (%d hypotheses)", name, float(np.nanmean(pde)), len(candidates))
    return RecoveryResult(theta=theta, pde=pde, hypothesis=name, candidates=tuple(candidates))


@dataclass(frozen=True, eq=False)
class _Found:
    """A search pass's winner: its pooled score (percent), pose (D,) float64, per-camera PDE (C,) float64
    at the score scale, and the hypothesis' name."""

    score: float
    theta: np.ndarray
    pde: np.ndarray
    name: str


def _search(scene: Scene, theta_from, borders, small, score_masks, up, config, solver_cfg, prefix: str,
            extra: tuple[str, np.ndarray] | None = None):
    """One pass: screen the start hypotheses from theta_from, refine the best; (the `_Found` winner,
    candidates), the names prefixed with `prefix` (the earlier passes' winners). `extra` (name, theta) is
    one more start, always refined beside the first ("previous"), in place of the worst-screened one."""
    model, cameras, world_from_model = scene.model, scene.cameras, scene.world_from_model
    mesh, floor = scene.solve_mesh, scene.floor
    starts = [(prefix + n, th) for n, th in start_hypotheses(model, world_from_model, theta_from, up, config)]
    forced = [0]
    if extra is not None and not any(np.allclose(extra[1], th, rtol=0.0, atol=1e-9) for _, th in starts):
        starts.append(extra)
        forced.append(len(starts) - 1)
    screen = np.array([
        pooled_pde(render_views(model, th, world_from_model, cameras, scale=config.screen_scale,
                                mesh=mesh, with_contour=False, floor=floor), small)
        for _, th in starts
    ])
    order = forced + [int(i) for i in np.argsort(screen, kind="stable") if i not in forced]
    refine = order[: max(config.max_refined, len(forced))]

    def refined(i: int):
        th = starts[i][1]
        sol = solve_frame(model, cameras, world_from_model, th, Correspondences.empty(), borders, solver_cfg,
                          theta_prior=th, mesh=mesh, floor=floor)
        views = render_views(model, sol.theta, world_from_model, cameras, scale=config.score_scale,
                             mesh=mesh, with_contour=False, floor=floor)
        return sol.theta, views

    if config.workers > 1 and len(refine) > 1:
        with ThreadPoolExecutor(max_workers=min(config.workers, len(refine))) as pool:
            done = dict(zip(refine, pool.map(refined, refine)))
    else:
        done = {i: refined(i) for i in refine}
    candidates = []
    best = None
    for i, (name, th) in enumerate(starts):
        if i not in done:
            candidates.append(RecoveryCandidate(name, th, float(screen[i]), None, float("nan")))
            continue
        theta, views = done[i]
        score = pooled_pde(views, score_masks)
        candidates.append(RecoveryCandidate(name, th, float(screen[i]), theta, score))
        if best is None or score < best.score:
            best = _Found(score, theta, views_pde(views, score_masks), name)
    return best, candidates
