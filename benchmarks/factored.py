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
   (:func:`decpomdp.planners.baseline_policy`) and of the best of the
   random starts, each simulated with the same episodes and seed.

Run ``python benchmarks/factored.py`` (about 20 minutes on two cores;
``--quick`` for a check of the script in seconds, nothing written unless
``--out`` is given).

``--exact`` instead times **the exact factored path** (the sparse engine on the
flattened state) and writes ``benchmarks/results/factored_exact.md``: for fire
fighting with 2 and 3 agents and, as the flat reference, Mars rovers with
3-node controllers (``../shared/problems/Mars.dpomdp``; skipped with a note
if absent), the CPU time per EM iteration (E-step and M-step) over runs of
``--iterations`` iterations from 4 random starts, with SQUAREM (the default)
and plain EM, per iteration and per joint entry (states x joint nodes); a
lone iteration on a random policy (no engine state: the coarse-state
preconditioner); the Krylov steps per solve; and where an iteration's time
goes (assembly of the chain, the two solves, the incomplete LU renewals, the
counts).  CPU time, and the best of ``--repeat`` rounds in which every model
takes its turn (:func:`harness.side_by_side`): the machine is shared, and the
best round is the one least disturbed.

Engines are the plan's (``dp.plan(model, policy, method).engine``).  Where an
iteration's time goes is this benchmark's subject, so ``--exact`` wraps the
sparse engine's phases (:mod:`decpomdp.inference.block_chain`,
:mod:`decpomdp.inference.linear`) to time them.  Results go to ``--out`` (a
path stem: ``.json`` in the harness's schema and ``.md``).
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import statistics  # noqa: E402
import sys  # noqa: E402
from collections import defaultdict  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.em import em_iteration, m_step, run_em  # noqa: E402
from decpomdp.inference import reward_scale  # noqa: E402
from decpomdp.planners import baseline_policy  # noqa: E402
from decpomdp.solver import start_policy  # noqa: E402

RESULTS = harness.RESULTS
PROBLEMS = harness.PROBLEMS
GAMMA = 0.9


def exact_likelihood(model, policy, scale) -> float:
    return scale.likelihood(dp.evaluate(model, policy))  # Theorem 1 backwards


def accuracy(houses: int, starts: int, iters: int) -> dict:
    """Plain EM from the same starts with the exact and the factored engine."""
    m = dp.models.firefighting(houses)
    scale = reward_scale(m, GAMMA)
    exact_values, approx_values, errors = [], [], []
    t_exact = t_approx = 0.0

    def exact_em(pol):
        for _ in range(iters):
            pol = m_step(pol, dp.e_step(m, pol).counts)
        return pol

    for seed in range(starts):
        start = dp.random_policy(m, 2, seed=seed)
        run = harness.timed(exact_em, start)
        t_exact += run.wall
        exact_values.append(dp.evaluate(m, run.value))
        engine = dp.plan(m, start, "factored").engine
        pol = start
        for _ in range(iters):
            step = harness.timed(engine.e_step, pol, scale)
            e = step.value
            t_approx += step.wall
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
    planned = harness.timed(dp.plan, m, pol, "factored")
    engine = planned.value.engine
    scale = reward_scale(m, GAMMA)
    t = harness.side_by_side({"factored": lambda: engine.e_step(pol, scale)}, repeat, 1, warmup=False)["factored"]
    row = {"agents": agents, "clusters": len(engine.clusters), "build s": planned.wall,
           "factored s/iter": t.median_wall, "factored cpu s/iter": t.median_cpu}
    p = dp.plan(m, pol)
    if p.exact:
        t = harness.side_by_side({"exact": lambda: p.engine.e_step(pol, scale)}, repeat, 1, warmup=False)["exact"]
        row["exact s/iter"] = t.median_wall
        row["exact cpu s/iter"] = t.median_cpu
        row["exact engine"] = p.name
    return row


def quality(agents: int, restarts: int, iters: int, episodes: int) -> dict:
    m = dp.models.firefighting(agents)
    settings = dp.Settings(nodes=2, restarts=restarts, max_iter=iters, seed=0, method="factored", episodes=0,
                           algorithm="em")
    solved = harness.timed(dp.solve, m, settings)
    result, seconds = solved.value, solved.wall

    def sim(policy):
        r = dp.simulate(m, policy, episodes=episodes, seed=1)
        return {"mean": r.mean, "half width": 1.96 * r.stderr}

    starts = [start_policy(m, 2, 0, k, restarts) for k in range(restarts)]
    best_start = max(starts, key=lambda p: dp.evaluate(m, p, method="factored"))
    return {"agents": agents, "restarts": restarts, "iterations": iters, "solve s": seconds,
            "approximate value": result.value, "EM policy": sim(result.policy),
            "baseline": sim(baseline_policy(m)), "best random start": sim(best_start)}


# -- the exact factored path ------------------------------------------------------------------
class Phases:
    """CPU time spent in the sparse engine's phases, by wrapping their functions."""

    def __init__(self, engine_type):
        from decpomdp.inference import block_chain, linear

        self.seconds, self.calls, self.steps = defaultdict(float), defaultdict(int), []
        self._undo = []
        self._wrap(block_chain.BlockChain, "matrices", "assembly")
        self._wrap(linear.DiscountedSystem, "_solve", "solves", after=lambda system: self.steps.append(
            system.report.steps))
        self._wrap(block_chain.SparseNetwork, "expected_counts", "counts")
        self._wrap(block_chain.IncompleteLU, "__init__", "incomplete LU")
        self._wrap(engine_type, "e_step", "E-step")

    def _wrap(self, owner, name, label, after=None):
        original = getattr(owner, name)

        def timed(obj, *args, **kw):
            t = harness.timed(original, obj, *args, **kw)
            out = t.value
            self.seconds[label] += t.cpu
            self.calls[label] += 1
            if after is not None:
                after(obj)
            return out

        setattr(owner, name, timed)
        self._undo.append((owner, name, original))

    def close(self):
        for owner, name, original in reversed(self._undo):
            setattr(owner, name, original)


def exact_models(quick: bool = False):
    # firefighting:4 (3,888 entries, 3.4 million chain nonzeros) takes about 0.3 s
    # an iteration: its exact time is in the accuracy table.
    models = [(f"firefighting:{n}", dp.models.firefighting(n), 2) for n in ((2,) if quick else (2, 3))]
    mars = PROBLEMS / "Mars.dpomdp"
    if quick:
        pass
    elif mars.exists():
        models.append(("Mars rovers", dp.load(mars, discount=GAMMA), 3))
    else:
        print(f"(Mars rovers skipped: {mars} not found)")
    return models


def exact_round(model, nodes: int, iterations: int, starts: int) -> dict:
    """CPU seconds per iteration of EM runs (SQUAREM, plain) and of a lone iteration."""
    out = {}
    for accelerate in ("squarem", "none"):
        cpu = steps = 0
        for seed in range(starts):
            start = dp.random_policy(model, nodes=nodes, seed=seed)
            t = harness.timed(run_em, model, start, max_iter=iterations, tol=-1, accelerate=accelerate)
            cpu += t.cpu
            steps += t.value.e_steps
        out[accelerate] = cpu / steps
    start = dp.random_policy(model, nodes=nodes, seed=0)
    lone = harness.side_by_side({"lone": lambda: em_iteration(model, start)}, 5, 1)["lone"]
    out["lone"] = sum(lone.cpu) / len(lone.cpu)
    return out


def exact_path(iterations: int, repeat: int, starts: int = 4, quick: bool = False) -> dict:
    models = exact_models(quick)
    rows = {}
    engine_type = None
    for name, model, nodes in models:
        p = dp.plan(model, dp.random_policy(model, nodes=nodes, seed=0))
        engine_type = type(p.engine)
        sizes = p.engine.sizes()
        rows[name] = {"model": name, "nodes": nodes, "engine": p.name, "states": p.engine.network.S,
                      "joint nodes": p.engine.network.JN, "chain nonzeros": sizes["reachable state pairs"]
                      * p.engine.network.JN ** 2, "rounds": []}
        run_em(model, dp.random_policy(model, nodes=nodes, seed=0), max_iter=3, tol=-1)  # caches built
    cases = {name: (lambda model=model, nodes=nodes: exact_round(model, nodes, iterations, starts))
             for name, model, nodes in models}
    times = harness.side_by_side(cases, 1, repeat, warmup=False)  # every model takes its turn in each round
    for name, model, nodes in models:
        row = rows[name]
        row["rounds"] = times[name].values
        row["entries"] = row["states"] * row["joint nodes"]
        for key in ("squarem", "none", "lone"):
            row[f"{key} s/iter"] = min(r[key] for r in row["rounds"])
        phases = Phases(engine_type)
        try:
            e_steps = 0
            for seed in range(starts):
                e_steps += run_em(model, dp.random_policy(model, nodes=nodes, seed=seed), max_iter=iterations,
                                  tol=-1).e_steps
        finally:
            phases.close()
        row["phases ms per E-step"] = {k: 1e3 * v / e_steps for k, v in phases.seconds.items()}
        row["Krylov steps per solve"] = float(np.mean(phases.steps))
    return rows


def exact_table(rows) -> str:
    lines = ["| model | states x joint nodes | chain nonzeros | EM iteration (SQUAREM) | per joint entry "
             "| plain EM iteration | lone iteration | Krylov steps per solve |", "|" + "---|" * 8]
    for r in rows.values():
        lines.append(f"| {r['model']} ({r['nodes']} nodes) | {r['states']} x {r['joint nodes']} = {r['entries']:,} "
                     f"| {r['chain nonzeros']:,} | {r['squarem s/iter'] * 1e3:.2f} ms "
                     f"| {r['squarem s/iter'] * 1e6 / r['entries']:.2f} us | {r['none s/iter'] * 1e3:.2f} ms "
                     f"| {r['lone s/iter'] * 1e3:.2f} ms | {r['Krylov steps per solve']:.2f} |")
    lines += ["", "Where an E-step's time goes (ms per E-step, same runs, SQUAREM):", "",
              "| model | assembly | solves | incomplete LU | counts | E-step |", "|---|---|---|---|---|---|"]
    for r in rows.values():
        ph = r["phases ms per E-step"]
        lines.append(f"| {r['model']} | " + " | ".join(f"{ph.get(k, 0.0):.2f}" for k in
                                                     ("assembly", "solves", "incomplete LU", "counts", "E-step"))
                     + " |")
    return "\n".join(lines)


def exact_main(args) -> None:
    out = None if args.out is None else Path(args.out)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)  # checked before the work
        for suffix in (".md", ".json"):
            out.with_suffix(suffix).touch()
    starts = 1 if args.quick else 4
    title = "The exact factored path: EM iterations on the sparse engine (gamma 0.9)"
    print(f"# {title}\n\n({args.iterations} iterations x {starts} starts, best of {args.repeat} rounds, CPU time)\n",
          flush=True)
    rows = exact_path(args.iterations, args.repeat, starts, args.quick)
    table = exact_table(rows)
    print(table)
    if out is not None:
        text = (f"# {title}\n\n"
                f"CPU time per EM iteration (E-step and M-step) over `run_em` runs of {args.iterations} iterations "
                f"from random starts 0-{starts - 1} (`tol=-1`), the best of the rounds, each model in turn in each "
                "round. Lone iteration: `em_iteration` of random start 0, no engine state. Fire fighting's state is "
                "flattened; Mars rovers is the flat reference the issue compares with (about 10 ms for its 2,304 joint "
                "entries).\n\n" + table)
        harness.write_results(out.name, {"gamma": GAMMA, "rows": list(rows.values())}, text, out.parent, args.argv)
        print(f"\nwritten {out.with_suffix('.md')} and {out.with_suffix('.json')}")


def fit_exponent(rows) -> float:
    n = np.log([r["agents"] for r in rows])
    t = np.log([r["factored s/iter"] for r in rows])
    return float(np.polyfit(n, t, 1)[0])


def interval(s) -> str:
    return f"{s['mean']:.2f} +- {s['half width']:.2f}"


def main(argv=None) -> int:
    ap = harness.parser(__doc__, out=False, quick="a check in seconds: fewer starts, iterations, sizes and episodes; "
                        "nothing written unless --out")
    ap.add_argument("--episodes", type=int, default=20000)
    ap.add_argument("--out", help="path stem of the .md and .json written (default benchmarks/results/factored, "
                    "or factored_exact with --exact; none with --quick)")
    ap.add_argument("--exact", action="store_true", help="only the exact factored path's iteration times")
    ap.add_argument("--iterations", type=int, default=60, help="iterations per run (--exact)")
    ap.add_argument("--repeat", type=int, default=5, help="rounds; the best is reported (--exact)")
    args = harness.parse_args(ap, argv)
    harness.quick_defaults(ap, args, episodes=500, iterations=5, repeat=1)
    quick = args.quick
    if args.out is None and not quick:
        args.out = str(RESULTS / ("factored_exact" if args.exact else "factored"))
    if args.exact:
        exact_main(args)
        return 0
    out = None if args.out is None else Path(args.out)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)  # checked before the work
        for suffix in (".md", ".json"):
            out.with_suffix(suffix).touch()
    doc: dict = {"gamma": GAMMA, "nodes": 2}

    print("# The factored engine on fire fighting (2-node controllers, gamma 0.9)\n")
    print("## Accuracy: plain EM from the same starts, exact values of the final policies\n")
    rows = [accuracy(n, 1 if quick else 4, 5 if quick else 60) for n in ((2,) if quick else (2, 3, 4))]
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
    sizes = (2, 3) if quick else (5, 10, 20, 30, 40, 50)
    rows = [timing(n, 1 if quick else 3) for n in sizes]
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
    plan_sizes = ((3, 1, 3),) if quick else ((5, 2, 50), (10, 2, 50), (20, 1, 50), (30, 1, 50), (50, 1, 40))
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

    if out is not None:
        text = ("# The factored engine on fire fighting (2-node controllers, gamma 0.9)\n\n"
                "Times are wall-clock (the JSON's `cpu` entries: CPU) on a shared machine.\n\n"
                "## Accuracy\n\nPlain EM from the same random starts with the exact and the factored engine (default "
                "clusters); values are the exact values of the final policies; the likelihood error is the factored "
                "likelihood's relative error against the exact likelihood of the same policy, at every iteration.\n\n"
                + accuracy_table + "\n\n## Time per E-step (median)\n\n" + timing_table
                + "\n\n## Quality at scale\n\n`dp.solve(..., method='factored', algorithm='em')` (default settings "
                "otherwise); the EM policy, the hand-written baseline (`planners.baseline_policy`: fight at a house "
                "where you see flames) and the best of the solve's random starts (by approximate value), each "
                f"simulated with {args.episodes:,} episodes, seed 1.\n\n" + quality_table)
        harness.write_results(out.name, doc, text, out.parent, args.argv)
        print(f"\nwritten {out.with_suffix('.md')} and {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
