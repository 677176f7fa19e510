"""Time one exact policy evaluation on every built-in model.

For each built-in model and controller size (nodes per agent), build a random
joint policy, evaluate it once to warm the compiled-contraction cache, then
report the median wall time (and CPU time) of further :func:`decpomdp.evaluate`
calls, in milliseconds (:func:`harness.side_by_side`: ``--repeats`` calls in
each of ``--rounds`` rounds).

Usage::

    python benchmarks/evaluation_speed.py [--nodes 1 2 3 4] [--repeats 7] [--rounds 1] [--out DIR] [--quick]

The largest cells are dominated by the dense LU solve, so they depend on the
BLAS's threading: the harness pins it to one thread unless
``OPENBLAS_NUM_THREADS`` is set.
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import sys  # noqa: E402

import decpomdp as dp  # noqa: E402

MODELS = {
    "dectiger": lambda: dp.models.dectiger(),
    "dectiger-3": lambda: dp.models.dectiger(3),
    "dectiger-4": lambda: dp.models.dectiger(4),
    "broadcast": lambda: dp.models.broadcast_channel(),
    "recycling": lambda: dp.models.recycling_robots(),
    "meeting": lambda: dp.models.meeting_grid(2),
    "meeting-3": lambda: dp.models.meeting_grid(3),
}


def time_evaluation(model, nodes: int, repeats: int, rounds: int = 1, seed: int = 0) -> dict:
    """Warm :func:`decpomdp.evaluate` of a random policy: its timings and the interface size.

    Examples
    --------
    >>> row = time_evaluation(dp.models.dectiger(), nodes=1, repeats=2)
    >>> row["size"], row["calls"]
    (2, 2)
    """
    policy = dp.random_policy(model, nodes=nodes, seed=seed)
    times = harness.side_by_side({"evaluate": lambda: dp.evaluate(model, policy)}, repeats, rounds)["evaluate"]
    return {"nodes": nodes, "size": model.n_states * nodes ** model.n_agents, **times.as_dict()}


def main(argv=None) -> int:
    parser = harness.parser(__doc__, repeats=7, rounds=1, quick="two models, 1 and 2 nodes, 2 calls")
    parser.add_argument("--nodes", type=int, nargs="+", default=[1, 2, 3, 4], help="nodes per agent")
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    args = harness.parse_args(parser, argv)
    if args.quick:
        harness.quick_defaults(parser, args, models=["dectiger", "broadcast"], nodes=[1, 2], repeats=2)

    table = harness.Table(["model", "states"] + [f"{n} node{'s' if n > 1 else ''}" for n in args.nodes],
                          title="Exact evaluation: warm dp.evaluate per call",
                          note=f"Median wall ms of {args.repeats} x {args.rounds} calls (median CPU ms), interface "
                               "size |S| x |N|^agents in brackets.")
    rows = []
    for name in args.models:
        model = MODELS[name]()
        cells = []
        for n in args.nodes:
            r = time_evaluation(model, n, args.repeats, args.rounds)
            rows.append({"model": name, "states": model.n_states, **r})
            cells.append(f"{r['median_wall'] * 1e3:.3f} ({r['median_cpu'] * 1e3:.3f}) [{r['size']}]")
        table.add(name, model.n_states, *cells)
    if args.out:
        for path in harness.write_results("evaluation_speed", rows, table.markdown(), args.out, args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
