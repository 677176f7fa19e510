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

Each N runs in its own subprocess (clean caches and a clean peak RSS):

``groups``      hyperedges: reward groups, one per cell
``distinct``    distinct sub-networks (groups equal up to renaming share one
                compiled network)
``max states``  joint states of the largest group's sub-network
``first s``     the first EM iteration, compilation included
``s/iter``      median wall time of iterations 2..K (E-step + M-step)
``peak MB``     peak resident set size of the subprocess (``getrusage``
                maxrss) and, in brackets, its growth over the RSS after imports
``value/agent`` exact value of the policy after K iterations, divided by N
``one-node``    the best open-loop joint policy (exact, see
                ``benchmarks/nd_files.py: best_one_node``), per agent

and the fitted exponent ``b`` of ``s/iter ~ groups^b`` (least squares on
log-log), target <= 1.2.

Usage::

    OPENBLAS_NUM_THREADS=1 python benchmarks/nd_scaling.py [--sizes 5 10 20 50 100 200] [--iterations 300]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices on a shared machine: threads only contend

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.em import run_em  # noqa: E402
from decpomdp.inference.locality import components  # noqa: E402
from decpomdp.models.builtins.sensors import layout, sensor_network  # noqa: E402

SIZES = [5, 10, 20, 50, 100, 200]
ITERATIONS = 300


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def build(kind: str, n: int, cells_per_target=None):
    if kind == "chain":
        return sensor_network(layout("chain", n), cells_per_target=cells_per_target or 3)
    rows = max(1, int(round(math.sqrt(n))))
    cols = max(1, int(round(n / rows)))
    return sensor_network(layout("grid", rows, cols), cells_per_target=cells_per_target or 1)


def one(kind: str, n: int, iterations: int, cells_per_target=None, baseline: bool = True) -> dict:
    """Measure one size (run in a subprocess by :func:`main`)."""
    base_rss = rss_mb()
    t = time.perf_counter()
    m = build(kind, n, cells_per_target)
    build_s = time.perf_counter() - t
    start = dp.random_policy(m, 2, seed=0)
    t = time.perf_counter()
    comps = components(m, start)
    components_s = time.perf_counter() - t
    r = run_em(m, start, max_iter=iterations, tol=-1.0, accelerate="none")  # one E-step per record
    seconds = [h.seconds for h in r.history]
    # Record k is made after the E-step of iteration k; consecutive records
    # differ by one M-step and one E-step.
    per_iter = [b - a for a, b in zip(seconds, seconds[1:])]
    row = dict(
        kind=kind, n=m.n_agents, groups=len(comps), distinct=len({id(c.model) for c in comps}),
        max_states=max(c.size for c in comps), build_s=build_s, components_s=components_s,
        first_s=seconds[0], per_iter=statistics.median(per_iter) if per_iter else float("nan"),
        iterations=len(per_iter), value=r.history[-1].value, start_value=r.history[0].value,
        final_value=r.value,
    )
    if baseline:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from nd_files import best_one_node

        row["one_node"] = best_one_node(m)[0]
    row["peak_mb"] = rss_mb()
    row["base_mb"] = base_rss
    return row


def fit_exponent(xs, ys) -> float:
    """Least-squares slope of log(y) on log(x)."""
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    return float(np.polyfit(lx, ly, 1)[0])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=SIZES)
    parser.add_argument("--iterations", type=int, default=ITERATIONS)
    parser.add_argument("--layout", choices=["chain", "grid"], default="chain")
    parser.add_argument("--cells-per-target", type=int, default=None)
    parser.add_argument("--no-baseline", action="store_true", help="skip the best one-node policy")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)  # internal: measure one size, print JSON
    args = parser.parse_args(argv)
    if args.one is not None:
        print(json.dumps(one(args.layout, args.one, args.iterations, args.cells_per_target, not args.no_baseline)))
        return 0
    print(f"sensor networks on a {args.layout}, 2-node controllers, random start seed 0, {args.iterations} EM "
          f"iterations; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}; one subprocess per size")
    head = (f"{'N':>4s} {'groups':>6s} {'distinct':>8s} {'max states':>10s} {'first s':>8s} {'s/iter':>8s} "
            f"{'peak MB':>15s} {'value/agent':>11s} {'start':>7s} {'one-node':>8s}")
    print(head)
    print("-" * len(head))
    rows = []
    for n in args.sizes:
        cmd = [sys.executable, __file__, "--one", str(n), "--iterations", str(args.iterations), "--layout", args.layout]
        if args.cells_per_target:
            cmd += ["--cells-per-target", str(args.cells_per_target)]
        if args.no_baseline:
            cmd.append("--no-baseline")
        out = subprocess.run(cmd, capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(r)
        one_node = f"{r['one_node'] / r['n']:8.3f}" if "one_node" in r else f"{'-':>8s}"
        print(f"{r['n']:4d} {r['groups']:6d} {r['distinct']:8d} {r['max_states']:10d} {r['first_s']:8.3f} "
              f"{r['per_iter']:8.4f} {r['peak_mb']:7.1f} (+{r['peak_mb'] - r['base_mb']:5.1f}) "
              f"{r['final_value'] / r['n']:11.3f} {r['start_value'] / r['n']:7.3f} {one_node}", flush=True)
    if len(rows) >= 2:
        b = fit_exponent([r["groups"] for r in rows], [r["per_iter"] for r in rows])
        big = [r for r in rows if r["groups"] >= 10]
        tail = (f"; {fit_exponent([r['groups'] for r in big], [r['per_iter'] for r in big]):.2f} over groups >= 10"
                if 2 <= len(big) < len(rows) else "")
        print(f"fitted exponent of s/iter vs groups (log-log least squares): {b:.2f}{tail} (target <= 1.2)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
