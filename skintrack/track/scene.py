"""The scene a run tracks in: the model, the cameras it uses, the placement, the meshes and the floor.

Built once per run (`Scene.of_take`) and handed as a unit to every stage that renders or solves:
the frame step, the recovery search, the shape check. Its two meshes: `mesh`, the model's own,
renders the views the PDE and the flow are measured on; `solve_mesh` (decimated, or the same) is
what the solver renders in its silhouette rounds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from skintrack.errors import InputError
from skintrack.track.floor import FloorOccluder
from skintrack.track.views import ModelView, RenderMesh, render_views


def camera_indices(take, names: Sequence[str]) -> list[int]:
    """Indices into take.cameras of the cameras named (all of them when `names` is empty)."""
    have = take.camera_names
    if not names:
        return list(range(len(have)))
    missing = [c for c in names if c not in have]
    if missing:
        raise InputError(f"no camera named {', '.join(missing)} (the take has {', '.join(have)})", take.path)
    return [have.index(c) for c in names]


@dataclass(frozen=True, eq=False)
class Scene:
    """What a run renders and solves against.

    Attributes:
        model: the `BodyModel` (as reshaped by a shape fit, if any).
        cameras: the cameras tracked with (`camera_ids` of the take's, in that order).
        camera_ids: their indices in the take.
        world_from_model: (4, 4) float64 the model frame's placement in the world.
        mesh: the model's whole `RenderMesh` (PDE, flow); solve_mesh: the one the solver renders.
        floor: the `FloorOccluder` hiding what is below the studio floor, or None.
    """

    model: object
    cameras: tuple
    camera_ids: tuple[int, ...]
    world_from_model: np.ndarray
    mesh: RenderMesh
    solve_mesh: RenderMesh
    floor: FloorOccluder | None

    @classmethod
    def of_take(cls, take, model, world_from_model: np.ndarray, camera_names: Sequence[str] = (),
                render_vertices: int | None = None, floor_height: float | None = None) -> Scene:
        """The scene of `take`'s cameras named (all when empty), the model placed by world_from_model
        (4, 4); the solver's mesh decimated to `render_vertices` (None: the whole mesh); a floor at
        `floor_height` metres along world +Z (None: no floor)."""
        ids = tuple(camera_indices(take, camera_names))
        cameras = tuple(take.cameras[i] for i in ids)
        return cls.of_cameras(model, cameras, world_from_model, render_vertices, floor_height, ids)

    @classmethod
    def of_cameras(cls, model, cameras: Sequence, world_from_model: np.ndarray, render_vertices: int | None = None,
                   floor_height: float | None = None, camera_ids: Sequence[int] | None = None) -> Scene:
        """The scene of the cameras given (see `of_take`)."""
        mesh = RenderMesh.of_model(model)
        solve_mesh = mesh if render_vertices is None else RenderMesh.of_model(model, render_vertices)
        floor = None if floor_height is None else FloorOccluder(cameras, floor_height)
        ids = tuple(range(len(cameras))) if camera_ids is None else tuple(camera_ids)
        return cls(model, tuple(cameras), ids, np.asarray(world_from_model, dtype=np.float64), mesh, solve_mesh,
                   floor)

    def views(self, theta: np.ndarray, scale: float = 1.0) -> tuple[ModelView, ...]:
        """The whole mesh posed at theta (D,) rendered in every camera at `scale`, behind the floor, without
        contours: what the PDE is measured on and the next frame's flow is attached to."""
        return render_views(self.model, theta, self.world_from_model, self.cameras, scale=scale, mesh=self.mesh,
                            floor=self.floor, with_contour=False)

    def joints_world(self, theta: np.ndarray) -> np.ndarray:
        """(B, 3) float64 the bone heads at theta (D,), world frame."""
        heads = self.model.bone_transforms(theta)[0][:, :3, 3]
        return heads @ self.world_from_model[:3, :3].T + self.world_from_model[:3, 3]
