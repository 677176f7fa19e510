"""The measurements behind the contraction executor's and the dense solves' thresholds.

* the planned-step executor of :class:`decpomdp.dbn.Contraction` against
  opt_einsum's ``contract_expression`` of the same operands (per call);
* planning time and cost of ``"dp"`` against ``"random-greedy-128"`` as the
  operand count grows (:data:`decpomdp.dbn.contraction.DP_MAX_OPERANDS`);
* a pairwise matrix product as one ``numpy.einsum`` call against
  ``numpy.tensordot`` by index-space size (:data:`~decpomdp.dbn.contraction.BLAS_MIN_SIZE`);
* ``I - gamma P`` factorised once (scipy LU) for both message systems against
  two ``numpy.linalg.solve`` calls (:data:`decpomdp.inference.linear.LU_MIN_SIZE`).

Usage::

    python benchmarks/contraction_choices.py [--repeats 200]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import opt_einsum as oe  # noqa: E402
from scipy.linalg import lu_factor, lu_solve  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.dbn import Contraction, Slot, SymbolMap  # noqa: E402
from decpomdp.inference.policy_network import compile_network  # noqa: E402


def per_call(fn, repeats: int) -> float:
    """Median seconds of ``fn()`` over ``repeats`` calls (after one warm-up)."""
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def executor(repeats: int) -> None:
    print("Contraction executor against opt_einsum's expression, microseconds per call")
    print(f"{'contraction':34s} {'direct':>8s} {'opt_einsum':>11s}")
    rng = np.random.default_rng(0)
    x = Slot(["i", "j"], (3, 4))
    y = Slot(["j", "k"], (4, 5))
    cases = [("2 x (3x4 . 4x5)", [x, y], ["i", "k"], [rng.random((3, 4)), rng.random((4, 5))])]
    for name, nodes in (("Dec-Tiger backup, 2 nodes", 2), ("meeting 2x2 backup, 3 nodes", 3)):
        m = dp.models.dectiger() if nodes == 2 else dp.models.meeting_grid(2)
        pol = dp.random_policy(m, nodes=nodes, seed=0)
        net = compile_network(m, pol)
        operands = list(m.transitions) + list(m.observations) + net.step_slots + [
            Slot(net.next_inds, net.shape, "V'")]
        cases.append((name, operands, net.state_inds, net.step_tables(pol) + [rng.random(net.shape)]))
    for name, operands, output, arrays in cases:
        fast = Contraction(operands, output)
        slow = Contraction(operands, output, engine="opt_einsum")
        print(f"{name:34s} {per_call(lambda: fast(*arrays), repeats) * 1e6:8.1f} "
              f"{per_call(lambda: slow(*arrays), repeats) * 1e6:11.1f}")


def planning() -> None:
    print("\npath optimisers on the transition term of the expected counts of N-agent Dec-Tiger")
    print(f"{'agents':>6s} {'operands':>8s} {'dp s':>8s} {'dp cost':>12s} {'greedy-128 s':>13s} {'greedy cost':>12s}")
    for n in (2, 3, 4, 5, 7):
        m = dp.models.dectiger(n)
        pol = dp.random_policy(m, nodes=2, seed=0)
        net = compile_network(m, pol)
        operands = ([Slot(net.state_inds, net.shape)] + list(m.transitions) + list(m.observations) + net.step_slots
                    + [Slot(net.next_inds, net.shape)])
        symbols = SymbolMap()
        equation = ",".join(symbols.term(op.inds) for op in operands) + "->"
        shapes = [op.shape for op in operands]
        row = [f"{n:6d} {len(operands):8d}"]
        for optimize in ("dp", "random-greedy-128"):
            if optimize == "dp" and len(operands) > 16:
                row.append(f"{'(skipped)':>8s} {'':>12s}")
                continue
            t = time.perf_counter()
            _, info = oe.contract_path(equation, *shapes, shapes=True, optimize=optimize)
            seconds = time.perf_counter() - t
            row.append(f"{seconds:8.3f} {float(info.opt_cost):12.4g}" if optimize == "dp" else
                       f"{seconds:13.3f} {float(info.opt_cost):12.4g}")
        print(" ".join(row), flush=True)


def blas(repeats: int) -> None:
    print("\na matrix product (n x n) . (n x n): einsum against tensordot, microseconds per call")
    print(f"{'n':>5s} {'entries':>9s} {'einsum':>9s} {'tensordot':>10s}")
    rng = np.random.default_rng(1)
    for n in (4, 8, 16, 25, 32, 64, 128):
        a, b = rng.random((n, n)), rng.random((n, n))
        e = per_call(lambda: np.einsum("ij,jk->ik", a, b), repeats)
        t = per_call(lambda: np.tensordot(a, b, ((1,), (0,))), repeats)
        print(f"{n:5d} {n ** 3:9d} {e * 1e6:9.1f} {t * 1e6:10.1f}")


def dense_solves(repeats: int) -> None:
    print("\nboth message systems of an n x n chain: one LU against two numpy.linalg.solve, microseconds")
    print(f"{'n':>5s} {'one LU':>8s} {'two solves':>11s}")
    rng = np.random.default_rng(2)
    for n in (8, 16, 36, 64, 144, 400):
        P = rng.dirichlet(np.ones(n), size=n)
        A = np.eye(n) - 0.9 * P
        b, c = rng.random(n), rng.random(n)

        def lu():
            f = lu_factor(A, check_finite=False)
            lu_solve(f, b, check_finite=False)
            lu_solve(f, c, trans=1, check_finite=False)

        def two():
            np.linalg.solve(A, b)
            np.linalg.solve(A.T, c)

        print(f"{n:5d} {per_call(lu, repeats) * 1e6:8.1f} {per_call(two, repeats) * 1e6:11.1f}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args(argv)
    executor(args.repeats)
    planning()
    blas(args.repeats)
    dense_solves(max(args.repeats // 10, 5))


if __name__ == "__main__":
    main()
