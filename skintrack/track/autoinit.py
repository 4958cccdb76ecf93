"""Automatic initialisation: place the rest-pose model in the studio from one frame's silhouettes.

The subject stands in the model's rest pose somewhere in the capture volume, facing any direction.
`auto_initialise` finds `world_from_model` (what init.json holds) in three steps:

1. Position: a conservative visual hull of the observed masks on a voxel grid over the volume the
   cameras look at, coarse then fine around its largest connected component. A voxel stays when at
   least two cameras see it and, in every camera that sees it, the disc it projects to touches the
   silhouette (distance transform of the mask against the voxel's projected radius). The hull's centroid gives the horizontal position, its
   highest point less the model's height the floor under the feet (below the soles a hull seen by
   cameras looking down runs on in a wedge under each footprint).
2. Heading: the model, upright (its `up_axis` onto the world's up) with its soles on that floor and
   its centroid over the hull's, is rendered at a low resolution for `n_headings` headings about the
   vertical and scored by the pooled PDE against the masks; the best headings of distinct basins are
   kept (non-maximum suppression over neighbouring headings).
3. Refinement: each kept candidate is refined by the tracker's `solve_frame` on silhouettes only, with
   the root's six DoFs free and every other DoF held at the rest pose; the refined root motion is folded
   into `world_from_model` (the model then stands in its rest pose, theta = 0, as with init.json), and
   the candidate with the lowest full-resolution PDE wins.

World up is +Z by default (skintrack's takes); `AutoInitConfig(up_world=None)` derives it from the
calibration as the mean of the cameras' image-up directions (-Y camera axes) in the world.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
from scipy import ndimage

from skintrack.conventions import WORLD_UP
from skintrack.cues.border import BorderMap
from skintrack.cues.hull import DistanceMap, carve, voxel_grid
from skintrack.errors import InputError
from skintrack.geometry.so3 import rotation_about, rotation_between
from skintrack.track.correspondence import Correspondences
from skintrack.track.solver import SolverConfig, solve_frame
from skintrack.track.views import RenderMesh, pooled_pde, render_views, views_pde

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AutoInitConfig:
    """How the placement is searched."""

    #: World up (3,), or None to derive it from the cameras (mean of their image-up directions).
    up_world: tuple[float, float, float] | None = WORLD_UP
    #: Voxel edge of the coarse visual hull (metres). Lower: finer, slower.
    hull_voxel_m: float = 0.08
    #: Voxel edge of the fine visual hull (metres).
    hull_fine_voxel_m: float = 0.025
    #: The coarse grid spans the cameras' centres and their optical axes up to this distance (metres)...
    hull_reach_m: float = 6.0
    #: ...and from this far below the lowest camera up to the highest one (metres).
    hull_depth_m: float = 3.0
    #: Cameras that must see a voxel (it projects into their image) for it to be kept...
    hull_min_views: int = 2
    #: ...and how many of those may see it outside their silhouette (robustness to a bad mask).
    hull_max_misses: int = 0
    #: Largest number of voxels of the coarse grid (its voxels are enlarged to stay below).
    hull_max_voxels: int = 2_000_000
    #: Headings tried about the vertical (evenly over 360 degrees).
    n_headings: int = 16
    #: Raster scale (relative to the images) of the heading search.
    search_scale: float = 0.25
    #: Candidates of distinct heading basins refined with the solver.
    keep_best: int = 4
    #: Headings closer than this to a better kept one are suppressed (degrees).
    suppress_deg: float = 30.0
    #: Outer rounds of each candidate's refinement.
    refine_rounds: int = 12
    #: Raster scale (relative to the images) of that refinement.
    refine_raster_scale: float = 0.5
    #: Temporal-prior sigma of the refinement per rotation DoF (radians; wide: the start is only a guess).
    prior_sigma_rotation: float = 2.0
    #: The same per translation DoF (metres).
    prior_sigma_translation: float = 1.0
    #: Raster scale at which the refined candidates' PDE is compared (1.0 = full resolution).
    score_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.hull_voxel_m <= 0 or self.hull_fine_voxel_m <= 0:
            raise InputError("hull voxel sizes must be > 0")
        if self.n_headings < 1 or self.keep_best < 1 or self.refine_rounds < 1:
            raise InputError("n_headings, keep_best and refine_rounds must be >= 1")
        for name in ("search_scale", "refine_raster_scale", "score_scale"):
            s = getattr(self, name)
            if not 0.0 < s <= 1.0:
                raise InputError(f"{name} must lie in (0, 1], got {s}")
        if self.hull_min_views < 1 or self.hull_max_misses < 0:
            raise InputError(f"hull_min_views must be >= 1 and hull_max_misses >= 0, got "
                             f"{self.hull_min_views} and {self.hull_max_misses}")


@dataclass(frozen=True, eq=False)
class HeadingCandidate:
    """One refined heading hypothesis.

    Attributes:
        heading_deg: start heading about world up (degrees, relative to the model's canonical upright).
        search_pde: pooled PDE (percent) of the start at the search resolution.
        pde: pooled PDE (percent) after refinement, at `score_scale`.
        world_from_model: (4, 4) float64 refined placement (rest pose).
    """

    heading_deg: float
    search_pde: float
    pde: float
    world_from_model: np.ndarray


@dataclass(frozen=True, eq=False)
class AutoInit:
    """An automatic placement of the rest-pose model at the first frame.

    Attributes:
        world_from_model: (4, 4) float64 rigid transform, model frame -> world frame, metres.
        theta: (D,) float64 pose at that placement (the rest pose, zeros).
        pde: (C,) float64 per-camera PDE (percent) of the placement, at `score_scale`.
        candidates: the refined hypotheses, best first.
        headings_tried: number of headings scored in the search.
        hull_centroid_world: (3,) float64 centroid of the fine visual hull, world frame.
        floor_height: estimated floor under the feet along `up_world` (metres): the hull's top less
            the model's rest height.
        up_world: (3,) float64 unit world up used.
    """

    world_from_model: np.ndarray
    theta: np.ndarray
    pde: np.ndarray
    candidates: tuple[HeadingCandidate, ...]
    headings_tried: int
    hull_centroid_world: np.ndarray
    floor_height: float
    up_world: np.ndarray

    @property
    def mean_pde(self) -> float:
        return float(np.nanmean(self.pde))


@dataclass(frozen=True, eq=False)
class VisualHull:
    """Kept voxel centres of a visual hull.

    Attributes:
        points_world: (N, 3) float64 voxel centres, world frame.
        voxel_m: voxel edge (metres).
    """

    points_world: np.ndarray
    voxel_m: float


# ----- geometry helpers -----

def world_up(cameras: Sequence, up_world: Sequence[float] | None = WORLD_UP) -> np.ndarray:
    """(3,) unit world up: `up_world` normalised, or the mean of the cameras' image-up directions."""
    if up_world is not None:
        u = np.asarray(up_world, dtype=np.float64)
        n = float(np.linalg.norm(u))
        if u.shape != (3,) or not np.isfinite(n) or n < 1e-9:
            raise InputError(f"up_world must be a non-zero 3-vector, got {up_world}")
        return u / n
    # Camera -Y (image up) in the world: minus the second row of R_cam_from_world.
    ups = np.array([-np.asarray(c.cam_from_world)[1, :3] for c in cameras])
    u = ups.sum(axis=0)
    n = float(np.linalg.norm(u))
    if n < 1e-6:
        raise InputError("the cameras' image-up directions cancel out: give up_world explicitly")
    return u / n


def _horizontal_basis(up: np.ndarray) -> np.ndarray:
    """(3, 3) rows e1, e2, up: an orthonormal basis with up last."""
    e1 = np.cross(up, np.eye(3)[int(np.argmin(np.abs(up)))])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    return np.stack([e1, e2, up])


# ----- masks and scores -----

def _check_masks(cameras: Sequence, masks: Sequence[np.ndarray]) -> list[np.ndarray]:
    if len(masks) != len(cameras) or len(cameras) == 0:
        raise InputError(f"need one mask per camera: {len(masks)} masks for {len(cameras)} cameras")
    out = []
    for cam, m in zip(cameras, masks):
        m = np.asarray(m)
        if m.shape != (cam.height, cam.width):
            raise InputError(f"mask of camera {cam.name} is {m.shape}, expected ({cam.height}, {cam.width})")
        out.append(m != 0)
    if not any(m.any() for m in out):
        raise InputError("every observed silhouette is empty: nobody to place")
    return out


def downsample_masks(masks: Sequence[np.ndarray], scale: float) -> list[np.ndarray]:
    """Masks (H, W) bool at `scale` x their size, the size `render_views` rasterises at (area average > 1/2)."""
    out = []
    for m in masks:
        h, w = m.shape
        sw, sh = max(1, int(round(w * scale))), max(1, int(round(h * scale)))
        if (sh, sw) == m.shape:
            out.append(np.asarray(m, dtype=bool))
            continue
        small = cv2.resize(m.astype(np.float32), (sw, sh), interpolation=cv2.INTER_AREA)
        out.append(small > 0.5)
    return out


# ----- visual hull -----

def _largest_component(keep: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    grid = keep.reshape(shape)
    labels, n = ndimage.label(grid, structure=np.ones((3, 3, 3), dtype=bool))
    if n == 0:
        return np.zeros_like(keep)
    sizes = np.bincount(labels.ravel())[1:]
    return (labels == (int(np.argmax(sizes)) + 1)).ravel()


def visual_hull(cameras: Sequence, masks: Sequence[np.ndarray], config: AutoInitConfig = AutoInitConfig(),
                up: np.ndarray | None = None) -> VisualHull:
    """The largest connected component of the conservative visual hull of `masks`, coarse then fine.

    Args:
        cameras: C cameras; masks: C (H, W) bool observed silhouettes, full resolution.
        up: (3,) unit world up (default from `config`).
    """
    masks = _check_masks(cameras, masks)
    up = world_up(cameras, config.up_world) if up is None else up
    basis = _horizontal_basis(up)
    min_views = config.hull_min_views
    if min_views > len(cameras):
        raise InputError(f"hull_min_views {min_views} exceeds the {len(cameras)} cameras")
    dist_out = [DistanceMap.of_mask(m) for m in masks]
    centres = np.array([c.center_world for c in cameras])
    axes = np.array([np.asarray(c.cam_from_world)[2, :3] for c in cameras])
    reach = np.linspace(0.0, config.hull_reach_m, 7)
    pts = (centres[:, None, :] + reach[None, :, None] * axes[:, None, :]).reshape(-1, 3) @ basis.T
    cam_h = centres @ up
    lo = np.array([pts[:, 0].min(), pts[:, 1].min(), cam_h.min() - config.hull_depth_m])
    hi = np.array([pts[:, 0].max(), pts[:, 1].max(), cam_h.max()])
    step = config.hull_voxel_m
    volume = float(np.prod(hi - lo))
    if volume / step**3 > config.hull_max_voxels:
        step = (volume / config.hull_max_voxels) ** (1.0 / 3.0)
    points, shape = voxel_grid(lo, hi, step, basis)
    keep = carve(points, cameras, dist_out, 0.5 * np.sqrt(3.0) * step, min_views, config.hull_max_misses)
    keep = _largest_component(keep, shape)
    if not keep.any():
        raise InputError("the silhouettes have no common volume: is the subject seen by every camera?")
    local = points[keep] @ basis.T
    flo = local.min(axis=0) - 1.5 * step
    fhi = local.max(axis=0) + 1.5 * step
    fine, fshape = voxel_grid(flo, fhi, config.hull_fine_voxel_m, basis)
    fkeep = carve(fine, cameras, dist_out, 0.5 * np.sqrt(3.0) * config.hull_fine_voxel_m, min_views,
                  config.hull_max_misses)
    fkeep = _largest_component(fkeep, fshape)
    if not fkeep.any():
        return VisualHull(points[keep], step)
    return VisualHull(fine[fkeep], config.hull_fine_voxel_m)


# ----- model placement -----

def _root_bone(model) -> int:
    roots = np.flatnonzero(np.asarray(model.parents) < 0)
    if len(roots) != 1:
        raise InputError(f"automatic placement needs a model with one root bone, this one has {len(roots)}")
    root = int(roots[0])
    kinds = {d.kind for d in model.dofs if d.bone == root}
    if kinds != {"rot", "trans"}:
        raise InputError("automatic placement needs the root bone to carry rotation and translation DoFs")
    return root


def rigid_model(model):
    """`model` with every DoF outside its root bone fixed at 0 (limits [0, 0])."""
    root = _root_bone(model)
    dofs = tuple(d if d.bone == root else dataclasses.replace(d, lower=0.0, upper=0.0) for d in model.dofs)
    return dataclasses.replace(model, dofs=dofs)


def fold_root(model, world_from_model: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """world_from_model (4, 4) that shows the rest pose where `theta` (only its root DoFs non-zero) shows
    the model: world_from_model @ model_from_root(theta) @ inv(model_from_root(0))."""
    root = _root_bone(model)
    posed = model.bone_transforms(theta)[0][root]
    rest = model.bone_transforms(np.zeros(model.n_dofs))[0][root]
    return np.asarray(world_from_model, dtype=np.float64) @ posed @ np.linalg.inv(rest)


def upright_placement(model, up: np.ndarray, heading: float, centroid_world: np.ndarray,
                      floor_height: float) -> np.ndarray:
    """world_from_model (4, 4): model up onto `up`, turned by `heading` radians about it, the rest mesh's
    soles at `floor_height` and its vertex centroid over `centroid_world` (3,)."""
    R = rotation_about(up, heading) @ rotation_between(np.asarray(model.up_axis, dtype=np.float64), up)
    verts = model.rig.vertices_rest
    sole = float((verts @ np.asarray(model.up_axis)).min())
    c_world = R @ verts.mean(axis=0)
    t = centroid_world - c_world
    t = t - (t @ up) * up + (floor_height - sole) * up
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = t
    return M


def _suppressed(order: np.ndarray, headings: np.ndarray, keep: int, suppress: float) -> list[int]:
    chosen: list[int] = []
    for i in order:
        d = [abs((headings[i] - headings[j] + np.pi) % (2.0 * np.pi) - np.pi) for j in chosen]
        if all(x >= suppress - 1e-9 for x in d):
            chosen.append(int(i))
        if len(chosen) == keep:
            break
    return chosen


def auto_initialise(model, cameras: Sequence, masks: Sequence[np.ndarray],
                    config: AutoInitConfig = AutoInitConfig(), solver: SolverConfig | None = None) -> AutoInit:
    """Place the rest-pose `model` where the silhouettes `masks` show the subject.

    Args:
        model: `BodyModel` (one root bone with rotation and translation DoFs).
        cameras: C cameras of the take (full resolution of the masks).
        masks: C (H, W) bool or uint8 observed silhouettes of one frame (nonzero = subject).
        config: search settings.
        solver: the run's solver settings (robust loss, LM iterations, silhouette matching; default
            `SolverConfig()`): the refinement uses them with the placement's rounds, raster scale and prior.

    Returns:
        `AutoInit` with world_from_model (4, 4), theta (D,) zeros, per-camera PDE and the candidates.
    """
    masks = _check_masks(cameras, masks)
    up = world_up(cameras, config.up_world)
    hull = visual_hull(cameras, masks, config, up)
    centroid = hull.points_world.mean(axis=0)
    # Cameras look down at the feet, so the hull runs on below the soles (a wedge under each
    # footprint); above the head it is tight. The floor is the hull's top less the model's height.
    heights = model.rig.vertices_rest @ np.asarray(model.up_axis, dtype=np.float64)
    floor = float((hull.points_world @ up).max() + 0.5 * hull.voxel_m - (heights.max() - heights.min()))
    log.debug("visual hull: %d voxels, centroid %s, floor %.3f", len(hull.points_world), centroid.round(3), floor)
    mesh = RenderMesh.of_model(model)
    zeros = np.zeros(model.n_dofs)
    small = downsample_masks(masks, config.search_scale)
    headings = 2.0 * np.pi * np.arange(config.n_headings) / config.n_headings
    starts = [upright_placement(model, up, h, centroid, floor) for h in headings]
    scores = np.array([
        pooled_pde(render_views(model, zeros, W, cameras, scale=config.search_scale, mesh=mesh, with_contour=False),
                   small)
        for W in starts
    ])
    kept = _suppressed(np.argsort(scores, kind="stable"), headings, config.keep_best, np.deg2rad(config.suppress_deg))
    rigid = rigid_model(model)
    borders = [BorderMap.from_mask(m) for m in masks]
    # The run's solver settings (robust loss, LM iterations, matching) with the placement's own rounds,
    # raster scale and prior.
    solver_cfg = dataclasses.replace(solver if solver is not None else SolverConfig(),
                                     outer_iterations=config.refine_rounds, raster_scale=config.refine_raster_scale,
                                     prior_sigma_rotation=config.prior_sigma_rotation,
                                     prior_sigma_translation=config.prior_sigma_translation)
    score_masks = downsample_masks(masks, config.score_scale)
    candidates = []
    for i in kept:
        sol = solve_frame(rigid, cameras, starts[i], zeros, Correspondences.empty(), borders, solver_cfg,
                          mesh=mesh)
        W = fold_root(model, starts[i], sol.theta)
        views = render_views(model, zeros, W, cameras, scale=config.score_scale, mesh=mesh, with_contour=False)
        candidates.append((HeadingCandidate(float(np.rad2deg(headings[i])), float(scores[i]),
                                            pooled_pde(views, score_masks), W), views_pde(views, score_masks)))
    candidates.sort(key=lambda c: c[0].pde)
    best, best_pde = candidates[0]
    log.info("automatic placement: heading %.0f deg start, PDE %.1f%% (%d candidates of %d headings)",
             best.heading_deg, best.pde, len(candidates), config.n_headings)
    return AutoInit(
        world_from_model=best.world_from_model,
        theta=zeros,
        pde=best_pde,
        candidates=tuple(c for c, _ in candidates),
        headings_tried=config.n_headings,
        hull_centroid_world=centroid,
        floor_height=floor,
        up_world=up,
    )


def auto_initialise_take(take, model, config: AutoInitConfig = AutoInitConfig(), frame: int = 0,
                         cue_config=None, solver: SolverConfig | None = None) -> AutoInit:
    """`auto_initialise` on the silhouettes the cue extractor finds in `frame` of an opened take
    (`solver`: the run's solver settings, as in `auto_initialise`)."""
    from skintrack.cues.extract import CueConfig
    from skintrack.cues.from_take import cues_at_frame

    _, cues = cues_at_frame(take, frame, cue_config if cue_config is not None else CueConfig())
    return auto_initialise(model, list(take.cameras), [c.mask for c in cues.cameras], config, solver=solver)
