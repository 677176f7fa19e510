"""The one linear-solve layer: every ``(I - gamma P) x = b`` the library solves.

Values solve ``(I - gamma P) V = R_pi``, the E-step's backward sum
``(I - gamma P) beta^ = (1 - gamma) R^`` and its forward sum
``(I - gamma P)^T alpha^ = (1 - gamma) P(X_0)``, for a (sub)stochastic ``P``
over the interface of any engine.  :class:`DiscountedSystem` solves both
directions of one system.

**Accuracy.**  A solve returns ``x`` whose error is at most ``tol`` relative
to ``x``, in the system's natural norm: the maximum norm for values, the
1-norm for occupancies (the transposed system).  Because
``||(I - gamma P)^-1|| <= 1 / (1 - gamma)`` in those norms, the residual
gives a rigorous bound, ``||x - x*|| <= ||b - A x|| / (1 - gamma)``, and every
answer is checked against it: ``bound <= tol * ||x||``.  A residual computed
in floating point is itself uncertain by about machine epsilon times ``||x||``,
so no check can certify less than ``ROUNDOFF * eps / (1 - gamma)``: a smaller
``tol`` is raised to that (at ``gamma = 0.999``, about 7e-12).

**Methods, in order, each tried only if the previous one did not meet the
accuracy:**

* ``"krylov"``: preconditioned BiCGSTAB from :mod:`scipy.sparse.linalg`
  (restarted GMRES as the second try), for large systems given as operators;
* ``"direct"``: LU of the explicit matrix, dense (scipy/LAPACK) or sparse
  (:func:`scipy.sparse.linalg.splu`), with one step of iterative refinement;
* ``"fixed_point"``: value iteration ``x <- b + gamma P x`` (it converges for
  any ``gamma < 1``; used where no matrix can be formed).

If none meets it, :class:`SolveError` names the system's size, the discount
and the bound each method reached: never a bare traceback.
``python benchmarks/krylov.py`` measures scipy's BiCGSTAB against its GMRES
at equal accuracy (BiCGSTAB was also faster than the hand-written GMRES this
layer replaced, since retired).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scale import EvaluationError
from ..lazy import lazy_module
from ..runs import poll

sp = lazy_module("scipy.sparse")
spla = lazy_module("scipy.sparse.linalg")
scipy_linalg = lazy_module("scipy.linalg")

#: Accuracy of an exact evaluation (relative error of V, maximum norm).
VALUE_TOL = 1e-12
#: Accuracy of the E-step's messages (the likelihood is corrected to second order).
MESSAGE_TOL = 1e-10
#: From this many entries on, a dense matrix is LU-factorised once for both
#: directions; below it ``numpy.linalg.solve`` per solve is cheaper than
#: scipy's call overhead (``python benchmarks/contraction_choices.py``).
LU_MIN_SIZE = 64
#: Krylov iterations allowed per try before the next method takes over (a
#: solve that needs more is cheaper directly: ``python benchmarks/preconditioners.py``).
KRYLOV_MAX_STEPS = 200
#: The relative accuracy a residual check can certify is about this many
#: machine epsilons over ``1 - gamma`` (see the module notes).
ROUNDOFF = 32
#: The methods, in the order tried.
METHODS = ("krylov", "direct", "fixed_point")


_TINY = float(np.finfo(float).tiny)
_EPS = float(np.finfo(float).eps)


class SolveError(EvaluationError):
    """No method solved a discounted system to the stated accuracy."""


@dataclass
class SolveReport:
    """How the last solve went: the method that answered, its operator
    products (or iterations), the error bound reached, each failed try, and
    the answer's residual ``b - A x`` (from the accuracy check; None if none)."""

    method: str = ""
    steps: int = 0
    bound: float = math.inf
    failures: tuple = ()
    residual: object = None


class DiscountedSystem:
    """``I - gamma P`` over an interface of shape ``shape``, solved both ways.

    Parameters
    ----------
    gamma : float
        In (0, 1).
    shape : tuple of int
        The interface's shape (right-hand sides and solutions have it).
    backup, forward : callable
        ``P x`` and ``P^T x`` on arrays of ``shape``.
    matrix : callable, optional
        Returns ``P`` explicitly (dense array or scipy sparse matrix over the
        flattened interface) for the direct method; built only when needed.
    preconditioner : optional
        Anything with ``apply(y, transpose)`` approximating ``(I - gamma P)^-1``
        (its transpose for ``transpose=True``), for the Krylov method.
    methods : sequence of str
        Which of :data:`METHODS` may be used, in that order (default all
        that apply: ``krylov`` only with a preconditioner or without a
        matrix, ``direct`` only with a matrix).
    max_steps : int
        Krylov iterations per try.

    Examples
    --------
    >>> import numpy as np
    >>> P = np.array([[0.5, 0.5], [0.0, 1.0]])
    >>> s = DiscountedSystem(0.5, (2,), lambda x: P @ x, lambda x: P.T @ x, matrix=lambda: P)
    >>> s.values(np.array([1.0, 0.0])).round(12).tolist(), s.report.method
    ([1.333333333333, 0.0], 'direct')
    >>> float(s.occupancy(np.array([0.5, 0.5])).sum())  # discounted occupancies sum to 1 / (1 - gamma)
    2.0
    """

    def __init__(self, gamma: float, shape, backup, forward, *, matrix=None, preconditioner=None, methods=None,
                 max_steps: int = KRYLOV_MAX_STEPS):
        if not 0.0 < gamma < 1.0:
            raise EvaluationError(f"a discounted system needs gamma in (0, 1), got {gamma}")
        self.gamma, self.shape = float(gamma), tuple(shape)
        self.size = int(np.prod(self.shape))
        self._backup, self._forward, self._matrix = backup, forward, matrix
        self.preconditioner = preconditioner
        if methods is None:
            methods = [m for m in METHODS if (m != "direct" or matrix is not None)
                       and (m != "krylov" or preconditioner is not None or matrix is None)]
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise ValueError(f"unknown solve methods {unknown}; valid: {list(METHODS)}")
        self.methods = tuple(methods)
        self.max_steps = int(max_steps)
        self.report = SolveReport()
        self._factors = None

    # -- the operator ---------------------------------------------------------------
    def operator(self, x, transpose: bool = False):
        """``(I - gamma P) x`` (``(I - gamma P)^T x`` for ``transpose``)."""
        return x - self.gamma * (self._forward(x) if transpose else self._backup(x))

    def bound(self, x, b, transpose: bool = False) -> tuple:
        """``(error bound, ||x||)`` of ``x`` as a solution of the system with right-hand side ``b``."""
        return self._bound(x, b, transpose)[:2]

    def _bound(self, x, b, transpose) -> tuple:
        """``(error bound, ||x||, residual)``."""
        residual = b - self.operator(x, transpose)
        r = np.abs(residual)
        if transpose:  # the 1-norm
            return float(r.sum()) / (1.0 - self.gamma), float(np.abs(x).sum()), residual
        return float(r.max()) / (1.0 - self.gamma), float(np.abs(x).max()), residual

    def _accurate(self, x, b, transpose, tol) -> tuple:
        """``(accurate, error bound, residual)`` of ``x``."""
        bound, size, residual = self._bound(x, b, transpose)
        return bound <= tol * max(size, _TINY), bound, residual

    # -- solves -----------------------------------------------------------------------
    def values(self, b, tol: float = VALUE_TOL, guess=None):
        """``x`` with ``(I - gamma P) x = b``: discounted sums of ``b`` along the chain.

        ``guess``, an approximate solution (a previous policy's), starts the
        Krylov method: it changes how many steps the solve takes, not the
        accuracy it guarantees.
        """
        return self._solve(np.asarray(b, dtype=float).reshape(self.shape), tol, False, guess)

    def occupancy(self, b, tol: float = VALUE_TOL, guess=None):
        """``x`` with ``(I - gamma P)^T x = b``: discounted occupancies from ``b``
        (``guess`` as for :meth:`values`)."""
        return self._solve(np.asarray(b, dtype=float).reshape(self.shape), tol, True, guess)

    def certifiable(self, tol: float) -> float:
        """``tol``, raised to the accuracy a residual can certify (see the module notes)."""
        return max(tol, ROUNDOFF * _EPS / (1.0 - self.gamma))

    def _solve(self, b, tol, transpose, guess=None):
        tol = self.certifiable(tol)
        if guess is not None:
            guess = np.asarray(guess, dtype=float)
            if guess.shape != self.shape:
                raise ValueError(f"a guess of shape {guess.shape} for a system over {self.shape}")
            if not np.all(np.isfinite(guess)):
                guess = None  # nothing to start from
        failures = []
        for method in self.methods:
            check = None
            if method == "krylov":
                x, steps, check = self._krylov(b, tol, transpose, guess)
            else:
                x, steps = getattr(self, f"_{method}")(b, tol, transpose)
            if x is None:
                failures.append((method, steps, math.inf))
                continue
            ok, bound, residual = check if check is not None else self._accurate(x, b, transpose, tol)
            if not ok and method == "direct":  # one step of iterative refinement
                x = x + self._direct(residual, tol, transpose)[0]
                ok, bound, residual = self._accurate(x, b, transpose, tol)
            if ok:
                self.report = SolveReport(method, steps, bound, tuple(failures), residual)
                return x
            failures.append((method, steps, bound))
        self.report = SolveReport("", 0, min((f[2] for f in failures), default=math.inf), tuple(failures))
        tried = "; ".join(f"{m}: error bound {bd:.3g} after {s} steps" if math.isfinite(bd) else f"{m}: {s}"
                          for m, s, bd in failures) or "no method allowed"
        direction = "(I - gamma P)^T" if transpose else "(I - gamma P)"
        raise SolveError(f"could not solve {direction} x = b over {self.size:,} entries (gamma {self.gamma:g}) to a "
                         f"relative error of {tol:g}: {tried}")

    # krylov ---------------------------------------------------------------------------
    def _krylov(self, b, tol, transpose, guess=None):
        n, shape, gamma = self.size, self.shape, self.gamma
        step = self._forward if transpose else self._backup

        def matvec(v):
            poll()  # a long solve honours the time limit and a stop request
            return v - gamma * step(v.reshape(shape)).reshape(-1)

        A = spla.LinearOperator((n, n), matvec=matvec, dtype=float)
        M = None
        if self.preconditioner is not None:
            pre = self.preconditioner
            M = spla.LinearOperator((n, n), matvec=lambda v: pre.apply(v.reshape(shape), transpose).reshape(-1),
                                    dtype=float)
        flat = b.reshape(-1)
        # scipy stops on the residual's 2-norm, which bounds its maximum norm
        # and, times sqrt(n), its 1-norm.  For b >= 0 (every system here),
        # ||x||_inf >= ||b||_inf for values and ||x||_1 = ||b||_1 / (1 - gamma)
        # for occupancies, so these thresholds meet the error bound; the
        # check after the solve makes sure.
        if transpose:
            atol = tol * float(np.abs(flat).sum()) / math.sqrt(n)
        else:
            atol = (1.0 - gamma) * tol * float(np.abs(flat).max())
        if atol == 0.0:
            return np.zeros(shape), 0, None
        steps = [0]

        def count(_):
            steps[0] += 1

        x0 = None if guess is None else guess.reshape(-1)
        x, info = spla.bicgstab(A, flat, x0=x0, rtol=0.0, atol=atol, maxiter=self.max_steps, M=M, callback=count)
        check = self._accurate(x.reshape(shape), b, transpose, tol) if info == 0 else None
        if check is None or not check[0]:
            check = None  # checked again after GMRES
            x0 = x if np.all(np.isfinite(x)) else None
            restart = min(60, self.max_steps)
            x, info = spla.gmres(A, flat, x0=x0, rtol=0.0, atol=atol / 10, restart=restart,
                                 maxiter=max(self.max_steps // restart, 1), M=M, callback=count,
                                 callback_type="pr_norm")
        if not np.all(np.isfinite(x)):
            return None, f"not finite after {steps[0]} steps", None
        return x.reshape(shape), steps[0], check

    # direct ---------------------------------------------------------------------------
    def _direct(self, b, tol, transpose):
        n = self.size
        if self._factors is None:
            P = self._matrix()
            if sp.issparse(P):
                A = (sp.identity(n, format="csc") - self.gamma * P.tocsc()).tocsc()
                lu = spla.splu(A)
                self._factors = ("sparse", lu)
            else:
                A = np.eye(n) - self.gamma * np.asarray(P).reshape(n, n)
                self._factors = ("dense", A) if n < LU_MIN_SIZE else ("lu", scipy_linalg.lu_factor(A, check_finite=False))
        kind, f = self._factors

        def solve(rhs):
            if kind == "sparse":
                return f.solve(rhs, trans="T" if transpose else "N")
            if kind == "dense":
                return np.linalg.solve(f.T if transpose else f, rhs)
            return scipy_linalg.lu_solve(f, rhs, trans=1 if transpose else 0, check_finite=False)

        return solve(b.reshape(-1)).reshape(self.shape), 1

    # fixed point ------------------------------------------------------------------------
    def _fixed_point(self, b, tol, transpose):
        step = self._forward if transpose else self._backup
        # The error after k iterations is at most gamma^k / (1 - gamma) of
        # ||b||: enough iterations for that to fall below tol (and a margin).
        limit = int(math.ceil(math.log(tol * (1 - self.gamma) / 4) / math.log(self.gamma))) + 10
        x = b.copy()
        for k in range(1, limit + 1):
            poll()
            x = b + self.gamma * step(x)
            if k % 16 == 0 and self._accurate(x, b, transpose, tol)[0]:
                return x, k
        return x, limit


class DenseSystem(DiscountedSystem):
    """:class:`DiscountedSystem` of one policy on the general network, its
    matrix ``P`` built explicitly (once) and solved directly.

    Parameters
    ----------
    network : PolicyNetwork
    tables : list of ndarray
        The policy's step tables, in step-slot order.
    gamma : float

    Examples
    --------
    >>> import numpy as np, decpomdp as dp
    >>> from decpomdp.inference.policy_network import compile_network
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0); net = compile_network(m, pol)
    >>> tables = net.step_tables(pol)
    >>> V = DenseSystem(net, tables, 0.9).values(net.reward_table(tables))
    >>> bool(abs(np.sum(net.initial_table(net.prior_tables(pol)) * V) - dp.evaluate(m, pol)) < 1e-9)
    True
    """

    def __init__(self, network, tables, gamma: float, methods=("direct",)):
        n = network.size
        P = network.transition_matrix(*tables).reshape(n, n)
        super().__init__(gamma, network.shape, lambda x: (P @ x.reshape(-1)).reshape(network.shape),
                         lambda x: (P.T @ x.reshape(-1)).reshape(network.shape), matrix=lambda: P, methods=methods)


def fixed_point(step, rhs: np.ndarray, gamma: float, tol: float = VALUE_TOL) -> np.ndarray:
    """``x = rhs + gamma step(x)`` by value iteration, to a relative error ``tol`` (maximum norm).

    Examples
    --------
    >>> import numpy as np
    >>> P = np.array([[0.5, 0.5], [0.0, 1.0]])
    >>> fixed_point(lambda x: P @ x, np.array([1.0, 0.0]), 0.5).round(9).tolist()
    [1.333333333, 0.0]
    """
    system = DiscountedSystem(gamma, rhs.shape, step, step, methods=("fixed_point",))
    return system.values(rhs, tol)
