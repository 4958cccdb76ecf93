"""Levenberg-Marquardt with box constraints (projected steps on an active set).

Minimises 0.5 * ||r(x)||^2 subject to lower <= x <= upper. At each iteration the variables that sit
on a bound with the gradient pushing them outwards form the active set and are held; the damped
Gauss-Newton system is solved on the free ones, and the step is projected back into the box. Steps are
accepted by their gain ratio (actual vs predicted decrease of the projected step) and the damping
follows Nielsen's schedule. The iterate never leaves the box.

The objective is given as ``fun(x, with_jacobian) -> (r (M,), J (M, D) | None)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.linalg import blas

ResidualFunction = Callable[[np.ndarray, bool], tuple[np.ndarray, np.ndarray | None]]


@dataclass(frozen=True)
class LMConfig:
    """Stopping rules and damping schedule of `minimize_bounded_lm`."""

    max_iterations: int = 30
    #: Initial damping (dimensionless: the system is damped by mu * diag(J^T J), Marquardt's scaling).
    initial_damping: float = 1e-3
    #: Stop when the step is this small relative to |x| (+ this value).
    step_tol: float = 1e-10
    #: Stop when an accepted step decreases the cost by less than this fraction.
    cost_rtol: float = 1e-12
    #: Stop when the projected gradient's largest entry is below this.
    gradient_tol: float = 1e-12
    #: Give up after this many consecutive rejected steps.
    max_rejections: int = 12


@dataclass(frozen=True)
class LMResult:
    """Outcome of `minimize_bounded_lm`.

    Attributes:
        x: (D,) float64 final iterate (inside the box).
        cost: 0.5 * ||r(x)||^2 at x.
        initial_cost: the same at the start point (projected into the box).
        iterations: accepted plus rejected steps taken.
        evaluations: residual evaluations.
        reason: why it stopped ("step", "cost", "gradient", "max_iterations", "rejections", "no_residuals").
    """

    x: np.ndarray
    cost: float
    initial_cost: float
    iterations: int
    evaluations: int
    reason: str


def gram(J: np.ndarray) -> np.ndarray:
    """J^T J (D, D) for J (M, D) float64, through BLAS syrk.

    numpy's ``J.T @ J`` on a C-ordered J was measured 20-40x slower here (130 ms against 3 ms for
    20,000 x 46), so the symmetric rank-k update is called directly on J^T (Fortran-ordered, no copy).
    """
    if J.shape[0] == 0:
        return np.zeros((J.shape[1], J.shape[1]))
    U = blas.dsyrk(1.0, np.asarray(J, dtype=np.float64).T, trans=0)
    return np.triu(U) + np.triu(U, 1).T


def _projected_gradient(x: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The gradient with the components that would leave the box zeroed."""
    pg = g.copy()
    pg[(x <= lower) & (g > 0)] = 0.0
    pg[(x >= upper) & (g < 0)] = 0.0
    return pg


def minimize_bounded_lm(
    fun: ResidualFunction,
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    config: LMConfig = LMConfig(),
) -> LMResult:
    """Minimise 0.5 ||fun(x)||^2 over the box [lower, upper] from x0 (projected into the box first).

    Args:
        fun: ``fun(x (D,), with_jacobian) -> (r (M,) float64, J (M, D) float64 or None)``.
        x0, lower, upper: (D,) float64; lower <= upper.
    """
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    x = np.clip(np.asarray(x0, dtype=np.float64), lower, upper)
    r, J = fun(x, True)
    evaluations = 1
    cost = 0.5 * float(r @ r)
    initial_cost = cost
    if r.size == 0:
        return LMResult(x, cost, initial_cost, 0, evaluations, "no_residuals")
    A = gram(J)
    g = J.T @ r
    mu = config.initial_damping
    nu = 2.0
    rejections = 0
    reason = "max_iterations"
    iterations = 0
    while iterations < config.max_iterations:
        iterations += 1
        pg = _projected_gradient(x, g, lower, upper)
        if np.max(np.abs(pg)) < config.gradient_tol:
            reason = "gradient"
            break
        free = ~(((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0)))
        Af = A[np.ix_(free, free)]
        diag = np.diag(Af)
        # Marquardt scaling, floored so that DoFs the residuals do not see are still damped.
        scale = np.maximum(diag, 1e-9 * max(float(np.max(diag)), 1e-12))
        try:
            step_f = np.linalg.solve(Af + mu * np.diag(scale), -g[free])
        except np.linalg.LinAlgError:
            mu *= nu
            nu *= 2.0
            continue
        step = np.zeros_like(x)
        step[free] = step_f
        x_new = np.clip(x + step, lower, upper)
        s = x_new - x
        if np.linalg.norm(s) <= config.step_tol * (np.linalg.norm(x) + config.step_tol):
            reason = "step"
            break
        # Most steps are accepted, so the candidate is evaluated with its Jacobian at once.
        r_new, J_new = fun(x_new, True)
        evaluations += 1
        cost_new = 0.5 * float(r_new @ r_new)
        predicted = -(float(g @ s) + 0.5 * float(s @ A @ s))
        rho = (cost - cost_new) / predicted if predicted > 0 else -1.0
        if rho > 1e-4 and cost_new < cost:
            decrease = cost - cost_new
            x, r, J, cost = x_new, r_new, J_new, cost_new
            A = gram(J)
            g = J.T @ r
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            rejections = 0
            if decrease <= config.cost_rtol * max(cost, 1e-300):
                reason = "cost"
                break
        else:
            mu *= nu
            nu *= 2.0
            rejections += 1
            if rejections >= config.max_rejections:
                reason = "rejections"
                break
    return LMResult(x, cost, initial_cost, iterations, evaluations, reason)
