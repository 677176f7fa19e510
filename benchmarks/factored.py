"""The factored (Boyen-Koller) engine on fire fighting: accuracy, time per iteration, quality at scale.

Three tables (issue 13), printed and written to ``benchmarks/results/factored.md``
(numbers also in ``factored.json``):

1. **Accuracy** for N = 2, 3, 4 agents: plain EM with the exact engine and with
   the factored engine (default clusters) from the same random starts and for
   the same iterations; the *exact* value of each run's final policy, the best
   of each, their gap in per cent, and the error of the approximate likelihood
   at every iteration of the factored runs (relative, against the exact
   likelihood of the same policy): its median and maximum.
2. **Time per E-step** of the factored engine, N = 5 .. 50 (median of
   ``--repeat``), the exact engine's where it fits, and the fitted exponent of
   time against N from 5 to 50.
3. **Quality at scale** for N = 5, 10, 20, 30, 50: the simulated value
   (``--episodes``, 95% interval) of the EM policy (``dp.solve``, default
   settings but ``--restarts``/``--max-iter``), of the hand-written baseline
   (:func:`decpomdp.controllers.baseline_policy`) and of the best of the
   random starts, each simulated with the same episodes and seed.

Run ``OPENBLAS_NUM_THREADS=1 python benchmarks/factored.py`` (about 20 minutes on
two cores; ``--quick`` for a smaller run).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import decpomdp as dp
from decpomdp.controllers import baseline_policy
from decpomdp.em import m_step
from decpomdp.em.restarts import start_policy
from decpomdp.inference import reward_scale
from decpomdp.inference.engines.factored import FactoredEngine

RESULTS = Path(__file__).resolve().parent / "results"
GAMMA = 0.9


def exact_likelihood(model, policy, scale) -> float:
    return scale.likelihood(dp.evaluate(model, policy))  # Theorem 1 backwards


def accuracy(houses: int, starts: int, iters: int) -> dict:
    """Plain EM from the same starts with the exact and the factored engine."""
    m = dp.models.firefighting(houses)
    scale = reward_scale(m, GAMMA)
    exact_values, approx_values, errors = [], [], []
    t_exact = t_approx = 0.0
    for seed in range(starts):
        start = dp.random_policy(m, 2, seed=seed)
        pol = start
        t0 = time.perf_counter()
        for _ in range(iters):
            pol = m_step(pol, dp.e_step(m, pol).counts)
        t_exact += time.perf_counter() - t0
        exact_values.append(dp.evaluate(m, pol))
        engine = FactoredEngine(m, start)
        pol = start
        for _ in range(iters):
            t0 = time.perf_counter()
            e = engine.e_step(pol, scale)
            t_approx += time.perf_counter() - t0
            truth = exact_likelihood(m, pol, scale)
            errors.append(abs(e.likelihood - truth) / truth)
            pol = m_step(pol, e.counts)
        approx_values.append(dp.evaluate(m, pol))
    best_exact, best_approx = max(exact_values), max(approx_values)
    return {"agents": houses, "states": 3 ** (houses + 1), "starts": starts, "iterations": iters,
            "exact EM best": best_exact, "factored EM best (exact value)": best_approx,
            "gap %": 100.0 * (best_exact - best_approx) / abs(best_exact),
            "per start gap % (median)": statistics.median(100.0 * (a - b) / abs(a)
                                                           for a, b in zip(exact_values, approx_values)),
            "likelihood error median": statistics.median(errors), "likelihood error max": max(errors),
            "exact s/iter": t_exact / (starts * iters), "factored s/iter": t_approx / (starts * iters)}


def timing(agents: int, repeat: int) -> dict:
    m = dp.models.firefighting(agents)
    pol = dp.random_policy(m, 2, seed=0)
    t0 = time.perf_counter()
    engine = FactoredEngine(m, pol)
    build = time.perf_counter() - t0
    scale = reward_scale(m, GAMMA)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        engine.e_step(pol, scale)
        times.append(time.perf_counter() - t0)
    row = {"agents": agents, "clusters": len(engine.clusters), "build s": build,
           "factored s/iter": statistics.median(times)}
    p = dp.plan(m, pol)
    if p.exact:
        t0 = time.perf_counter()
        for _ in range(repeat):
            p.engine.e_step(pol, scale)
        row["exact s/iter"] = (time.perf_counter() - t0) / repeat
        row["exact engine"] = p.name
    return row


def quality(agents: int, restarts: int, iters: int, episodes: int) -> dict:
    m = dp.models.firefighting(agents)
    settings = dp.Settings(nodes=2, restarts=restarts, max_iter=iters, seed=0, method="factored", episodes=0,
                           algorithm="em")
    t0 = time.perf_counter()
    result = dp.solve(m, settings)
    seconds = time.perf_counter() - t0

    def sim(policy):
        r = dp.simulate(m, policy, episodes=episodes, seed=1)
        return {"mean": r.mean, "half width": 1.96 * r.stderr}

    starts = [start_policy(m, 2, 0, k, restarts) for k in range(restarts)]
    best_start = max(starts, key=lambda p: dp.evaluate(m, p, method="factored"))
    return {"agents": agents, "restarts": restarts, "iterations": iters, "solve s": seconds,
            "approximate value": result.value, "EM policy": sim(result.policy),
            "baseline": sim(baseline_policy(m)), "best random start": sim(best_start)}


def fit_exponent(rows) -> float:
    n = np.log([r["agents"] for r in rows])
    t = np.log([r["factored s/iter"] for r in rows])
    return float(np.polyfit(n, t, 1)[0])


def interval(s) -> str:
    return f"{s['mean']:.2f} +- {s['half width']:.2f}"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer starts, iterations, sizes and episodes")
    ap.add_argument("--episodes", type=int, default=20000)
    ap.add_argument("--out", default=str(RESULTS / "factored"), help="path stem of the .md and .json written")
    args = ap.parse_args(argv)
    quick = args.quick
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)  # checked before the work
    for suffix in (".md", ".json"):
        out.with_suffix(suffix).touch()
    doc: dict = {"gamma": GAMMA, "nodes": 2}

    print("# The factored engine on fire fighting (2-node controllers, gamma 0.9)\n")
    print("## Accuracy: plain EM from the same starts, exact values of the final policies\n")
    rows = [accuracy(n, 2 if quick else 4, 15 if quick else 60) for n in (2, 3, 4)]
    doc["accuracy"] = rows
    lines = ["| agents | states | starts x iters | exact EM best | factored EM best | gap | median gap per start "
             "| likelihood error (median / max) | s/iter exact | s/iter factored |", "|" + "---|" * 10]
    for r in rows:
        lines.append(f"| {r['agents']} | {r['states']} | {r['starts']} x {r['iterations']} | {r['exact EM best']:.4f} "
                     f"| {r['factored EM best (exact value)']:.4f} | {r['gap %']:.2f}% | "
                     f"{r['per start gap % (median)']:.2f}% | {r['likelihood error median']:.2%} / "
                     f"{r['likelihood error max']:.2%} | {r['exact s/iter'] * 1e3:.1f} ms | "
                     f"{r['factored s/iter'] * 1e3:.0f} ms |")
    accuracy_table = "\n".join(lines)
    print(accuracy_table, flush=True)

    print("\n## Time per E-step\n")
    sizes = (5, 10, 20) if quick else (5, 10, 20, 30, 40, 50)
    rows = [timing(n, 2 if quick else 3) for n in sizes]
    exponent = fit_exponent(rows)
    doc["timing"] = {"rows": rows, "exponent": exponent}
    lines = ["| agents | clusters | build | factored E-step | exact E-step |", "|---|---|---|---|---|"]
    for r in rows:
        exact = f"{r['exact s/iter']:.3f} s ({r['exact engine']})" if "exact s/iter" in r else "does not fit"
        lines.append(f"| {r['agents']} | {r['clusters']} | {r['build s']:.1f} s | {r['factored s/iter']:.3f} s "
                     f"| {exact} |")
    lines.append(f"\nfitted: time ~ N^{exponent:.2f} from {sizes[0]} to {sizes[-1]} agents")
    timing_table = "\n".join(lines)
    print(timing_table, flush=True)

    print(f"\n## Quality at scale: simulated values ({args.episodes:,} episodes, 95% intervals)\n")
    plan_sizes = ((5, 2, 10), (10, 2, 10)) if quick else ((5, 2, 50), (10, 2, 50), (20, 1, 50), (30, 1, 50),
                                                         (50, 1, 40))
    rows = [quality(n, k, it, args.episodes) for n, k, it in plan_sizes]
    doc["quality"] = rows
    lines = ["| agents | restarts x iters | solve | EM policy | baseline | best random start | approximate value |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['agents']} | {r['restarts']} x {r['iterations']} | {r['solve s']:.0f} s "
                     f"| {interval(r['EM policy'])} | {interval(r['baseline'])} | {interval(r['best random start'])} "
                     f"| {r['approximate value']:.2f} |")
    quality_table = "\n".join(lines)
    print(quality_table, flush=True)

    command = "OPENBLAS_NUM_THREADS=1 python benchmarks/factored.py" + (" --quick" if quick else "")
    out.with_suffix(".json").write_text(json.dumps(doc, indent=1) + "\n")
    out.with_suffix(".md").write_text(
        "# The factored engine on fire fighting (2-node controllers, gamma 0.9)\n\n"
        f"`{command}` (2 shared cores; times are wall-clock on a loaded machine).\n\n"
        "## Accuracy\n\nPlain EM from the same random starts with the exact and the factored engine (default "
        "clusters); values are the exact values of the final policies; the likelihood error is the factored "
        "likelihood's relative error against the exact likelihood of the same policy, at every iteration.\n\n"
        + accuracy_table + "\n\n## Time per E-step (median)\n\n" + timing_table
        + "\n\n## Quality at scale\n\n`dp.solve(..., method='factored', algorithm='em')` (default settings otherwise); the EM "
        "policy, the hand-written baseline (`controllers.baseline_policy`: fight at a house where you see "
        "flames) and the best of the solve's random starts (by approximate value), each simulated with "
        f"{args.episodes:,} episodes, seed 1.\n\n" + quality_table + "\n")
    print(f"\nwritten {out.with_suffix('.md')} and {out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
