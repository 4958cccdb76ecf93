import numpy as np

from skintrack.track.lm import LMConfig, minimize_bounded_lm


def rosenbrock(x, with_jacobian):
    r = np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])
    J = np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]]) if with_jacobian else None
    return r, J


def test_unconstrained_rosenbrock_minimum():
    res = minimize_bounded_lm(rosenbrock, np.array([-1.2, 1.0]), np.full(2, -5.0), np.full(2, 5.0),
                              LMConfig(max_iterations=200))
    assert np.allclose(res.x, [1.0, 1.0], atol=1e-8)
    assert res.cost < 1e-16


def test_bound_active_at_solution():
    # Minimum of the box-constrained problem lies on x0 = 0.5: then x1 = 0.25.
    res = minimize_bounded_lm(rosenbrock, np.array([-1.2, 1.0]), np.array([-5.0, -5.0]), np.array([0.5, 5.0]),
                              LMConfig(max_iterations=200))
    assert np.allclose(res.x, [0.5, 0.25], atol=1e-7)


def test_iterates_never_leave_the_box(rng):
    lower, upper = np.array([-0.3, -0.2, 0.1]), np.array([0.4, 0.2, 0.9])
    target = np.array([2.0, -3.0, 0.5])
    M = rng.normal(size=(6, 3))
    seen = []

    def fun(x, with_jacobian):
        seen.append(x.copy())
        r = M @ (np.sin(x) - np.sin(target))
        return r, (M * np.cos(x)[None, :]) if with_jacobian else None

    res = minimize_bounded_lm(fun, np.array([5.0, 5.0, -5.0]), lower, upper)
    pts = np.array(seen)
    assert np.all(pts >= lower) and np.all(pts <= upper)
    assert np.all(res.x >= lower) and np.all(res.x <= upper)
    assert res.cost <= res.initial_cost


def test_linear_least_squares_exact(rng):
    A = rng.normal(size=(30, 5))
    x_true = rng.normal(size=5)
    b = A @ x_true

    def fun(x, with_jacobian):
        return A @ x - b, A if with_jacobian else None

    res = minimize_bounded_lm(fun, np.zeros(5), np.full(5, -10.0), np.full(5, 10.0))
    assert np.allclose(res.x, x_true, atol=1e-9)


def test_no_residuals_returns_start():
    res = minimize_bounded_lm(lambda x, j: (np.zeros(0), np.zeros((0, 2))), np.array([1.0, 2.0]),
                              np.zeros(2), np.full(2, 3.0))
    assert res.reason == "no_residuals" and np.allclose(res.x, [1.0, 2.0])
