import numpy as np
import pytest

from skintrack.model import skinning
from skintrack.model.body import BodyModel
from skintrack.model.load import load_model
from tests.conftest import shared_path
from tests.model import synthetic
from tests.tolerances import FD_STEP, JACOBIAN_RTOL, relative_error

MODELS = {"anny_neutral.glb": 1.626, "anny_female_short.glb": 1.533}


@pytest.fixture(scope="module")
def synth_model():
    rng = np.random.default_rng(7)
    return BodyModel.from_rig(synthetic.random_rig(rng), synthetic.spec())


@pytest.fixture(scope="module", params=list(MODELS))
def anny(request):
    return request.param, load_model(shared_path("models", request.param))


def _three_axis_bones(model):
    out = []
    for b in range(model.n_bones):
        js = [j for j, d in enumerate(model.dofs) if d.bone == b and d.kind == "rot"]
        if len(js) == 3:
            out.append(js)
    return out


def _test_poses(model, rng):
    D = model.n_dofs
    poses = {"zero": np.zeros(D), "random": rng.uniform(-1.2, 1.2, D), "tiny": rng.normal(size=D) * 1e-7}
    small = rng.uniform(-1.0, 1.0, D)
    near_pi = small.copy()
    crossing = small.copy()
    for js in _three_axis_bones(model):
        axes = np.array([model.dofs[j].axis for j in js])
        # theta such that omega = sum theta_r a_r has a chosen length (axes may be non-orthogonal)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        near_pi[js] = np.linalg.solve(axes.T, u * (np.pi - 1e-6))
        crossing[js] = np.linalg.solve(axes.T, u * 1e-4)  # the so3 series / closed-form switch
    poses["near_pi"] = near_pi
    poses["small_angle_switch"] = crossing
    return poses


def _fd_vertices(model, theta, ids):
    J = np.zeros((len(ids), 3, model.n_dofs))
    for j in range(model.n_dofs):
        e = np.zeros(model.n_dofs)
        e[j] = FD_STEP
        J[:, :, j] = (model.pose(theta + e).vertices[ids] - model.pose(theta - e).vertices[ids]) / (2 * FD_STEP)
    return J


def _fd_joints(model, theta):
    J = np.zeros((model.n_bones, 3, model.n_dofs))
    for j in range(model.n_dofs):
        e = np.zeros(model.n_dofs)
        e[j] = FD_STEP
        J[:, :, j] = (model.pose(theta + e).joints - model.pose(theta - e).joints) / (2 * FD_STEP)
    return J


@pytest.mark.parametrize("which", ["zero", "random", "tiny", "near_pi", "small_angle_switch"])
def test_synthetic_jacobians_match_finite_differences(synth_model, which):
    rng = np.random.default_rng(11)
    theta = _test_poses(synth_model, rng)[which]
    ids = np.arange(synth_model.n_vertices)
    v, J = synth_model.vertices_and_jacobian(theta, ids)
    np.testing.assert_allclose(v, synth_model.pose(theta).vertices, atol=1e-12)
    assert relative_error(J, _fd_vertices(synth_model, theta, ids)) < JACOBIAN_RTOL
    joints, JJ = synth_model.joints_and_jacobian(theta)
    np.testing.assert_allclose(joints, synth_model.pose(theta).joints, atol=1e-12)
    assert relative_error(JJ, _fd_joints(synth_model, theta)) < JACOBIAN_RTOL


@pytest.mark.parametrize("which", ["zero", "random", "tiny", "near_pi", "small_angle_switch"])
def test_row_jacobian_matches_finite_differences(synth_model, which):
    """rows . d(surface point)/d theta, contracted in the kernel, against central differences."""
    rng = np.random.default_rng(12)
    theta = _test_poses(synth_model, rng)[which]
    n = 40
    ids = rng.integers(0, synth_model.n_vertices, size=(n, 3))
    bary = rng.dirichlet([1.0, 1.0, 1.0], size=n)
    bary[:5] = [1.0, 0.0, 0.0]  # some points at vertices
    rows = rng.normal(size=(n, 2, 3))
    J = synth_model.row_jacobian(theta, ids, bary, rows)
    fd_points = np.einsum("nm,nmkd->nkd", bary, _fd_vertices(synth_model, theta, ids.ravel()).reshape(n, 3, 3, -1))
    assert relative_error(J, np.einsum("npk,nkd->npd", rows, fd_points)) < JACOBIAN_RTOL
    one = synth_model.row_jacobian(theta, ids[:, :1], np.ones((n, 1)), rows[:, :1])
    _, Jv = synth_model.vertices_and_jacobian(theta, ids[:, 0])
    np.testing.assert_allclose(one, np.einsum("npk,nkd->npd", rows[:, :1], Jv), atol=1e-12)


def test_translation_dof_on_child_bone_moves_subtree(synth_model):
    """arm.slide: a parent-frame translation; at zero pose it moves the arm's subtree along its model axis."""
    j = synth_model.dof_names.index("arm.slide")
    joints, J = synth_model.joints_and_jacobian(np.zeros(synth_model.n_dofs))
    axis_model = np.array([0.2, 1.0, 0.1]) / np.linalg.norm([0.2, 1.0, 0.1])
    for name in ("arm", "forearm", "hand"):
        np.testing.assert_allclose(J[synth_model.bone_names.index(name), :, j], axis_model, atol=1e-12)
    np.testing.assert_allclose(J[synth_model.bone_names.index("chest"), :, j], 0.0)


def test_rest_axes_are_the_specs_model_axes(synth_model):
    """At zero pose a rotational DoF turns descendants about its model-frame axis through the bone head."""
    spec = synthetic.spec()
    joints, J = synth_model.joints_and_jacobian(np.zeros(synth_model.n_dofs))
    b = synth_model.bone_names.index("forearm")
    c = synth_model.bone_names.index("hand")
    j = synth_model.dof_names.index("forearm.flex")
    axis = spec.bone_spec("forearm").dofs[0].axis_model
    np.testing.assert_allclose(J[c, :, j], np.cross(axis, joints[c] - joints[b]), atol=1e-12)


def test_batched_pose_equals_per_frame(synth_model):
    rng = np.random.default_rng(3)
    thetas = rng.uniform(-1, 1, size=(5, synth_model.n_dofs))
    batch = synth_model.pose(thetas)
    assert batch.vertices.shape == (5, synth_model.n_vertices, 3)
    assert batch.model_from_bone.shape == (5, synth_model.n_bones, 4, 4)
    for f in range(5):
        single = synth_model.pose(thetas[f])
        np.testing.assert_allclose(batch.vertices[f], single.vertices, atol=1e-12)
        np.testing.assert_allclose(batch.model_from_bone[f], single.model_from_bone, atol=1e-12)


def test_vertex_subset_equals_whole_mesh_pose(synth_model):
    rng = np.random.default_rng(4)
    theta = rng.uniform(-1, 1, size=synth_model.n_dofs)
    ids = rng.integers(0, synth_model.n_vertices, size=7)
    whole = synth_model.pose(theta).vertices
    np.testing.assert_allclose(synth_model.vertices(theta, ids), whole[ids], atol=1e-12)
    np.testing.assert_allclose(synth_model.vertices_and_jacobian(theta, ids)[0], whole[ids], atol=1e-12)
    with pytest.raises(ValueError):
        synth_model.vertices(theta, [synth_model.n_vertices])


def test_kernels_match_references(synth_model):
    rng = np.random.default_rng(5)
    theta = rng.uniform(-1, 1, synth_model.n_dofs)
    model_from_bone, omega = synth_model.bone_transforms(theta)
    S = synth_model._skin_from_rest(model_from_bone)
    r = synth_model.rig
    fast = skinning.skin_vertices(S[None], r.skin_bones, r.skin_weights, r.vertices_rest)[0]
    np.testing.assert_allclose(fast, skinning.skin_vertices_reference(S, r.skin_bones, r.skin_weights, r.vertices_rest), atol=1e-12)
    c = synth_model._consts
    args = (S, r.skin_bones, r.skin_weights, r.vertices_rest, c.ancestor, c.dof_bone, c.dof_is_rot,
            synth_model._dof_world_axes(model_from_bone, omega), model_from_bone[:, :3, 3])
    v1, J1 = skinning.skin_vertices_and_jacobian(*args)
    v2, J2 = skinning.skin_vertices_and_jacobian_reference(*args)
    np.testing.assert_allclose(v1, v2, atol=1e-12)
    np.testing.assert_allclose(J1, J2, atol=1e-12)


def test_clip_and_limits(synth_model):
    assert np.all(synth_model.lower <= synth_model.upper)
    theta = np.full(synth_model.n_dofs, 100.0)
    np.testing.assert_array_equal(synth_model.clip(theta), synth_model.upper)
    np.testing.assert_array_equal(synth_model.clip(-theta), synth_model.lower)


def test_bad_theta_shape(synth_model):
    with pytest.raises(ValueError, match="theta must have shape"):
        synth_model.pose(np.zeros(3))
    with pytest.raises(ValueError, match="vertex_ids"):
        synth_model.vertices_and_jacobian(np.zeros(synth_model.n_dofs), [synth_model.n_vertices])


# ----- the shared Anny models -----


def test_anny_structure_and_height(anny):
    name, model = anny
    assert model.n_dofs == 59 and model.n_bones == 25 and model.n_vertices == 14898
    assert len(set(model.dof_names)) == 59 and "spine04.flex" in model.dof_names and "foot.L.rot" in model.dof_names and "lowerleg01.L.flex" in model.dof_names and "root.tx" in model.dof_names
    assert model.subject_height() == pytest.approx(MODELS[name], abs=2e-3)


def test_anny_jacobians_match_finite_differences(anny):
    _, model = anny
    rng = np.random.default_rng(17)
    theta = model.clip(rng.uniform(model.lower, model.upper) * 0.5)
    ids = rng.choice(model.n_vertices, 300, replace=False)
    _, J = model.vertices_and_jacobian(theta, ids)
    assert relative_error(J, _fd_vertices(model, theta, ids)) < JACOBIAN_RTOL
    _, JJ = model.joints_and_jacobian(theta)
    assert relative_error(JJ, _fd_joints(model, theta)) < JACOBIAN_RTOL


def _joint(model, theta, bone):
    return model.pose(theta).joints[model.bone_names.index(bone)]


def _bend_deg(model, theta, a, b, c):
    """Angle (degrees) between segments a->b and b->c at a pose: 0 for a straight limb."""
    pa, pb, pc = (_joint(model, theta, n) for n in (a, b, c))
    u, v = pb - pa, pc - pb
    return float(np.degrees(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1))))


def _with(model, **dofs_deg):
    theta = np.zeros(model.n_dofs)
    for name, deg in dofs_deg.items():
        theta[model.dof_names.index(name.replace("__", "."))] = np.radians(deg)
    return theta


@pytest.mark.parametrize("side", "LR")
def test_anny_knee_bends_backwards(anny, side):
    _, model = anny
    zero = np.zeros(model.n_dofs)
    flex = f"lowerleg01.{side}.flex"
    theta = np.zeros(model.n_dofs)
    theta[model.dof_names.index(flex)] = np.radians(60)
    move = _joint(model, theta, f"foot.{side}") - _joint(model, zero, f"foot.{side}")
    assert move[2] < -0.15 and move[1] > 0.1  # ankle goes backwards (-z) and up
    assert abs(move[0]) < 0.05
    # The lower limit straightens the leg (no hyperextension); bending follows the angle.
    lo = model.lower[model.dof_names.index(flex)]
    theta[model.dof_names.index(flex)] = lo
    assert _bend_deg(model, theta, f"upperleg01.{side}", f"lowerleg01.{side}", f"foot.{side}") < 4.0
    theta[model.dof_names.index(flex)] = lo + np.radians(90)
    assert _bend_deg(model, theta, f"upperleg01.{side}", f"lowerleg01.{side}", f"foot.{side}") == pytest.approx(90, abs=4)


@pytest.mark.parametrize("side", "LR")
def test_anny_elbow_flexes_forwards(anny, side):
    _, model = anny
    zero = np.zeros(model.n_dofs)
    flex = f"lowerarm01.{side}.flex"
    theta = np.zeros(model.n_dofs)
    theta[model.dof_names.index(flex)] = np.radians(60)
    move = _joint(model, theta, f"wrist.{side}") - _joint(model, zero, f"wrist.{side}")
    assert move[1] > 0.1 and move[2] > 0.0  # the wrist comes up and forwards
    lo = model.lower[model.dof_names.index(flex)]
    theta[model.dof_names.index(flex)] = lo
    assert _bend_deg(model, theta, f"upperarm01.{side}", f"lowerarm01.{side}", f"wrist.{side}") < 4.0


@pytest.mark.parametrize("side, sign", [("L", 1.0), ("R", -1.0)])
def test_anny_other_joint_directions(anny, side, sign):
    """Positive hip flexion swings the knee forwards, abduction outwards; shoulder abduction raises the
    elbow sideways; foot dorsiflexion and toe dorsi raise the toes."""
    _, model = anny
    zero = np.zeros(model.n_dofs)
    knee, elbow, toe = f"lowerleg01.{side}", f"lowerarm01.{side}", f"toe1-1.{side}"
    d = _joint(model, _with(model, **{f"upperleg01.{side}__flex": 40}), knee) - _joint(model, zero, knee)
    assert d[2] > 0.1
    d = _joint(model, _with(model, **{f"upperleg01.{side}__abd": 30}), knee) - _joint(model, zero, knee)
    assert sign * d[0] > 0.1
    d = _joint(model, _with(model, **{f"upperarm01.{side}__abd": 40}), elbow) - _joint(model, zero, elbow)
    assert sign * d[0] > 0.05 and d[1] > 0.05
    d = _joint(model, _with(model, **{f"foot.{side}__dorsi": 20}), toe) - _joint(model, zero, toe)
    assert d[1] > 0.02
    # Positive foot rot turns the toes towards the body's midline (internal rotation), about the shank:
    # the ankle stays where it is.
    turned = _with(model, **{f"foot.{side}__rot": 20})
    d = _joint(model, turned, toe) - _joint(model, zero, toe)
    assert -sign * d[0] > 0.02 and abs(d[1]) < 0.01
    np.testing.assert_allclose(_joint(model, turned, f"foot.{side}"), _joint(model, zero, f"foot.{side}"), atol=1e-12)
    tip = model.pose(_with(model, **{f"toe1-1.{side}__dorsi": 40})).vertices
    rest = model.pose(zero).vertices
    toe_vertices = model.rig.skin_bones[:, 0] == model.bone_names.index(toe)
    assert np.mean(tip[toe_vertices, 1] - rest[toe_vertices, 1]) > 0.005


def test_free_rotations_are_re_expressed_with_the_same_pose(synth_model):
    m = synth_model
    names = [[m.dof_names[j] for j in g] for g in m.free_rotations]
    # hips, arm and leg: three rotations on orthonormal axes with +-180 degree limits; the chest's axes
    # are not orthonormal, the forearm's one axis is limited.
    assert sorted(n[0].split(".")[0] for n in names) == ["arm", "hips", "leg"], names
    rng = np.random.default_rng(11)
    theta = rng.uniform(-0.5, 0.5, m.n_dofs)
    for g in m.free_rotations:
        A = np.stack([m.dofs[j].axis for j in g], axis=1)
        u = rng.normal(size=3)
        theta[g] = A.T @ (u / np.linalg.norm(u) * rng.uniform(np.pi + 0.2, 2 * np.pi - 0.2))
    canon = m.canonical(theta)
    others = np.setdiff1d(np.arange(m.n_dofs), np.concatenate(m.free_rotations))
    assert np.array_equal(canon[others], theta[others])
    for g in m.free_rotations:
        A = np.stack([m.dofs[j].axis for j in g], axis=1)
        assert np.linalg.norm(A @ canon[g]) <= np.pi
        assert np.linalg.norm(A @ (canon[g] - theta[g])) > np.pi  # re-expressed, not left as it was
    np.testing.assert_allclose(m.pose(canon).vertices, m.pose(theta).vertices, atol=1e-9)
    assert np.all(canon >= m.lower) and np.all(canon <= m.upper)
    assert np.array_equal(m.canonical(canon), canon)  # idempotent; angles <= pi are left alone
    back = m.nearest_equivalent(canon, theta)
    np.testing.assert_allclose(back, theta, atol=1e-9)
    near = theta + rng.normal(size=m.n_dofs) * 0.05  # a neighbouring pose picks the nearby form too
    np.testing.assert_allclose(m.nearest_equivalent(canon, near), theta, atol=1e-9)
    np.testing.assert_allclose(m.pose(back).vertices, m.pose(theta).vertices, atol=1e-9)
    zero = np.zeros(m.n_dofs)
    assert np.array_equal(m.canonical(zero), zero) and np.array_equal(m.nearest_equivalent(zero, theta), zero)


def test_joints_without_skinning_equal_the_posed_joints(synth_model):
    rng = np.random.default_rng(3)
    theta = np.clip(rng.normal(0, 0.3, (7, synth_model.n_dofs)), synth_model.lower, synth_model.upper)
    expected = synth_model.pose(theta).joints
    assert np.allclose(synth_model.joints(theta, chunk=3), expected, atol=1e-12)
    assert np.allclose(synth_model.joints(theta[2]), expected[2], atol=1e-12)
