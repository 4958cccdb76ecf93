"""The built-in procedural subject: structure, mesh quality, skin weights, UVs, and its DoF spec."""

from __future__ import annotations

import numpy as np
import pytest

from skintrack.errors import InputError
from skintrack.model import _builtin_mesh as mesh
from skintrack.model import _builtin_shape as shape
from skintrack.model import builtin
from skintrack.model.load import load_model
from skintrack.model.spec import read_spec

#: Field kernel vs its numpy reference (float64, same formulas).
FIELD_ATOL = 1e-12
#: Plausible body volume (m^3) of a 1.70 m adult.
VOLUME_RANGE = (0.06, 0.08)
#: Stature must match the request within this relative error.
HEIGHT_RTOL = 0.02
#: A coarse grid for the tests that build extra subjects (fast).
COARSE = 0.03


@pytest.fixture(scope="module")
def rig():
    return builtin.build_builtin_rig()


@pytest.fixture(scope="module")
def model():
    return load_model("builtin")


def _welded(rig) -> np.ndarray:
    """Triangles (T, 3) re-indexed so that UV-seam duplicates (same position) share one index."""
    _, inverse = np.unique(rig.vertices_rest, axis=0, return_inverse=True)
    return inverse.reshape(-1)[rig.triangles]


def _signed_volume(vertices: np.ndarray, triangles: np.ndarray) -> float:
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    return float(np.sum(np.einsum("ij,ij->i", a, np.cross(b, c))) / 6.0)


def _euler_characteristic(triangles: np.ndarray) -> int:
    e = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    n_edges = np.unique(e, axis=0).shape[0]
    return int(np.unique(triangles).size - n_edges + triangles.shape[0])


# ----- skeleton -----
def test_bones_are_the_tracked_bones_of_the_anny_spec(rig):
    assert rig.n_bones == 22
    from skintrack.model.load import papers_spec_path

    assert set(rig.bone_names) == set(read_spec(papers_spec_path("any.glb")).tracked_bones)


def test_parents_are_topological_and_anatomical(rig):
    parents = rig.parents
    assert parents.dtype == np.int64 and parents[0] == -1
    assert np.all(parents[1:] < np.arange(1, rig.n_bones)) and np.all(parents[1:] >= 0)
    parent = {n: (rig.bone_names[p] if p >= 0 else None) for n, p in zip(rig.bone_names, parents)}
    for s in ("L", "R"):
        assert parent[f"toe1-1.{s}"] == f"foot.{s}"
        assert parent[f"foot.{s}"] == f"lowerleg01.{s}"
        assert parent[f"lowerleg01.{s}"] == f"upperleg01.{s}"
        assert parent[f"upperleg01.{s}"] == "root"
        assert parent[f"wrist.{s}"] == f"lowerarm01.{s}"
        assert parent[f"lowerarm01.{s}"] == f"upperarm01.{s}"
        assert parent[f"upperarm01.{s}"] == f"clavicle.{s}"
        assert parent[f"clavicle.{s}"] == "spine01"
    assert [parent[b] for b in ("spine05", "spine03", "spine01", "neck01", "head")] == [
        "root", "spine05", "spine03", "spine01", "neck01"]


def test_bone_frames_are_rotations_with_y_towards_the_child(rig):
    m = rig.model_from_bone_rest
    r = m[:, :3, :3]
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    np.testing.assert_array_equal(m[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (rig.n_bones, 4)))
    heads = rig.joints_rest()
    for bone in builtin.SKELETON:
        if bone.frame == "root" or bone.tail not in rig.bone_names:
            continue
        b, c = rig.bone_index(bone.name), rig.bone_index(bone.tail)
        d = heads[c] - heads[b]
        np.testing.assert_allclose(r[b][:, 1], d / np.linalg.norm(d), atol=1e-12, err_msg=bone.name)


def test_left_is_plus_x_and_the_subject_faces_plus_z(rig):
    heads = rig.joints_rest()
    assert heads[rig.bone_index("upperarm01.L"), 0] > 0.1 > -0.1 > heads[rig.bone_index("upperarm01.R"), 0]
    assert heads[rig.bone_index("toe1-1.L"), 2] > heads[rig.bone_index("foot.L"), 2] + 0.05
    np.testing.assert_allclose(heads[rig.bone_index("root")], 0.0, atol=1e-12)
    np.testing.assert_allclose(heads[:, 0] + heads[_mirror_indices(rig), 0], 0.0, atol=1e-12)


def _mirror_indices(rig) -> np.ndarray:
    swap = {".L": ".R", ".R": ".L"}
    names = [n[:-2] + swap[n[-2:]] if n[-2:] in swap else n for n in rig.bone_names]
    return np.array([rig.bone_index(n) for n in names])


# ----- mesh -----
def test_array_shapes_and_ranges(rig):
    v, t = rig.vertices_rest, rig.triangles
    assert v.dtype == np.float64 and v.ndim == 2 and v.shape[1] == 3 and np.all(np.isfinite(v))
    assert 5000 <= rig.n_vertices <= 15000
    assert t.dtype == np.int64 and t.shape[1] == 3 and t.min() >= 0 and t.max() < rig.n_vertices
    assert np.all((t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 2] != t[:, 0]))
    assert rig.uvs.shape == (rig.n_vertices, 2) and np.all(np.isfinite(rig.uvs))
    assert rig.uvs.min() >= 0.0 and rig.uvs.max() <= 1.0
    assert rig.source == "builtin"


def test_mesh_is_closed_consistently_oriented_and_a_sphere(rig):
    tri = _welded(rig)
    same, reverse = mesh.edge_use_counts(tri)
    assert np.all(same == 1) and np.all(reverse == 1)
    assert _euler_characteristic(tri) == 2


def test_mesh_faces_outwards_with_a_human_volume(rig):
    volume = _signed_volume(rig.vertices_rest, rig.triangles)
    assert VOLUME_RANGE[0] < volume < VOLUME_RANGE[1]
    # Outward normals: at the top of the head and under the feet they point up and down.
    v, t = rig.vertices_rest, rig.triangles
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    centre_y = v[t].mean(axis=1)[:, 1]
    assert n[np.argmax(centre_y), 1] > 0 and n[np.argmin(centre_y), 1] < 0


def test_triangles_are_well_shaped(rig):
    v, t = rig.vertices_rest, rig.triangles
    edges = np.stack([np.linalg.norm(v[t[:, i]] - v[t[:, (i + 1) % 3]], axis=1) for i in range(3)], axis=1)
    area = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
    quality = 4.0 * np.sqrt(3.0) * area / np.sum(edges**2, axis=1)  # 1 for an equilateral triangle
    assert np.median(quality) > 0.7 and np.mean(quality < 0.1) < 0.01
    assert edges.max() < 4.0 * builtin.DEFAULT_RESOLUTION


@pytest.mark.parametrize("height", [1.50, 1.70, 1.95])
def test_height_matches_the_argument(height):
    r = builtin.build_builtin_rig(height, COARSE) if height != 1.70 else builtin.build_builtin_rig(height)
    y = r.vertices_rest[:, 1]
    assert abs((y.max() - y.min()) - height) <= HEIGHT_RTOL * height
    # Origin at the pelvis, feet on a floor about half the stature below it.
    assert -0.58 * height < y.min() < -0.48 * height


def test_build_is_deterministic():
    a = builtin._build.__wrapped__(1.70, COARSE)
    b = builtin._build.__wrapped__(1.70, COARSE)
    for name in ("vertices_rest", "triangles", "uvs", "skin_bones", "skin_weights", "model_from_bone_rest"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_result_is_cached_and_read_only(rig):
    assert builtin.build_builtin_rig() is rig
    with pytest.raises(ValueError):
        rig.vertices_rest[0, 0] = 1.0
    with pytest.raises(ValueError):
        rig.skin_weights[0, 0] = 0.5


@pytest.mark.parametrize("kwargs", [
    {"height": -1.0}, {"height": float("nan")}, {"height": "tall"}, {"height": 3.0},
    {"resolution": 0.0}, {"resolution": 0.2}, {"resolution": None},
])
def test_bad_arguments_raise_input_error(kwargs):
    with pytest.raises(InputError) as e:
        builtin.build_builtin_rig(**kwargs)
    assert "\n" not in str(e.value) and "builtin subject" in str(e.value)


def test_resolution_controls_the_vertex_count():
    coarse = builtin.build_builtin_rig(1.70, COARSE)
    fine = builtin.build_builtin_rig()
    ratio = fine.n_vertices / coarse.n_vertices
    assert 2.5 < ratio < 6.0  # about (0.03 / 0.015)^2


# ----- skin weights -----
def test_skin_weights_are_a_partition_of_unity(rig):
    w, b = rig.skin_weights, rig.skin_bones
    assert w.shape == b.shape == (rig.n_vertices, builtin.MAX_INFLUENCES)
    assert np.all(np.isfinite(w)) and w.min() >= 0.0
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
    assert b.dtype == np.int64 and b.min() >= 0 and b.max() < rig.n_bones
    assert np.all(np.diff(w, axis=1) <= 0.0)  # largest first


def test_seam_duplicates_share_weights(rig):
    _, first, inverse = np.unique(rig.vertices_rest, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    assert rig.n_vertices > first.size  # there are seams
    np.testing.assert_array_equal(rig.skin_weights, rig.skin_weights[first][inverse])
    np.testing.assert_array_equal(rig.skin_bones, rig.skin_bones[first][inverse])


def test_weights_follow_the_body_parts(rig):
    v, main = rig.vertices_rest, rig.skin_bones[:, 0]
    heads = rig.joints_rest()
    for s, sign in (("L", 1.0), ("R", -1.0)):
        hand = rig.bone_index(f"wrist.{s}")
        tip = v[np.argmax(sign * v[:, 0])]  # the outermost point is a finger tip
        assert main[np.argmax(sign * v[:, 0])] == hand, tip
        toe = v[:, 2] > heads[rig.bone_index(f"toe1-1.{s}"), 2] + 0.03
        toe &= np.sign(v[:, 0]) == sign
        assert np.all(main[toe] == rig.bone_index(f"toe1-1.{s}"))
        # The other leg barely influences this thigh at the crotch, where both meet, and not at all below.
        thigh = main == rig.bone_index(f"upperleg01.{s}")
        other = [rig.bone_index(f"{p}.{'R' if s == 'L' else 'L'}") for p in ("upperleg01", "lowerleg01")]
        from_other = np.sum(np.isin(rig.skin_bones, other) * rig.skin_weights, axis=1)
        assert from_other[thigh].max() < 0.1
        below_crotch = v[:, 1] < heads[rig.bone_index(f"upperleg01.{s}"), 1] - 0.15
        assert from_other[thigh & below_crotch].max() == 0.0
    assert main[np.argmax(v[:, 1])] == rig.bone_index("head")


# ----- building blocks -----
def test_compiled_field_matches_the_numpy_reference(rng):
    prims = shape.body_primitives()
    packed = shape.pack_primitives(prims)
    lo = np.min([p.bounds()[0] for p in prims], axis=0) - 0.05
    hi = np.max([p.bounds()[1] for p in prims], axis=0) + 0.05
    points = lo + (hi - lo) * rng.random((20000, 3))
    # Also points near the surface: the joints, jittered.
    j = np.array(list(shape.joint_positions().values()))
    near = (j[None] + 0.05 * rng.standard_normal((50, j.shape[0], 3))).reshape(-1, 3)
    points = np.concatenate([points, near])
    np.testing.assert_allclose(shape.field_at(packed, points), shape.evaluate_field(prims, points), atol=FIELD_ATOL)


def test_round_cone_sdf_on_known_points():
    a, b = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    pts = np.array([[0.5, 0.3, 0.0], [-0.5, 0.0, 0.0], [1.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    d = shape.round_cone_sdf(pts, a, b, 0.2, 0.2)
    np.testing.assert_allclose(d, [0.1, 0.3, 0.3, -0.2, -0.2], atol=1e-12)
    # A cone: radius 0.3 at a, 0.1 at b; the point above b's sphere top is on the surface.
    d = shape.round_cone_sdf(np.array([[1.0, 0.1, 0.0], [-0.3, 0.0, 0.0]]), a, b, 0.3, 0.1)
    assert abs(d[1]) < 1e-12 and -0.05 < d[0] < 0.01


def _sphere_field(n: int, radius: float, centre) -> tuple[np.ndarray, np.ndarray, float]:
    cell = 1.0 / n
    origin = np.full(3, -0.5)
    axes = [origin[i] + cell * np.arange(n + 1) for i in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    values = np.min([np.linalg.norm(g - c, axis=-1) - radius for c in centre], axis=0)
    return values, origin, cell


def test_surface_nets_of_a_sphere_is_closed_outward_and_accurate():
    values, origin, cell = _sphere_field(40, 0.3, [np.zeros(3)])
    v, t = mesh.surface_nets(values, origin, cell)
    same, reverse = mesh.edge_use_counts(t)
    assert np.all(same == 1) and np.all(reverse == 1) and _euler_characteristic(t) == 2
    volume = _signed_volume(v, t)
    assert abs(volume / (4.0 / 3.0 * np.pi * 0.3**3) - 1.0) < 0.03
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 0.3, atol=0.5 * cell)


def test_disambiguate_makes_touching_spheres_manifold():
    # Two spheres touching at a grid vertex-diagonal: the contact cell has two sheets.
    values, origin, cell = _sphere_field(20, 0.15, [np.full(3, -0.15 / np.sqrt(3.0)), np.full(3, 0.15 / np.sqrt(3.0))])
    fixed = mesh.disambiguate(values)
    inside = fixed < 0
    nx, ny, nz = inside.shape
    pattern = np.zeros((nx - 1, ny - 1, nz - 1), dtype=np.int64)
    for c, (i, j, k) in enumerate(mesh._CORNERS):
        pattern |= inside[i:nx - 1 + i, j:ny - 1 + j, k:nz - 1 + k].astype(np.int64) << c
    assert not mesh._AMBIGUOUS[pattern].any()
    assert np.sum(np.sign(fixed) != np.sign(values)) <= 8
    v, t = mesh.surface_nets(fixed, origin, cell)
    same, reverse = mesh.edge_use_counts(t)
    assert np.all(same == 1) and np.all(reverse == 1)


def test_ambiguity_table():
    table = mesh._AMBIGUOUS
    assert not table[0] and not table[255] and not table[1] and not table[0b11]  # one corner, one edge
    assert table[0b10000001]  # corners 0 and 7: the body diagonal
    assert table[0b1001]  # corners 0 and 3: a face diagonal
    assert table.sum() == np.sum(table[255 - np.arange(256)])  # symmetric under inside/outside swap


# ----- the BodyModel and its DoF spec -----
def test_load_model_builtin_has_46_dofs(model, rig):
    assert model.n_dofs == 46 and model.n_bones == 22 and model.merges == ()
    assert model.bone_names == rig.bone_names
    assert abs(model.subject_height() - 1.70) < HEIGHT_RTOL * 1.70
    pose = model.pose(np.zeros(model.n_dofs))
    np.testing.assert_allclose(pose.vertices, rig.vertices_rest, atol=1e-12)


def _joint_motion(model, dof: str, degrees: float, bone: str) -> np.ndarray:
    theta = np.zeros(model.n_dofs)
    rest = model.pose(theta).joints[model.bone_names.index(bone)]
    theta[model.dof_names.index(dof)] = np.radians(degrees)
    return model.pose(theta).joints[model.bone_names.index(bone)] - rest


@pytest.mark.parametrize("side, lateral", [("L", 1.0), ("R", -1.0)])
def test_hinges_bend_the_right_way(model, side, lateral):
    ankle = _joint_motion(model, f"lowerleg01.{side}.flex", 60.0, f"foot.{side}")
    assert ankle[2] < -0.25 and ankle[1] > 0.1  # knee: the ankle goes backwards and up
    wrist = _joint_motion(model, f"lowerarm01.{side}.flex", 60.0, f"wrist.{side}")
    assert wrist[2] > 0.15  # elbow: the wrist comes forward
    knee = _joint_motion(model, f"upperleg01.{side}.flex", 45.0, f"lowerleg01.{side}")
    assert knee[2] > 0.2  # hip flexion: the knee comes forward
    knee = _joint_motion(model, f"upperleg01.{side}.abd", 30.0, f"lowerleg01.{side}")
    assert lateral * knee[0] > 0.15  # hip abduction: the knee goes outwards
    elbow = _joint_motion(model, f"upperarm01.{side}.abd", 30.0, f"lowerarm01.{side}")
    assert elbow[1] > 0.1 and lateral * elbow[0] > 0.0  # shoulder abduction raises the arm sideways
    elbow = _joint_motion(model, f"upperarm01.{side}.flex", 45.0, f"lowerarm01.{side}")
    assert elbow[2] > 0.15
    toe = _joint_motion(model, f"foot.{side}.dorsi", 20.0, f"toe1-1.{side}")
    assert toe[1] > 0.03  # dorsiflexion lifts the toes
    shoulder = _joint_motion(model, f"clavicle.{side}.elev", 20.0, f"upperarm01.{side}")
    assert shoulder[1] > 0.03
    lo, hi = (model.lower[model.dof_names.index(f"lowerleg01.{side}.flex")],
              model.upper[model.dof_names.index(f"lowerleg01.{side}.flex")])
    assert -0.1 < lo <= 0.0 and hi > np.radians(120)


def test_trunk_dofs_move_the_head_as_named(model):
    assert _joint_motion(model, "spine03.flex", 20.0, "head")[2] > 0.1  # bend forward
    assert _joint_motion(model, "spine03.lbend", 20.0, "head")[0] > 0.1  # bend to the left (+x)
    assert _joint_motion(model, "spine03.twist", 20.0, "upperarm01.L")[2] < -0.03  # left shoulder goes back


def test_bending_the_knee_deforms_smoothly(model, rig):
    theta = np.zeros(model.n_dofs)
    theta[model.dof_names.index("lowerleg01.L.flex")] = np.radians(90.0)
    posed = model.pose(theta).vertices
    tri = rig.triangles
    rest_len = np.linalg.norm(rig.vertices_rest[tri[:, 0]] - rig.vertices_rest[tri[:, 1]], axis=1)
    posed_len = np.linalg.norm(posed[tri[:, 0]] - posed[tri[:, 1]], axis=1)
    ratio = posed_len / rest_len
    assert ratio.max() < 2.5 and ratio.min() > 0.2  # no torn or collapsed edges
    # Still closed and outward: the volume changes by a few percent at most.
    assert abs(_signed_volume(posed, tri) / _signed_volume(rig.vertices_rest, tri) - 1.0) < 0.03
