"""The measurements behind the contraction executor's and the dense solves' thresholds.

* the planned-step executor of :class:`decpomdp.dbn.Contraction` against
  opt_einsum's ``contract_expression`` of the same operands (per call);
* planning time and cost of ``"dp"`` against ``"random-greedy-128"`` as the
  operand count grows (:data:`decpomdp.dbn.contraction.DP_MAX_OPERANDS`);
* a pairwise matrix product as one ``numpy.einsum`` call against
  ``numpy.tensordot`` by index-space size (:data:`~decpomdp.dbn.contraction.BLAS_MIN_SIZE`);
* ``I - gamma P`` factorised once (scipy LU) for both message systems against
  two ``numpy.linalg.solve`` calls (:data:`decpomdp.inference.linear.LU_MIN_SIZE`).

The two ways of each comparison run side by side (:func:`harness.side_by_side`:
``--rounds`` rounds of ``--repeats`` calls each, after a warm-up); the tables
give median wall microseconds per call and the ratio of the first to the
second.  The executor and the policy network's compiled operands
(:func:`decpomdp.inference.compile_network`) are this benchmark's subject, so
it builds contractions from them directly.

Usage::

    python benchmarks/contraction_choices.py [--repeats 40] [--rounds 5] [--out DIR] [--quick]
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import sys  # noqa: E402

import numpy as np  # noqa: E402
import opt_einsum as oe  # noqa: E402
from scipy.linalg import lu_factor, lu_solve  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.dbn import Contraction, Slot, SymbolMap  # noqa: E402
from decpomdp.inference import compile_network  # noqa: E402


def pair(first, second, names, repeats: int, rounds: int) -> dict:
    """The two callables side by side: median wall and CPU seconds of each, and the ratio first / second."""
    t = harness.side_by_side({names[0]: first, names[1]: second}, repeats, rounds, baseline=names[1])
    a, b = t[names[0]], t[names[1]]
    return {names[0]: a.median_wall, names[1]: b.median_wall, f"{names[0]} cpu": a.median_cpu,
            f"{names[1]} cpu": b.median_cpu, "ratio": a.ratio_wall, "calls": len(a.wall)}


def executor(repeats: int, rounds: int) -> tuple:
    table = harness.Table(["contraction", "direct us", "opt_einsum us", "direct / opt_einsum"],
                          title="Contraction executor against opt_einsum's expression (median wall per call)")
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
    rows = []
    for name, operands, output, arrays in cases:
        fast = Contraction(operands, output)
        slow = Contraction(operands, output, engine="opt_einsum")
        r = pair(lambda: fast(*arrays), lambda: slow(*arrays), ("direct", "opt_einsum"), repeats, rounds)
        rows.append({"contraction": name, **r})
        table.add(name, f"{r['direct'] * 1e6:.1f}", f"{r['opt_einsum'] * 1e6:.1f}", f"{r['ratio']:.2f}")
    return rows, table


def planning(agents) -> tuple:
    table = harness.Table(["agents", "operands", "dp s", "dp cost", "greedy-128 s", "greedy cost"],
                          title="Path optimisers on the transition term of the expected counts of N-agent "
                                "Dec-Tiger (wall seconds of one planning)")
    rows = []
    for n in agents:
        m = dp.models.dectiger(n)
        pol = dp.random_policy(m, nodes=2, seed=0)
        net = compile_network(m, pol)
        operands = ([Slot(net.state_inds, net.shape)] + list(m.transitions) + list(m.observations) + net.step_slots
                    + [Slot(net.next_inds, net.shape)])
        symbols = SymbolMap()
        equation = ",".join(symbols.term(op.inds) for op in operands) + "->"
        shapes = [op.shape for op in operands]
        row = {"agents": n, "operands": len(operands)}
        cells = [n, len(operands)]
        for optimize in ("dp", "random-greedy-128"):
            if optimize == "dp" and len(operands) > 16:
                cells += ["(skipped)", ""]
                continue
            t = harness.timed(oe.contract_path, equation, *shapes, shapes=True, optimize=optimize)
            info = t.value[1]
            row[optimize] = {"wall": t.wall, "cpu": t.cpu, "cost": float(info.opt_cost)}
            cells += [f"{t.wall:.3f}", f"{float(info.opt_cost):.4g}"]
        rows.append(row)
        table.add(*cells)
    return rows, table


def blas(sizes, repeats: int, rounds: int) -> tuple:
    table = harness.Table(["n", "entries", "einsum us", "tensordot us", "einsum / tensordot"],
                          title="A matrix product (n x n) . (n x n): einsum against tensordot (median wall per call)")
    rng = np.random.default_rng(1)
    rows = []
    for n in sizes:
        a, b = rng.random((n, n)), rng.random((n, n))
        r = pair(lambda: np.einsum("ij,jk->ik", a, b), lambda: np.tensordot(a, b, ((1,), (0,))),
                 ("einsum", "tensordot"), repeats, rounds)
        rows.append({"n": n, "entries": n ** 3, **r})
        table.add(n, n ** 3, f"{r['einsum'] * 1e6:.1f}", f"{r['tensordot'] * 1e6:.1f}", f"{r['ratio']:.2f}")
    return rows, table


def dense_solves(sizes, repeats: int, rounds: int) -> tuple:
    table = harness.Table(["n", "one LU us", "two solves us", "one LU / two solves"],
                          title="Both message systems of an n x n chain: one LU against two numpy.linalg.solve "
                                "(median wall per call)")
    rng = np.random.default_rng(2)
    rows = []
    for n in sizes:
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

        r = pair(lu, two, ("one LU", "two solves"), repeats, rounds)
        rows.append({"n": n, **r})
        table.add(n, f"{r['one LU'] * 1e6:.1f}", f"{r['two solves'] * 1e6:.1f}", f"{r['ratio']:.2f}")
    return rows, table


def main(argv=None) -> int:
    parser = harness.parser(__doc__, repeats=40, rounds=5, quick="fewer calls and sizes")
    args = harness.parse_args(parser, argv)
    quick = args.quick
    if quick:
        args.repeats, args.rounds = 5, 2
    figures, tables = {}, []
    for key, (rows, table) in (
            ("executor", executor(args.repeats, args.rounds)),
            ("planning", planning((2, 3) if quick else (2, 3, 4, 5, 7))),
            ("blas", blas((4, 32) if quick else (4, 8, 16, 25, 32, 64, 128), args.repeats, args.rounds)),
            ("dense solves", dense_solves((8, 64) if quick else (8, 16, 36, 64, 144, 400),
                                          max(args.repeats // 10, 5), args.rounds))):
        figures[key] = rows
        tables.append(table.markdown().replace("# ", "## ", 1))
        print()
    if args.out:
        text = "# The contraction executor's and the dense solves' thresholds\n\n" + "\n\n".join(tables)
        for path in harness.write_results("contraction_choices", figures, text, args.out, args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
