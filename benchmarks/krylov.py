"""scipy's Krylov solvers on the sparse engine's message systems: BiCGSTAB against restarted GMRES.

The linear-solve layer (:mod:`decpomdp.inference.linear`) solves the sparse
engine's message systems with scipy's BiCGSTAB, restarted GMRES as a second
try.  (It replaced a hand-written restarted GMRES, measured slower than
BiCGSTAB by an earlier version of this script and since retired.)  For the
policies entering iterations ``--at`` of an EM run on Mars rovers (3 nodes),
each solver solves the values message ``(I - gamma P) x = r`` with the ILU
and the coarse-state preconditioners to the same 2-norm residual, side by
side (:func:`harness.side_by_side`, ``--rounds`` rounds of ``--repeats``
solves each), and the table gives median wall milliseconds per solve,
operator products and the residual's maximum norm reached.

The joint chain, the reward table and the preconditioners
(:mod:`decpomdp.inference.block_chain`) are this benchmark's subject: it
takes the chain from the sparse engine of ``dp.plan(model, policy,
"sparse").engine`` and builds the preconditioners directly.

Usage::

    python benchmarks/krylov.py [--model Mars.dpomdp] [--nodes 3] [--at 0 300] [--repeats 4] [--rounds 5] [--gamma 0.9]
        [--threshold 1e-11] [--out DIR] [--quick]
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import sys  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.em import run_em  # noqa: E402
from decpomdp.inference import reward_scale  # noqa: E402
from decpomdp.inference.block_chain import CoarseStates, IncompleteLU  # noqa: E402

PROBLEMS = harness.PROBLEMS
SOLVERS = ("gmres", "bicgstab")


def main(argv=None) -> int:
    parser = harness.parser(__doc__, repeats=4, rounds=5, quick="iterations 0 and 3, 2 rounds of 1 solve")
    parser.add_argument("--model", default="Mars.dpomdp", help="file in ../shared/problems")
    parser.add_argument("--nodes", type=int, default=3)
    parser.add_argument("--at", type=int, nargs="+", default=[0, 300])
    parser.add_argument("--gamma", type=float, default=0.9)
    parser.add_argument("--threshold", type=float, default=1e-11, help="2-norm residual every solver stops at")
    args = harness.parse_args(parser, argv)
    harness.quick_defaults(parser, args, at=[0, 3], repeats=1, rounds=2)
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
    table = harness.Table(["iteration", "precond.", "scipy GMRES", "scipy BiCGSTAB", "GMRES / BiCGSTAB"],
                          title=f"{args.model}, {args.nodes} nodes, gamma {args.gamma:g}: the values message",
                          note=f"Every solver to a 2-norm residual of {args.threshold:g}; ms per solve (median wall "
                               f"of {args.repeats} x {args.rounds}, side by side), operator products, max-norm "
                               "residual.")
    g = args.gamma
    rows = []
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
                "gmres": lambda: spla.gmres(A, b, rtol=0.0, atol=args.threshold, restart=60, maxiter=100, M=M)[0],
                "bicgstab": lambda: spla.bicgstab(A, b, rtol=0.0, atol=args.threshold, maxiter=1000, M=M)[0],
            }
            times = harness.side_by_side(runs, args.repeats, args.rounds, baseline="bicgstab")
            row = {"iteration": at, "preconditioner": name}
            cells = []
            for key, fn in runs.items():
                products[0] = 0
                x = fn()
                residual = float(np.abs(b - (x - g * (P @ x))).max())
                row[key] = {**times[key].as_dict(), "products": products[0], "residual": residual}
                cells.append(f"{times[key].median_wall * 1e3:.2f} ms, {products[0]}, {residual:.1e}")
            rows.append(row)
            table.add(at, name, *cells, f"{times['gmres'].ratio_wall:.2f}")
    if args.out:
        for path in harness.write_results("krylov", rows, table.markdown(), args.out, args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
