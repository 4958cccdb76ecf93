import numpy as np
import pytest

from skintrack.cues.border import BorderMap
from skintrack.evaluate.silhouette import pde
from skintrack.track.correspondence import Correspondences
from skintrack.track.matching import FlowMatchConfig, flow_correspondences, silhouette_correspondences
from skintrack.track.residuals import model_points_and_jacobian
from skintrack.track.solver import SolverConfig, solve_frame
from skintrack.track.views import RenderMesh, render_views
from tests.track.conftest import is_rotation_dof


@pytest.fixture(scope="module")
def mesh(builtin_model):
    return RenderMesh.of_model(builtin_model)


@pytest.mark.parametrize("mode", ["surface", "vertex"])
def test_flow_tracks_attach_to_the_surface_point_under_them(builtin_model, cameras, world_from_model, mesh,
                                                            rng, mode):
    m = builtin_model
    theta = np.zeros(m.n_dofs)
    views = render_views(m, theta, world_from_model, cameras, mesh=mesh)
    tracks = []
    for v in views:
        rows, cols = np.nonzero(v.mask())
        pick = rng.choice(len(rows), 200, replace=False)
        start = np.column_stack([cols[pick], rows[pick]]).astype(np.float64) + rng.uniform(-0.4, 0.4, (200, 2))
        tracks.append((start, start + 1.0))
    corr = flow_correspondences(views, tracks, FlowMatchConfig(mode=mode))
    assert len(corr) > 300
    pts, _ = model_points_and_jacobian(m, theta, corr)
    world = pts @ world_from_model[:3, :3].T + world_from_model[:3, 3]
    err = []
    for c, cam in enumerate(cameras):
        sel = corr.camera_ids == c
        err.append(np.linalg.norm(cam.project(world[sel]) - (corr.targets_px[sel] - 1.0), axis=1))
    err = np.concatenate(err)
    if mode == "surface":
        # Exact inside the triangle found at the start's pixel; clamped where the start lies just outside it.
        assert np.median(err) < 1e-6 and np.quantile(err, 0.95) < 0.3
    else:
        assert np.max(err) <= FlowMatchConfig().max_vertex_distance_px + 1e-9


def test_silhouettes_pull_a_shifted_model_back(builtin_model, cameras, world_from_model, mesh, rng):
    m = builtin_model
    rot = is_rotation_dof(m)
    theta_true = m.clip(rng.normal(0, 0.1, m.n_dofs) * rot)
    observed = [v.mask() for v in render_views(m, theta_true, world_from_model, cameras, mesh=mesh)]
    borders = [BorderMap.from_mask(o.astype(np.uint8) * 255) for o in observed]
    start = theta_true.copy()
    start[m.dof_names.index("root.tx")] += 0.04
    start[m.dof_names.index("root.tz")] -= 0.03
    corr = silhouette_correspondences(render_views(m, start, world_from_model, cameras, mesh=mesh), borders)
    assert np.all(np.bincount(corr.camera_ids, minlength=len(cameras)) > 100)

    def mean_pde(theta):
        views = render_views(m, theta, world_from_model, cameras, mesh=mesh)
        return float(np.mean([pde(o, v.mask()) for o, v in zip(observed, views)]))

    sol = solve_frame(m, cameras, world_from_model, start, Correspondences.empty(), borders,
                      SolverConfig(outer_iterations=8), mesh=mesh)
    assert mean_pde(start) > 15.0
    assert mean_pde(sol.theta) < 5.0
    joints = lambda t: m.pose(t).joints  # noqa: E731
    assert np.mean(np.linalg.norm(joints(sol.theta) - joints(theta_true), axis=1)) < 0.015


def test_contour_matches_follow_their_rules(rng):
    """Forward: the border map's nearest pixel, kept within the distance and normal-angle limits;
    reverse: each subsampled border pixel's nearest contour point (brute force), same limits."""
    import cv2

    from skintrack.track.matching import ContourPoints, SilhouetteMatchConfig, contour_matches

    mask = np.zeros((240, 320), np.uint8)
    cv2.circle(mask, (160, 120), 70, 255, -1)
    border = BorderMap.from_mask(mask)
    n = 400
    angle = rng.uniform(0, 2 * np.pi, n)
    radius = 70 + rng.uniform(-30, 30, n)
    uv = np.column_stack([160 + radius * np.cos(angle), 120 + radius * np.sin(angle)])
    normals = np.column_stack([np.cos(angle), np.sin(angle)])
    normals[: n // 4] *= -1.0  # a quarter face the wrong way
    uv[5] = np.nan  # behind the camera: never matched
    cams = np.where(np.arange(n) % 2 == 0, 0, 1)
    points = ContourPoints(np.arange(n, dtype=np.int64) + 1000, cams, normals)
    cfg = SilhouetteMatchConfig(max_distance_px=20.0, max_reverse_per_camera=50, border_offset_px=0.5)
    borders = [border, border]
    corr, rows = contour_matches(points, uv, borders, cfg)
    assert np.array_equal(corr.vertex_ids[:, 0], points.vertex_ids[rows])
    assert np.array_equal(corr.camera_ids, points.camera_ids[rows])

    cos_max = np.cos(np.deg2rad(cfg.max_normal_angle_deg))
    want_fw, want_rev = set(), set()
    for c in (0, 1):
        sel = np.flatnonzero(cams == c)
        # Forward: `BorderMap.match` is the rule's reference.
        idx, _, ok = border.match(uv[sel], normals[sel], cfg.max_distance_px, cos_max)
        for i, k in zip(sel[ok], idx[ok]):
            want_fw.add((c, i, tuple(border.points[k] + 0.5 * border.normals[k])))
        finite = sel[np.all(np.isfinite(uv[sel]), axis=1)]
        step = max(1, len(border.points) // cfg.max_reverse_per_camera)
        for p in range(0, len(border.points), step):
            d = np.linalg.norm(uv[finite] - border.points[p], axis=1)
            i = finite[np.argmin(d)]
            if d.min() <= cfg.max_distance_px and border.normals[p] @ normals[i] >= cos_max:
                want_rev.add((c, i, tuple(border.points[p] + 0.5 * border.normals[p])))
    got = [(int(c), int(i), tuple(t)) for c, i, t in zip(corr.camera_ids, rows, corr.targets_px)]
    n_fw = len(want_fw)
    assert set(got[:n_fw]) == want_fw and len(got[:n_fw]) == n_fw
    assert set(got[n_fw:]) == want_rev and len(got) - n_fw == len(want_rev)
    assert 50 < n_fw < n and len(want_rev) > 20
    assert 5 not in rows
    # The normals are the border pixels' own.
    k = border.nearest(corr.targets_px - 0.5 * corr.normals_px)[0]
    assert np.allclose(border.normals[k], corr.normals_px)


@pytest.mark.parametrize("max_distance", [3.0, 1e4])
def test_reverse_matches_are_the_brute_force_ones(rng, max_distance):
    """The reverse matches' grid lookup gives the brute force's nearest contour point (the first of
    equals), for a small distance limit (many cells) and a huge one (a single cell)."""
    import cv2

    from skintrack.track.matching import ContourPoints, SilhouetteMatchConfig, contour_matches

    mask = np.zeros((200, 260), np.uint8)
    cv2.ellipse(mask, (130, 100), (80, 50), 0, 0, 360, 255, -1)
    border = BorderMap.from_mask(mask)
    n = 300
    uv = np.column_stack([rng.uniform(30, 230, n), rng.uniform(30, 170, n)]).round(0)  # ties in distance
    uv[:10] = uv[10:20]  # duplicated points: the first index wins
    uv[25] = np.nan
    normals = rng.normal(size=(n, 2))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    points = ContourPoints(np.arange(n, dtype=np.int64), np.zeros(n, np.int64), normals)
    cfg = SilhouetteMatchConfig(max_distance_px=max_distance, max_normal_angle_deg=180.0, max_reverse_per_camera=80)
    corr, rows = contour_matches(points, uv, [border], cfg)
    idx, dist = border.nearest(uv)  # forward matches come first
    n_fw = int(np.sum((idx >= 0) & (dist <= max_distance)))
    step = max(1, len(border.points) // cfg.max_reverse_per_camera)
    want = []
    finite = np.flatnonzero(np.all(np.isfinite(uv), axis=1))
    for p in range(0, len(border.points), step):
        d2 = np.sum((uv[finite] - border.points[p]) ** 2, axis=1)
        i = finite[np.argmin(d2)]  # argmin: the first of equals
        if np.sqrt(d2.min()) <= max_distance:
            want.append(i)
    assert rows[n_fw:].tolist() == want and len(want) > 0


def test_reverse_matches_break_ties_as_the_brute_force():
    """Two contour points at the same distance from a border pixel, in different grid cells, the higher
    index in the cell looked at first: the lower index wins, as in a brute force over all points."""
    from skintrack.track.matching import ContourPoints, SilhouetteMatchConfig, contour_matches

    mask = np.zeros((40, 40), np.uint8)
    mask[19:22, 19:22] = 255  # a 3 x 3 square: 8 border pixels, (19, 20) among them
    border = BorderMap.from_mask(mask, normal_sigma_px=0.8)
    uv = np.array([[23.0, 20.0], [15.0, 20.0]])  # 4 px right and left of (19, 20): index 1 in the first cell
    points = ContourPoints(np.arange(2, dtype=np.int64), np.zeros(2, np.int64), np.zeros((2, 2)))
    cfg = SilhouetteMatchConfig(max_distance_px=4.5, max_normal_angle_deg=180.0)
    _, rows = contour_matches(points, uv, [border], cfg)
    idx, dist = border.nearest(uv)
    n_fw = int(np.sum((idx >= 0) & (dist <= 4.5)))
    want = []
    for p in border.points:
        d2 = np.sum((uv - p) ** 2, axis=1)
        if np.sqrt(d2.min()) <= 4.5:
            want.append(int(np.argmin(d2)))
    assert rows[n_fw:].tolist() == want
    assert any(np.array_equal(p, [19.0, 20.0]) for p in border.points)
