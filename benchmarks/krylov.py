"""scipy's Krylov solvers against the hand-written GMRES the linear-solve layer replaced.

The layer (:mod:`decpomdp.inference.linear`) solves the sparse engine's
message systems with scipy's BiCGSTAB (restarted GMRES as a second try).
Before it, the library had its own restarted GMRES (right-preconditioned,
classical Gram-Schmidt with DGKS re-orthogonalisation, Givens rotations on
Python floats), kept here as :func:`own_gmres` so the choice can be
re-measured.  For the policies entering iterations ``--at`` of an EM run on
Mars rovers (3 nodes), each solver solves the values message
``(I - gamma P) x = r`` with the ILU and the coarse-state preconditioners to
the same 2-norm residual, and the table gives milliseconds per solve (median
of ``--repeats``), operator products and the residual's maximum norm reached.

Usage::

    python benchmarks/krylov.py [--model Mars.dpomdp] [--nodes 3] [--at 0 300] [--repeats 20] [--gamma 0.9]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.em import run_em  # noqa: E402
from decpomdp.inference import reward_scale  # noqa: E402
from decpomdp.inference.block_chain import CoarseStates, IncompleteLU  # noqa: E402

PROBLEMS = Path(__file__).resolve().parent.parent.parent / "shared" / "problems"


def own_gmres(apply, b, x0=None, tol: float = 1e-12, restart: int = 60, max_restarts: int = 100,
              precondition=None):
    """Solve ``apply(x) = b`` by restarted GMRES (numpy only).

    Arnoldi with classical Gram-Schmidt, repeated when the first pass lost
    more than half the vector's norm (the DGKS criterion, stable and mostly
    one pass); Givens rotations on Python floats for the residual (the
    per-step bookkeeping is scalar, numpy calls would cost more than the
    arithmetic); stops when the residual's 2-norm is below
    ``tol * max(1, |b|_max)``.

    ``precondition`` (a function ``M``) preconditions on the right: GMRES
    runs on ``y -> apply(M(y))`` and returns ``x = M(y)``, so the residual
    it minimises, and the stopping test, are those of the original system.

    Examples
    --------
    >>> import numpy as np
    >>> A = np.array([[2.0, 1.0], [0.5, 3.0]])
    >>> x = own_gmres(lambda v: A @ v, np.array([1.0, 2.0]))
    >>> bool(np.allclose(A @ x, [1.0, 2.0]))
    True
    """
    shape = b.shape
    b = b.reshape(-1)
    n = b.size
    restart = min(restart, n)
    x = np.zeros_like(b) if x0 is None else x0.reshape(-1).copy()
    threshold = tol * max(1.0, float(np.max(np.abs(b))))
    for _ in range(max_restarts):
        r = b - apply(x.reshape(shape)).reshape(-1)
        beta = math.sqrt(float(r @ r))
        if beta <= threshold:
            return x.reshape(shape)
        Q = np.empty((restart + 1, n))
        Q[0] = r / beta
        cs, sn, g, columns = [], [], [beta], []
        for j in range(restart):
            q = Q[j] if precondition is None else precondition(Q[j].reshape(shape)).reshape(-1)
            v = apply(q.reshape(shape)).reshape(-1)
            basis = Q[: j + 1]
            before = math.sqrt(float(v @ v))
            h = basis @ v
            v = v - h @ basis
            norm = math.sqrt(float(v @ v))
            if norm < 0.5 * before:  # cancellation: orthogonalise again
                h2 = basis @ v
                v = v - h2 @ basis
                h = h + h2
                norm = math.sqrt(float(v @ v))
            col = h.tolist() + [norm]
            for i in range(j):  # earlier rotations
                a, c = col[i], col[i + 1]
                col[i], col[i + 1] = cs[i] * a + sn[i] * c, -sn[i] * a + cs[i] * c
            denom = math.hypot(col[j], col[j + 1])
            c, s = (1.0, 0.0) if denom == 0 else (col[j] / denom, col[j + 1] / denom)
            cs.append(c)
            sn.append(s)
            col[j] = denom
            columns.append(col[: j + 1])
            g.append(-s * g[j])
            g[j] = c * g[j]
            if abs(g[j + 1]) <= threshold or norm == 0 or j + 1 == restart:
                break
            Q[j + 1] = v / norm
        k = len(columns)
        R = np.zeros((k, k))
        for i, col in enumerate(columns):
            R[: len(col), i] = col
        y = np.linalg.solve(R, np.array(g[:k]))
        step = y @ Q[:k]
        x = x + (step if precondition is None else precondition(step.reshape(shape)).reshape(-1))
    raise RuntimeError("GMRES did not converge")


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="Mars.dpomdp", help="file in ../shared/problems")
    parser.add_argument("--nodes", type=int, default=3)
    parser.add_argument("--at", type=int, nargs="+", default=[0, 300])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--gamma", type=float, default=0.9)
    parser.add_argument("--threshold", type=float, default=1e-11, help="2-norm residual every solver stops at")
    args = parser.parse_args(argv)
    path = PROBLEMS / args.model
    if not path.is_file():
        print(f"error: {path} not found", file=sys.stderr)
        return 1
    model = dp.load(path, discount=args.gamma)
    scale = reward_scale(model)
    wanted = set(args.at)
    policies = {}
    run_em(model, dp.random_policy(model, nodes=args.nodes, seed=0), max_iter=max(args.at), tol=-1, accelerate="none",
           callback=lambda record, policy: policies.__setitem__(record.iteration, policy)
           if record.iteration in wanted else None)
    print(f"{args.model}, {args.nodes} nodes, gamma {args.gamma:g}: values message, every solver to a 2-norm "
          f"residual of {args.threshold:g}; ms per solve (median of {args.repeats}), operator products, max-norm "
          f"residual")
    header = f"{'iteration':>9s} {'precond.':>8s} {'own GMRES':>22s} {'scipy GMRES':>22s} {'scipy BiCGSTAB':>22s}"
    print(header)
    print("-" * len(header))
    g = args.gamma
    for at in args.at:
        policy = policies[at]
        engine = dp.plan(model, policy, "sparse").engine
        net = engine.network
        t = net.tables(engine.moore_tables(policy))
        P, _ = net.chain.matrices(t)
        n, shape = net.S * net.JN, (net.S, net.JN)
        b = net.reward_table(t, scale.rmin, scale.span).reshape(-1)
        products = [0]

        def apply(x):
            products[0] += 1
            return x - g * (P @ x.reshape(-1))

        A = spla.LinearOperator((n, n), matvec=apply, dtype=float)
        for name, pre in (("ILU", IncompleteLU(P, g)), ("coarse", CoarseStates(P, g))):
            M = spla.LinearOperator((n, n), matvec=lambda v: pre.apply(v.reshape(shape)).reshape(-1), dtype=float)
            runs = {
                "own": lambda: own_gmres(apply, b, tol=args.threshold, precondition=M.matvec),
                "gmres": lambda: spla.gmres(A, b, rtol=0.0, atol=args.threshold, restart=60, maxiter=100, M=M)[0],
                "bicgstab": lambda: spla.bicgstab(A, b, rtol=0.0, atol=args.threshold, maxiter=1000, M=M)[0],
            }
            cells = []
            for key, fn in runs.items():
                seconds, x = timed(fn, args.repeats)
                products[0] = 0
                fn()
                residual = float(np.abs(b - (x - g * (P @ x))).max())
                cells.append(f"{seconds * 1e3:7.2f} ms {products[0]:4d} {residual:7.1e}")
            print(f"{at:9d} {name:>8s} " + " ".join(f"{c:>22s}" for c in cells), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
