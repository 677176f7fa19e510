"""Plain EM against the pipeline from the same seeds and time budget: values, sizes, seconds.

For each problem, ``dp.solve`` runs twice with seed 0, default settings
(3 nodes) and a time budget of ``--time-limit`` seconds (restarts until the
budget is spent): once with ``algorithm="em"`` (the paper's EM, SQUAREM
accelerated, as ``decpomdp solve --algorithm em``) and once with
``algorithm="pipeline"`` (:mod:`decpomdp.solver.schedules`).  The two runs of a
problem run side by side in two processes, so they share the machine's load
alike.  The table gives the best and median value over the restarts that
finished, the best policy's controller sizes, restarts done and seconds;
for the sensor networks and ``dectiger:3`` also the best one-node
(open-loop) policy.  Every best value is checked against
``decpomdp.evaluate`` of the policy (to 1e-9).

Problems (gamma 0.9): Dec-Tiger, broadcast, recycling, meeting 2 x 2, box
pushing, Mars rovers (``../shared/problems``), the 4- and 5-agent sensor
networks of ``../shared/problems/ndpomdp`` and ``dectiger:3``.

Usage::

    python benchmarks/quality.py [--time-limit 60] [--only tiger box ...] [--workers 2] [--out benchmarks/results]
        [--name quality] [--quick]
    python benchmarks/quality.py --many [fire3 fire10 ...] [--time-limit 600] [--out benchmarks/results]

``--many``: the rows with more than two agents (:data:`MANY_SET`: ``dectiger:3``, fire fighting with
3, 4 and 10 agents, the recycling team of 3 and 4, the sensor networks), each with its upper
bounds (``SolveResult.bounds``), EM and the pipeline side by side, the values simulated with a 95%
interval where they are approximate, and a plot of the best value so far against time
(``quality-many.md``, ``.json``, ``.png`` unless ``--name`` says otherwise).

Writes ``<name>.md``, ``<name>.json`` (:func:`harness.write_results`) and
``<name>.png`` into ``--out`` (``quality`` by default; the 600 s results are
``--name quality-600s``).  ``--quick``: Dec-Tiger for 2 s, nothing written
unless ``--out`` is given.
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import statistics  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import decpomdp as dp  # noqa: E402

PROBLEMS = harness.PROBLEMS

#: name -> (label, model spec or file, target: (value, what) or None)
PROBLEM_SET = {
    "tiger": ("Dec-Tiger", PROBLEMS / "dectiger.dpomdp", 13.0),
    "broadcast": ("broadcast", PROBLEMS / "broadcastChannel.dpomdp", 9.25),
    "recycling": ("recycling", PROBLEMS / "recycling.dpomdp", 31.9),
    "meeting": ("meeting 2x2", "meeting", 6.70),
    "box": ("box pushing", PROBLEMS / "boxPushingUAI07.dpomdp", 150.0),
    "mars": ("Mars rovers", PROBLEMS / "Mars.dpomdp", 24.2),
    "sensor4": ("sensor net 4", PROBLEMS / "ndpomdp" / "example4_3-1.ndpomdp", None),
    "sensor4star": ("sensor net 4 star", PROBLEMS / "ndpomdp" / "example4_star_3-1.ndpomdp", None),
    "sensor5P": ("sensor net 5P", PROBLEMS / "ndpomdp" / "example5P_3-1.ndpomdp", None),
    "sensor5star": ("sensor net 5 star", PROBLEMS / "ndpomdp" / "example5_star_3-1.ndpomdp", None),
    "tiger3": ("dectiger:3", "dectiger:3", None),
}

#: Problems whose target is "at least plain EM and the best one-node policy".
RELATIVE = {"sensor4", "sensor4star", "sensor5P", "sensor5star", "tiger3"}

#: More than two agents (issue 22's rows): name -> (label, model spec, target kind).  Kinds: ``"gap"``:
#: at least EM + 5% of the gap between EM and the MDP bound; ``"above"``: above EM (intervals disjoint
#: where the values are simulated); ``"better"``: simulated at least 5% better than EM, intervals
#: disjoint; ``"em"``: at least EM, with the gap to the bound reported; a number: at least that.
MANY_SET = {
    "tiger3": ("dectiger:3", "dectiger:3", 19.0),
    "fire3": ("firefighting:3", "firefighting:3", "gap"),
    "fire4": ("firefighting:4", "firefighting:4", "gap"),
    "recycle3": ("recycling-team:3", "recycling-team:3", "gap"),
    "recycle4": ("recycling-team:4", "recycling-team:4", "above"),
    "fire10": ("firefighting:10", "firefighting:10", "better"),
    "sensor4": ("sensor net 4", PROBLEMS / "ndpomdp" / "example4_3-1.ndpomdp", "em"),
    "sensor4star": ("sensor net 4 star", PROBLEMS / "ndpomdp" / "example4_star_3-1.ndpomdp", "em"),
    "sensor5P": ("sensor net 5P", PROBLEMS / "ndpomdp" / "example5P_3-1.ndpomdp", "em"),
    "sensor5star": ("sensor net 5 star", PROBLEMS / "ndpomdp" / "example5_star_3-1.ndpomdp", "em"),
}


def load(source):
    warnings.simplefilter("ignore")
    if isinstance(source, Path):
        return dp.load(source, discount=0.9)
    return dp.models.get(source).with_discount(0.9)


def sizes(policy) -> list:
    return [c.size for c in policy.controllers]


def kinds(policy) -> list:
    from decpomdp.controllers import Mealy
    out = []
    for c in policy.controllers:
        if isinstance(c, Mealy):
            out.append("mealy")
            continue
        try:
            layers = next(L for L in range(2, c.size + 1) if c.size % L == 0 and _periodic(c, c.size // L))
            out.append(f"periodic {layers}x{c.size // layers}")
        except StopIteration:
            out.append("moore")
    return out


def _periodic(c, width) -> bool:
    from decpomdp.controllers import check_periodic
    try:
        check_periodic(c, width)
        return True
    except Exception:
        return False


def run_many(name: str, algorithm: str, time_limit: float) -> dict:
    """One N-agent (problem, algorithm) solve: the best value, its simulated estimate where the
    values are approximate, the bounds and the best-so-far curve."""
    label, source, _ = MANY_SET[name]
    model = load(source) if isinstance(source, Path) else dp.models.get(source)
    solved = harness.timed(dp.solve, model, algorithm=algorithm, restarts=100000, seed=0, time_limit=time_limit)
    result = solved.value
    best = max(result.runs, key=lambda r: r.value)
    row = {"problem": name, "label": label, "algorithm": algorithm, "agents": model.n_agents, "best": result.value,
           "exact": result.exact, "restarts": len(result.runs), "sizes": sizes(result.policy),
           "best_restart": best.restart, "best_planner": best.planner, "seconds": solved.wall,
           "cpu_seconds": solved.cpu, "curve": harness.best_so_far(result),
           "bounds": None if result.bounds is None else dict(result.bounds.values)}
    if result.exact:
        check = dp.evaluate(model, result.policy)
        row.update(evaluate=check, evaluate_matches=abs(check - result.value) <= 1e-9)
    else:
        e = result.estimate
        row.update(evaluate_matches=True, estimate=None if e is None else
                   {"mean": e.mean, "stderr": e.stderr, "episodes": e.episodes}, estimate_note=result.estimate_note)
        if MANY_SET[name][2] == "gap":  # an exact row: the approximate best evaluated exactly where it fits
            try:
                row["exact_value"] = dp.evaluate(model, result.policy, method="sparse")
            except (MemoryError, ValueError) as exc:
                row["exact_value_note"] = f"not evaluated exactly: {exc}"
    return row


def interval(row):
    """``(low, high, text)``: the exact value, or the estimate's 95% interval."""
    if row["exact"]:
        return row["best"], row["best"], f"{row['best']:.4f}"
    if row.get("exact_value") is not None:
        v = row["exact_value"]
        return v, v, f"{v:.4f} (exact; the solve's approximation {row['best']:.4f})"
    e = row.get("estimate")
    if e is None:
        return float("-inf"), float("inf"), f"{row['best']:.4f} (approximate, not simulated)"
    half = 1.96 * e["stderr"]
    return e["mean"] - half, e["mean"] + half, f"{e['mean']:.3f} +- {half:.3f} (simulated)"


def judge(kind, em, pipe) -> tuple:
    """``(target text, met)`` of an N-agent row."""
    el, eh, _ = interval(em)
    pl, ph, _ = interval(pipe)
    mdp = (pipe["bounds"] or {}).get("mdp")
    if isinstance(kind, (int, float)) and not isinstance(kind, bool):
        return f">= {kind:g}", pl >= kind
    if kind == "gap":
        if mdp is None:
            return "EM + 5% of the gap to the MDP bound (no bound)", False
        bar = em["best"] + 0.05 * (mdp - em["best"])
        return f">= {bar:.4f} (EM + 5% of the gap to the MDP bound {mdp:.4f})", pl >= bar - 1e-9
    if kind == "above":
        return "above EM, intervals disjoint", pl > eh
    if kind == "better":
        e_mean = (el + eh) / 2
        bar = e_mean + 0.05 * abs(e_mean)
        return f"simulated >= {bar:.3f} (5% better than EM), intervals disjoint", (pl + ph) / 2 >= bar and pl > eh
    return f">= EM {em['best']:.4f}", pipe["best"] >= em["best"] - 1e-9


def many_table(names, by, time_limit, workers):
    table = harness.Table(
        ["problem", "agents", "target", "upper bound (mdp / best)", "EM", "pipeline", "gap to the best bound",
         "pipeline sizes", "best restart (planner)", "restarts (EM / pipeline)", "met"],
        title=f"More than two agents: EM against the pipeline (seed 0, {time_limit:g} s per problem and algorithm)",
        note=f"{workers} processes (the two algorithms of a problem side by side); exact values equal `decpomdp "
             "evaluate` of the policy to 1e-9; simulated values: the solve's Monte Carlo estimate with its 95% "
             "interval (`decpomdp simulate` repeats it).", echo=False)
    for n in names:
        em, pipe = by[(n, "em")], by[(n, "pipeline")]
        target, met = judge(MANY_SET[n][2], em, pipe)
        b = pipe["bounds"] or {}
        best_bound = min(b.values()) if b else None
        bound_text = "-" if not b else f"{b.get('mdp', float('nan')):.4f} / {best_bound:.4f}"
        gap = "-" if best_bound is None else f"{best_bound - pipe['best']:.4f}"
        table.add(em["label"], em["agents"], target, bound_text, interval(em)[2], interval(pipe)[2], gap,
                  pipe["sizes"], f"{pipe['best_restart']} ({pipe['best_planner']})",
                  f"{em['restarts']} / {pipe['restarts']}", "yes" if met else "no")
    return table


def plot_many(names, by, path, time_limit):
    from decpomdp.plot import figure

    cols = 4
    rows_ = -(-len(names) // cols)
    fig = figure((1400, 330 * rows_), 100)
    axes = fig.subplots(rows_, cols, squeeze=False).ravel()
    for ax, n in zip(axes, names):
        harness.anytime_panel(ax, {a: by[(n, a)] for a in ("pipeline", "em")}, time_limit, MANY_SET[n][0])
        b = by[(n, "pipeline")]["bounds"] or {}
        if b:
            ax.axhline(min(b.values()), color="gray", ls=":", lw=1, label="best upper bound")
    harness.save_panels(fig, axes, len(names), path)


def run(name: str, algorithm: str, time_limit: float) -> dict:
    label, source, _ = PROBLEM_SET[name]
    model = load(source)
    solved = harness.timed(dp.solve, model, algorithm=algorithm, restarts=100000, seed=0, time_limit=time_limit)
    result, seconds = solved.value, solved.wall
    values = [r.value for r in result.runs]
    check = dp.evaluate(model, result.policy)
    row = {"problem": name, "label": label, "algorithm": algorithm, "best": result.value,
           "median": statistics.median(values), "restarts": len(values), "sizes": sizes(result.policy),
           "kinds": kinds(result.policy), "seconds": seconds, "cpu_seconds": solved.cpu, "evaluate": check,
           "evaluate_matches": abs(check - result.value) <= 1e-9,
           "best_restart": max(result.runs, key=lambda r: r.value).restart}
    if name in RELATIVE and algorithm == "em":
        from decpomdp.planners import best_open_loop
        row["one_node"] = best_open_loop(model)[1]
    return row


def main(argv=None) -> int:
    parser = harness.parser(__doc__, out=harness.RESULTS, quick="Dec-Tiger only, 2 s per algorithm")
    parser.add_argument("--only", nargs="+", choices=list(PROBLEM_SET))
    parser.add_argument("--many", nargs="*", choices=list(MANY_SET), default=None,
                        help="the N-agent rows instead (none named: all of them), with bounds and a value-against-time "
                             "plot")
    parser.add_argument("--time-limit", type=float, default=60.0,
                        help="seconds per problem and algorithm (the issue's full budget: 600)")
    parser.add_argument("--workers", type=int, default=2, help="processes (2: the two algorithms side by side)")
    parser.add_argument("--name", default="quality", help="the results' file name, without suffix")
    args = harness.parse_args(parser, argv)
    harness.quick_defaults(parser, args, only=["tiger"], time_limit=2.0)
    if args.many is not None:
        return main_many(args)
    names = args.only or list(PROBLEM_SET)
    jobs = [(n, a, args.time_limit) for n in names for a in ("em", "pipeline")]

    def show(job, row):
        print(f"{row['label']:18s} {row['algorithm']:9s} best {row['best']:.4f} median {row['median']:.4f} "
              f"sizes {row['sizes']} restarts {row['restarts']} {row['seconds']:.0f} s", flush=True)

    rows = harness.in_processes(run, jobs, args.workers, on_result=show)
    by = {(r["problem"], r["algorithm"]): r for r in rows}
    table = harness.Table(
        ["problem", "target", "EM best", "EM median", "EM sizes", "EM restarts", "pipeline best", "pipeline median",
         "pipeline sizes (kind)", "pipeline restarts", "seconds (EM / pipeline)", "met"],
        title=f"Plain EM against the pipeline (gamma 0.9, seed 0, {args.time_limit:g} s per problem and algorithm)",
        note=f"{args.workers} processes (the two algorithms of a problem side by side); values exact, each best value "
             "equal to `decpomdp evaluate` of its policy to 1e-9; seconds: wall.", echo=False)
    for n in names:
        em, pipe = by[(n, "em")], by[(n, "pipeline")]
        target = PROBLEM_SET[n][2]
        if n in RELATIVE:
            bar = max(em["best"], em["one_node"])
            target_text = f">= EM {em['best']:.4f}, one-node {em['one_node']:.4f}"
        else:
            bar = target
            target_text = f">= {target:g}" if n != "meeting" else "> 6.70 (EM, paper)"
        met = pipe["best"] >= bar - 1e-9 if n != "meeting" else pipe["best"] > bar
        table.add(em["label"], target_text, f"{em['best']:.4f}", f"{em['median']:.4f}", em["sizes"], em["restarts"],
                  f"{pipe['best']:.4f}", f"{pipe['median']:.4f}",
                  f"{pipe['sizes']} ({', '.join(sorted(set(pipe['kinds'])))})", pipe["restarts"],
                  f"{em['seconds']:.0f} / {pipe['seconds']:.0f}", "yes" if met else "no")
    print("\n" + table.markdown())
    if args.out:
        out = Path(args.out)
        for path in harness.write_results(args.name, {"time_limit": args.time_limit, "rows": rows}, table.markdown(),
                                          out, args.argv):
            print(f"wrote {path}")
        plot(names, by, out / f"{args.name}.png", args.time_limit)
        print(f"wrote {out / f'{args.name}.png'}")
    return 0 if all(r["evaluate_matches"] for r in rows) else 1


def main_many(args) -> int:
    names = args.many or list(MANY_SET)
    jobs = [(n, a, args.time_limit) for n in names for a in ("em", "pipeline")]

    def show(job, row):
        print(f"{row['label']:18s} {row['algorithm']:9s} {interval(row)[2]} sizes {row['sizes']} "
              f"restarts {row['restarts']} {row['seconds']:.0f} s", flush=True)

    rows = harness.in_processes(run_many, jobs, args.workers, on_result=show)
    by = {(r["problem"], r["algorithm"]): r for r in rows}
    table = many_table(names, by, args.time_limit, args.workers)
    print("\n" + table.markdown())
    if args.out:
        out = Path(args.out)
        name = args.name if args.name != "quality" else "quality-many"
        for path in harness.write_results(name, {"time_limit": args.time_limit, "rows": rows}, table.markdown(),
                                          out, args.argv):
            print(f"wrote {path}")
        plot_many(names, by, out / f"{name}.png", args.time_limit)
        print(f"wrote {out / f'{name}.png'}")
    return 0 if all(r["evaluate_matches"] for r in rows) else 1


def plot(names, by, path, time_limit):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(11, 5))
    x = np.arange(len(names))
    ref = [max(abs(by[(n, "em")]["best"]), abs(by[(n, "pipeline")]["best"]), 1e-12) for n in names]
    for dx, alg, color in ((-0.2, "em", "#999999"), (0.2, "pipeline", "#1f77b4")):
        best = [by[(n, alg)]["best"] / r for n, r in zip(names, ref)]
        median = [by[(n, alg)]["median"] / r for n, r in zip(names, ref)]
        ax.bar(x + dx, best, 0.38, color=color, label=f"{alg} best")
        ax.plot(x + dx, median, "k_", markersize=14, label=f"{alg} median" if alg == "em" else "median")
    for i, n in enumerate(names):
        t = PROBLEM_SET[n][2]
        if t is not None and n != "meeting":
            ax.plot([i - 0.4, i + 0.4], [t / ref[i]] * 2, "r--", lw=1, label="target" if i == 0 else None)
    ax.set_xticks(x, [PROBLEM_SET[n][0] for n in names], rotation=30, ha="right")
    ax.set_ylabel("value / the larger |best| of the two")
    ax.set_title(f"Plain EM vs the pipeline, {time_limit:g} s each, gamma 0.9")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


if __name__ == "__main__":
    sys.exit(main())
