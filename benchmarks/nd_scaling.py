"""Time per EM iteration vs number of agents on sensor networks (ND-POMDP locality).

Sensor-network target tracking (:func:`decpomdp.models.sensor_network`) on a
**chain** of N sensors (``layout("chain", N)``) with the builder's defaults:
targets own 3 consecutive cells each (:func:`~decpomdp.models.builtins.sensors.partition_cells`),
cycle motion with an "elsewhere" value (4 values per target), reward 80 per
tracked target, scan cost 1, idle actions, uniform start, discount 0.9.
2-node controllers, one random start (``dp.random_policy(m, 2, seed=0)``).

Why a chain: every cell's reward then depends on its two sensors, and each
sensor observes at most two targets, so every reward group's sub-network has
at most 2 agents and 16 joint states whatever N is - the work per hyperedge
is constant and the iteration time should grow linearly with the number of
hyperedges (N - 1).  ``--layout grid`` uses a sqrt(N) x sqrt(N) grid instead
with one target per cell (``--cells-per-target``, default 1 there): with the
depth-first territories of several cells that the chain uses, a grid sensor
sees up to four winding territories and a group up to 4096 joint states, so
the per-group cost, not the number of groups, dominates.

Each N runs in a fresh process of its own (clean caches and a clean peak RSS,
:func:`harness.in_processes`); the reward groups are the plan's
(``dp.plan(model, policy).groups``):

``groups``      hyperedges: reward groups, one per cell
``distinct``    distinct sub-networks (groups equal up to renaming share one
                compiled network)
``max states``  joint states of the largest group's sub-network
``first s``     the first EM iteration, compilation included
``s/iter``      median wall time of iterations 2..K (E-step + M-step); the
                JSON also has the run's CPU seconds per iteration
``peak MB``     peak resident set size of the subprocess (``getrusage``
                maxrss) and, in brackets, its growth over the RSS after imports
``value/agent`` exact value of the policy after K iterations, divided by N
``one-node``    the best open-loop joint policy (exact, see
                ``benchmarks/nd_files.py: best_one_node``), per agent

and the fitted exponent ``b`` of ``s/iter ~ groups^b`` (least squares on
log-log), target <= 1.2.

Usage::

    python benchmarks/nd_scaling.py [--sizes 5 10 20 50 100 200] [--iterations 300] [--layout chain|grid]
        [--cells-per-target C] [--no-baseline] [--out DIR] [--quick]
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.em import run_em  # noqa: E402

SIZES = [5, 10, 20, 50, 100, 200]
ITERATIONS = 300


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def build(kind: str, n: int, cells_per_target=None):
    if kind == "chain":
        return dp.models.sensor_network(dp.models.layout("chain", n), cells_per_target=cells_per_target or 3)
    rows = max(1, int(round(math.sqrt(n))))
    cols = max(1, int(round(n / rows)))
    return dp.models.sensor_network(dp.models.layout("grid", rows, cols), cells_per_target=cells_per_target or 1)


def one(kind: str, n: int, iterations: int, cells_per_target=None, baseline: bool = True) -> dict:
    """Measure one size (run in a fresh process by :func:`main`)."""
    base_rss = rss_mb()
    built = harness.timed(build, kind, n, cells_per_target)
    m = built.value
    start = dp.random_policy(m, 2, seed=0)
    planned = harness.timed(dp.plan, m, start)
    groups = planned.value.groups
    run = harness.timed(run_em, m, start, max_iter=iterations, tol=-1.0, accelerate="none")  # one E-step per record
    r = run.value
    seconds = [h.seconds for h in r.history]
    # Record k is made after the E-step of iteration k; consecutive records
    # differ by one M-step and one E-step.
    per_iter = [b - a for a, b in zip(seconds, seconds[1:])]
    row = dict(
        kind=kind, n=m.n_agents, groups=len(groups), distinct=len({id(g.plan.engine.model) for g in groups}),
        max_states=max(g.plan.joint_states for g in groups), build_s=built.wall, plan_s=planned.wall,
        first_s=seconds[0], per_iter=statistics.median(per_iter) if per_iter else float("nan"),
        cpu_per_iter=run.cpu / max(len(per_iter), 1), iterations=len(per_iter), value=r.history[-1].value,
        start_value=r.history[0].value, final_value=r.value,
    )
    if baseline:
        from nd_files import best_one_node  # beside this file (the harness put it on the path)

        row["one_node"] = best_one_node(m)[0]
    row["peak_mb"] = rss_mb()
    row["base_mb"] = base_rss
    return row


def fit_exponent(xs, ys) -> float:
    """Least-squares slope of log(y) on log(x)."""
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    return float(np.polyfit(lx, ly, 1)[0])


def main(argv=None) -> int:
    parser = harness.parser(__doc__, quick="5 and 10 agents, 20 iterations")
    parser.add_argument("--sizes", type=int, nargs="*", default=SIZES)
    parser.add_argument("--iterations", type=int, default=ITERATIONS)
    parser.add_argument("--layout", choices=["chain", "grid"], default="chain")
    parser.add_argument("--cells-per-target", type=int, default=None)
    parser.add_argument("--no-baseline", action="store_true", help="skip the best one-node policy")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)  # measure one size here, print JSON
    args = harness.parse_args(parser, argv)
    harness.quick_defaults(parser, args, sizes=[5, 10], iterations=20)
    if args.one is not None:
        print(json.dumps(one(args.layout, args.one, args.iterations, args.cells_per_target, not args.no_baseline)))
        return 0
    table = harness.Table(
        ["N", "groups", "distinct", "max states", "first s", "s/iter", "peak MB", "value/agent", "start", "one-node"],
        title=f"Sensor networks on a {args.layout}: time per EM iteration against the number of agents",
        note=f"2-node controllers, random start seed 0, {args.iterations} EM iterations; one fresh process per size.")
    rows = []

    def show(job, r):
        rows.append(r)
        one_node = f"{r['one_node'] / r['n']:.3f}" if "one_node" in r else "-"
        table.add(r["n"], r["groups"], r["distinct"], r["max_states"], f"{r['first_s']:.3f}", f"{r['per_iter']:.4f}",
                  f"{r['peak_mb']:.1f} (+{r['peak_mb'] - r['base_mb']:.1f})", f"{r['final_value'] / r['n']:.3f}",
                  f"{r['start_value'] / r['n']:.3f}", one_node)

    jobs = [(args.layout, n, args.iterations, args.cells_per_target, not args.no_baseline) for n in args.sizes]
    harness.in_processes(one, jobs, workers=1, on_result=show, fresh=True)
    figures = {"rows": rows, "exponent": None}
    if len(rows) >= 2:
        b = fit_exponent([r["groups"] for r in rows], [r["per_iter"] for r in rows])
        figures["exponent"] = b
        big = [r for r in rows if r["groups"] >= 10]
        tail = (f"; {fit_exponent([r['groups'] for r in big], [r['per_iter'] for r in big]):.2f} over groups >= 10"
                if 2 <= len(big) < len(rows) else "")
        table.text(f"fitted exponent of s/iter vs groups (log-log least squares): {b:.2f}{tail} (target <= 1.2)")
    if args.out:
        for path in harness.write_results("nd_scaling", figures, table.markdown(), args.out, args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
