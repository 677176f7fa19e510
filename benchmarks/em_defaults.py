"""The measurements behind EM's documented defaults (README, "Defaults, measured").

1. Random starts: final Dec-Tiger values from uniform-then-normalised starts
   (``FSC.random``, the default) against Dirichlet(1) starts, same seeds.
2. Plateaus: the relative likelihood change per iteration along long runs
   (``tol=-1``, never stopped), at selected iterations, with the value there;
   it shows why a loose tolerance stops early.

    python benchmarks/em_defaults.py                 # Dec-Tiger parts (about a minute)
    python benchmarks/em_defaults.py --mars          # also Mars rovers, 2 nodes (about 10 minutes)
    python benchmarks/em_defaults.py --quick         # 2 seeds, 300 iterations: checks the script

``--out DIR`` writes ``em_defaults.json`` and ``.md`` there (:func:`harness.write_results`).
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import sys  # noqa: E402

import numpy as np  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.em import run_em  # noqa: E402
from decpomdp.solver import restart_seeds  # noqa: E402

PROBLEMS = harness.PROBLEMS
CHECKPOINTS = [100, 300, 1000, 2000, 3000, 4000, 5000, 6000]


def dirichlet_start(model, nodes, rng):
    return dp.JointPolicy([
        dp.FSC(rng.dirichlet(np.ones(nodes)), rng.dirichlet(np.ones(a.action.size), size=nodes),
               rng.dirichlet(np.ones(nodes), size=(nodes, a.observation.size)))
        for a in model.agents
    ])


def starts_study(seeds: int, iterations: int) -> tuple:
    m = dp.models.dectiger()
    table = harness.Table(["start", "nodes", "values (sorted)", "beats -19"],
                          title=f"1. Dec-Tiger final values, {seeds} seeds, {iterations} iterations, tol 1e-13")
    rows = []
    for nodes in (3, 5):
        for name, make in (("uniform", lambda rng: dp.random_policy(m, nodes, seed=rng)),
                           ("dirichlet", lambda rng: dirichlet_start(m, nodes, rng))):
            values = sorted(run_em(m, make(np.random.default_rng(s)), max_iter=iterations, tol=1e-13,
                                   accelerate="none").value
                            for s in range(seeds))
            beats = sum(v > -19 for v in values)
            rows.append({"start": name, "nodes": nodes, "values": values, "beats -19": beats, "seeds": seeds})
            table.add(name, nodes, " ".join(f"{v:.1f}" for v in values), f"{beats}/{seeds}")
    return rows, table


def plateau_study(model, nodes: int, restarts: int, iterations: int, label: str) -> tuple:
    shown = [i for i in CHECKPOINTS if i <= iterations]
    table = harness.Table(["restart"] + [str(i) for i in shown],
                          title=f"2. {label}, {nodes} nodes: value (relative likelihood change) at iterations")
    rows = []
    for k, child in enumerate(restart_seeds(0, restarts)):
        r = run_em(model, dp.random_policy(model, nodes, seed=np.random.default_rng(child)),
                   max_iter=iterations, tol=-1, accelerate="none")
        L = np.array([h.likelihood for h in r.history])
        rel = np.abs(np.diff(L)) / L[:-1]
        at = [{"iteration": i, "value": r.history[i].value, "change": float(rel[i - 1])} for i in shown if i < len(L)]
        rows.append({"model": label, "nodes": nodes, "restart": k, "at": at})
        table.add(k, *[f"{c['value']:.3f} ({c['change']:.1e})" for c in at])
    return rows, table


def main(argv=None) -> int:
    parser = harness.parser(__doc__, quick="2 seeds and 300 iterations in part 1, one 300-iteration run in part 2")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--mars", action="store_true", help="also the Mars rovers plateau study (slow)")
    args = harness.parse_args(parser, argv)
    quick = args.quick
    harness.quick_defaults(parser, args, seeds=2)
    figures, tables = {}, []
    figures["starts"], table = starts_study(args.seeds, 300 if quick else 4000)
    tables.append(table)
    print()
    figures["plateaus"], table = plateau_study(dp.models.dectiger(), 4, 1 if quick else 4, 300 if quick else 4000,
                                               "Dec-Tiger")
    tables.append(table)
    if args.mars:
        if not (PROBLEMS / "Mars.dpomdp").exists():
            print(f"Mars.dpomdp not found in {PROBLEMS}", file=sys.stderr)
            return 2
        print()
        rows, table = plateau_study(dp.load(PROBLEMS / "Mars.dpomdp", discount=0.9), 2, 1 if quick else 2,
                                    300 if quick else 6000, "Mars rovers")
        figures["plateaus"] += rows
        tables.append(table)
    if args.out:
        text = "# The measurements behind EM's defaults\n\n" + "\n\n".join(
            t.markdown().replace("# ", "## ", 1) for t in tables)
        for path in harness.write_results("em_defaults", figures, text, args.out, args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
