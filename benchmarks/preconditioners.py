"""Krylov steps per message on the sparse engine, by preconditioner, along an EM run.

The measurements behind the sparse engine's solver choices
(:mod:`decpomdp.inference.block_chain`, :data:`decpomdp.inference.engines.sparse.ANCHOR_EVERY`
and ``MESSAGE_TOL``):
for the policies entering iterations ``--at`` of an EM run from a random
start (seed 0), the operator products the Krylov solve of
:mod:`decpomdp.inference.linear` takes for the values message
(``(I - gamma P) x = r``) and the occupancy message (its transpose), with

* no preconditioner,
* the coarse-state two-level preconditioner (:class:`CoarseStates`),
* the incomplete LU of the same policy and of the policy ``--age``
  iterations earlier (:class:`IncompleteLU`, an EM run's anchor).

Also the time to factorise the ILU and its fill (entries of L and U; the
joint chain itself has 246,240 on Mars rovers with 3 nodes); ``--drop-tol``
and ``--fill-factor`` try other ILU settings.  ``--eig`` adds, per policy, how many eigenvalues of the joint chain exceed 0.6
in modulus and the smallest share of the 12 leading eigenvectors' norm that
lies in the node-constant vectors (the coarse space).  ``--accuracy`` prints
the likelihood's error at several solve tolerances, first order
(``s0 . beta``) against the bilinear form the E-step returns.

The preconditioners, the joint chain and the linear-solve layer
(:mod:`decpomdp.inference.block_chain`, :mod:`decpomdp.inference.linear`) are
this benchmark's subject: it takes the chain from the sparse engine of
``dp.plan(model, policy, "sparse").engine`` and builds the solvers and
preconditioners directly (the ILU's fill is read from its scipy factor).

Usage::

    python benchmarks/preconditioners.py [--model Mars.dpomdp] [--nodes 3] [--at 0 1000 2000] [--age 25] [--tol 1e-10]
        [--drop-tol 1e-3] [--fill-factor 5] [--eig] [--accuracy] [--out DIR] [--quick]
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import sys  # noqa: E402

import numpy as np  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.em import run_em  # noqa: E402
from decpomdp.inference import reward_scale  # noqa: E402
from decpomdp.inference.linear import MESSAGE_TOL, DiscountedSystem  # noqa: E402
from decpomdp.inference.block_chain import CoarseStates, IncompleteLU  # noqa: E402

PROBLEMS = harness.PROBLEMS


def steps(make, preconditioner, reward, start, tol) -> tuple:
    """Operator products of the values and the occupancy solves (residual checks included).

    ``make(preconditioner, count)`` builds the solver; its operators call
    ``count("v")`` (values) and ``count("o")`` (occupancy) at every product.
    """
    calls = {"v": 0, "o": 0}
    solver = make(preconditioner, lambda key: calls.__setitem__(key, calls[key] + 1))
    solver.values(reward, tol)
    solver.occupancy(start, tol)
    return calls["v"], calls["o"]


def spectrum(net, t) -> tuple:
    """(eigenvalues above 0.6 in modulus, least node-constant share of the 12 leading eigenvectors)."""
    P = net.chain.matrices(t)[0].toarray()
    values, vectors = np.linalg.eig(P)
    order = np.argsort(-np.abs(values))
    shares = []
    for i in order[:12]:
        v = vectors[:, i].reshape(net.S, net.JN)
        shares.append(np.linalg.norm(v.mean(axis=1)) * np.sqrt(net.JN) / np.linalg.norm(v))
    return int((np.abs(values) > 0.6).sum()), float(min(shares))


def main(argv=None) -> int:
    parser = harness.parser(__doc__, quick="iterations 0 and 3 of the run, the older anchor 2 iterations back")
    parser.add_argument("--model", default="Mars.dpomdp", help="file in ../shared/problems")
    parser.add_argument("--nodes", type=int, default=3)
    parser.add_argument("--at", type=int, nargs="+", default=[0, 1000, 2000], help="iterations of the run")
    parser.add_argument("--age", type=int, default=25, help="age of the older ILU anchor (iterations)")
    parser.add_argument("--tol", type=float, default=MESSAGE_TOL)
    parser.add_argument("--drop-tol", type=float, help="of the ILU (default: the engine's, by the chain's density)")
    parser.add_argument("--fill-factor", type=float, help="of the ILU (default: the engine's)")
    parser.add_argument("--eig", action="store_true", help="also the chain's leading eigenvalues")
    parser.add_argument("--accuracy", action="store_true", help="also the likelihood's error against the tolerance")
    args = harness.parse_args(parser, argv)
    harness.quick_defaults(parser, args, at=[0, 3], age=2)

    # A flag given sets the factors of sparse and of dense chains alike.
    if args.drop_tol is not None:
        IncompleteLU.DROP_TOL = IncompleteLU.DENSE_DROP_TOL = args.drop_tol
    if args.fill_factor is not None:
        IncompleteLU.FILL_FACTOR = IncompleteLU.DENSE_FILL_FACTOR = args.fill_factor
    path = PROBLEMS / args.model
    if not path.is_file():
        print(f"error: {path} not found", file=sys.stderr)
        return 1
    model = dp.load(path, discount=0.9)
    scale = reward_scale(model)
    wanted = {i for a in args.at for i in (a, a - args.age) if i >= 0}
    policies = {}
    run_em(model, dp.random_policy(model, nodes=args.nodes, seed=0), max_iter=max(args.at), tol=-1, accelerate="none",
           callback=lambda record, policy: policies.__setitem__(record.iteration, policy)
           if record.iteration in wanted else None)

    first = policies[min(policies)]
    engine = dp.plan(model, first, "sparse").engine
    drop_tol, fill = IncompleteLU.settings(engine.network.chain.matrices(engine.network.tables(
        engine.moore_tables(first)))[0])  # by the chain's density
    table = harness.Table(
        ["iteration", "none", "coarse", "ILU, same", f"ILU, {args.age} old", "ILU ms (CPU ms)", "ILU fill"]
        + (["eig > 0.6", "node-constant share"] if args.eig else []),
        title=f"{args.model}, {args.nodes} nodes: Krylov steps per message by preconditioner",
        note=f"EM from random_policy(seed 0); Krylov solves to {args.tol:g}; operator products per message, values / "
             f"occupancy; ILU drop_tol {drop_tol:g}, fill_factor {fill:g}; the ILU's factorisation in wall (CPU) ms.")
    gamma = scale.gamma
    rows = []
    for at in args.at:
        policy = policies[at]
        engine = dp.plan(model, policy, "sparse").engine
        net = engine.network
        t = net.tables(engine.moore_tables(policy))
        reward, start = net.reward_table(t, scale.rmin, scale.span), net.initial_table(t)
        P, PT = net.chain.matrices(t)
        shape = (net.S, net.JN)

        def solver(preconditioner, count):
            def backup(x):
                count("v")
                return (P @ x.reshape(-1)).reshape(shape)

            def forward(x):
                count("o")
                return (PT @ x.reshape(-1)).reshape(shape)

            return DiscountedSystem(gamma, shape, backup, forward, preconditioner=preconditioner, methods=("krylov",))

        factorised = harness.timed(IncompleteLU, P, gamma)
        ilu = factorised.value
        lu = ilu._ilu  # scipy's SuperLU of the preconditioner: its fill
        cells = [steps(solver, None, reward, start, args.tol),
                 steps(solver, CoarseStates(P, gamma), reward, start, args.tol),
                 steps(solver, ilu, reward, start, args.tol)]
        old = policies.get(at - args.age)
        if old is not None:
            old_ilu = IncompleteLU(net.chain.matrices(net.tables(engine.moore_tables(old)))[0], gamma)
            cells.append(steps(solver, old_ilu, reward, start, args.tol))
        else:
            cells.append(None)
        row = {"iteration": at, "none": cells[0], "coarse": cells[1], "ILU same": cells[2], "ILU old": cells[3],
               "ILU wall": factorised.wall, "ILU cpu": factorised.cpu, "ILU fill": lu.L.nnz + lu.U.nnz}
        text = ["" if c is None else f"{c[0]} / {c[1]}" for c in cells]
        extra = []
        if args.eig:
            count, share = spectrum(net, t)
            row.update({"eigenvalues above 0.6": count, "node-constant share": share})
            extra = [count, f"{share:.3f}"]
        rows.append(row)
        table.add(at, *text, f"{factorised.wall * 1e3:.1f} ({factorised.cpu * 1e3:.1f})", row["ILU fill"], *extra)
    figures = {"model": args.model, "nodes": args.nodes, "drop_tol": drop_tol, "fill_factor": fill, "rows": rows}
    text = table.markdown()

    if args.accuracy:
        policy = policies[args.at[0]]
        engine = dp.plan(model, policy, "sparse").engine
        _, _, _, exact, _ = engine.messages(policy, scale, tol=1e-13)
        print()
        accuracy = harness.Table(["tol", "s0 . beta", "bilinear"],
                                 title=f"Likelihood error at iteration {args.at[0]} against a solve to 1e-13")
        figures["accuracy"] = []
        for tol in (1e-5, 1e-8, 1e-10):
            t, _, beta, likelihood, _ = engine.messages(policy, scale, tol=tol)
            first = float(np.sum(engine.network.initial_table(t) * beta))
            figures["accuracy"].append({"tol": tol, "first order": abs(first - exact),
                                        "bilinear": abs(likelihood - exact)})
            accuracy.add(f"{tol:.0e}", f"{abs(first - exact):.1e}", f"{abs(likelihood - exact):.1e}")
        text += "\n\n" + accuracy.markdown().replace("# ", "## ", 1)
    if args.out:
        for path in harness.write_results("preconditioners", figures, text, args.out, args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
