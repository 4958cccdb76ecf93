"""solve_frame's re-matching steps (`SolverConfig.rematches`)."""

import numpy as np
import pytest

from skintrack.cues.border import BorderMap
from skintrack.errors import InputError
from skintrack.evaluate.silhouette import pde
from skintrack.track.correspondence import Correspondences
from skintrack.track.solver import SolverConfig, solve_frame
from skintrack.track.views import render_views


def test_rematching_gets_closer_in_the_same_rounds(builtin_model, world_from_model, cameras):
    """From a start 4 cm and a few degrees off, two rounds with a re-matching step each end nearer the
    observed silhouettes and the true joints than two rounds without."""
    m = builtin_model
    truth = np.zeros(m.n_dofs)
    for name, value in (("upperarm01.L.abd", 0.5), ("upperleg01.R.flex", 0.4), ("spine03.twist", 0.2)):
        truth[m.dof_names.index(name)] = value
    masks = [v.mask() for v in render_views(m, truth, world_from_model, cameras)]
    borders = [BorderMap.from_mask(x) for x in masks]
    start = truth.copy()
    start[m.dof_names.index("root.tx")] += 0.04
    for name in ("upperarm01.L.abd", "upperleg01.R.flex", "spine03.twist"):
        start[m.dof_names.index(name)] -= 0.15

    def solved(rematches):
        cfg = SolverConfig(outer_iterations=2, rematches=rematches)
        theta = solve_frame(m, cameras, world_from_model, start, Correspondences.empty(), borders, cfg).theta
        views = render_views(m, theta, world_from_model, cameras, with_contour=False)
        err = np.linalg.norm(m.pose(theta).joints - m.pose(truth).joints, axis=1).mean()
        return np.mean([pde(o > 0, v.mask()) for o, v in zip(masks, views)]), err

    pde0, err0 = solved(0)
    pde1, err1 = solved(1)
    assert pde1 < 0.8 * pde0 and err1 < 0.8 * err0, (pde0, pde1, err0, err1)
    with pytest.raises(InputError, match="rematches"):
        SolverConfig(rematches=-1)
