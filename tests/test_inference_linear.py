"""The linear-solve layer: every method against numpy's dense solve, the error
bound, the fallback chain and the error when every method is denied."""

import numpy as np
import pytest
import scipy.sparse as sp

import decpomdp as dp
from decpomdp.inference.linear import DiscountedSystem, SolveError


class Exact:
    """The exact inverse of I - gamma P as a preconditioner."""

    def __init__(self, A):
        self.inverse = np.linalg.inv(A)

    def apply(self, y, transpose=False):
        return (self.inverse.T if transpose else self.inverse) @ y


def chain(n, gamma, seed=0, sparse=False):
    rng = np.random.default_rng(seed)
    P = rng.dirichlet(np.full(n, 0.3), size=n)
    if sparse:
        P[P < 0.02] = 0.0
        P /= P.sum(axis=1, keepdims=True)
    A = np.eye(n) - gamma * P
    return P, A, rng.random(n)


def system(P, gamma, **kw):
    matrix = kw.pop("matrix", lambda: P)
    return DiscountedSystem(gamma, (P.shape[0],), lambda x: P @ x, lambda x: P.T @ x, matrix=matrix, **kw)


@pytest.mark.parametrize("gamma", [0.9, 0.99, 0.999])
@pytest.mark.parametrize("methods", [("krylov",), ("direct",), ("fixed_point",)])
def test_every_method_meets_the_stated_accuracy(gamma, methods):
    P, A, b = chain(60, gamma)
    s = system(P, gamma, methods=methods)
    for transpose, norm in ((False, np.inf), (True, 1)):
        x = s.occupancy(b, 1e-10) if transpose else s.values(b, 1e-10)
        exact = np.linalg.solve(A.T if transpose else A, b)
        error = np.linalg.norm(x - exact, norm)
        assert s.report.method == methods[0]
        # The bound is a bound (tight for an error along the chain's slowest mode).
        assert error <= s.report.bound * (1 + 1e-3) + 1e-15
        assert s.report.bound <= 1e-10 * np.linalg.norm(x, norm)


def test_sparse_direct_and_a_preconditioned_krylov_solve():
    P, A, b = chain(200, 0.99, seed=1, sparse=True)
    direct = system(sp.csr_matrix(P), 0.99, methods=("direct",))
    x = direct.values(b)
    np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-11)
    exact = system(P, 0.99, preconditioner=Exact(A))
    assert exact.methods == ("krylov", "direct", "fixed_point")
    np.testing.assert_allclose(exact.occupancy(b), np.linalg.solve(A.T, b), rtol=1e-11)
    assert exact.report.method == "krylov" and exact.report.steps <= 2


@pytest.mark.parametrize("transpose", [False, True])
def test_a_guess_starts_the_krylov_solve_and_the_residual_is_reported(transpose):
    """A guess (a nearby system's solution) cuts the steps, not the accuracy;
    a far one (even a wildly wrong one) still ends within the bound; the
    report's residual is b - A x of the answer."""
    P, A, b = chain(120, 0.95, seed=3)
    M = A.T if transpose else A
    exact = np.linalg.solve(M, b)
    rng = np.random.default_rng(4)

    def solve(guess):
        s = system(P, 0.95, methods=("krylov",))
        x = s.occupancy(b, 1e-10, guess) if transpose else s.values(b, 1e-10, guess)
        return x, s.report

    cold, cold_report = solve(None)
    near, near_report = solve(exact * (1 + 1e-7 * rng.standard_normal(exact.size)))
    far, _ = solve(-50 * exact)
    norm = 1 if transpose else np.inf
    for x in (cold, near, far):
        assert np.linalg.norm(x - exact, norm) <= 1e-10 * np.linalg.norm(exact, norm) * 1.001
    assert near_report.steps < cold_report.steps
    np.testing.assert_allclose(near_report.residual, b - M @ near, rtol=0, atol=1e-13)
    s = system(P, 0.95)
    with pytest.raises(ValueError, match="a guess of shape"):
        s.values(b, 1e-10, np.zeros(3))


def test_a_failing_iterative_solve_falls_back_to_the_direct_answer():
    P, A, b = chain(80, 0.999, seed=2)
    capped = system(P, 0.999, methods=("krylov", "direct"), max_steps=1)
    x = capped.values(b)
    assert capped.report.method == "direct" and capped.report.failures[0][0] == "krylov"
    np.testing.assert_array_equal(x, system(P, 0.999, methods=("direct",)).values(b))


def test_every_method_denied_or_failing_is_one_clear_error():
    P, A, b = chain(80, 0.999, seed=3)
    capped = system(P, 0.999, methods=("krylov",), max_steps=1)
    tol = capped.certifiable(1e-12)  # a residual cannot certify 1e-12 at gamma 0.999
    assert tol == pytest.approx(32 * np.finfo(float).eps / 0.001)
    with pytest.raises(SolveError, match=r"could not solve \(I - gamma P\) x = b over 80 entries \(gamma 0.999\) to a "
                                         rf"relative error of {tol:g}: krylov: error bound .* after \d+ steps"):
        capped.values(b, 1e-12)
    with pytest.raises(SolveError, match="no method allowed"):
        system(P, 0.999, methods=()).values(b)
    assert issubclass(SolveError, dp.EvaluationError) and issubclass(SolveError, ValueError)


def test_the_default_methods_follow_what_the_system_offers():
    P, A, b = chain(10, 0.9)
    assert system(P, 0.9).methods == ("direct", "fixed_point")
    assert system(P, 0.9, matrix=None).methods == ("krylov", "fixed_point")
    with pytest.raises(ValueError, match="unknown solve methods \\['gmres'\\]"):
        system(P, 0.9, methods=("gmres",))
    with pytest.raises(dp.EvaluationError, match="gamma in \\(0, 1\\)"):
        system(P, 1.0)
