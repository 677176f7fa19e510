"""How soon the default solve reaches its values: the anytime table and curve, beside plain EM.

For each two-agent benchmark, ``dp.solve`` runs twice from seed 0 with the
default settings and a time limit of ``--time-limit`` seconds (restarts until
the limit): once with the default algorithm (``pipeline``, as ``decpomdp solve
MODEL --time-limit T`` runs) and once with ``algorithm="em"`` (plain EM, SQUAREM
accelerated).  The two run side by side in two processes, so that they share
the machine's load alike.  Every record of every restart carries the solve's
clock, so the best value so far is known at every second.

The table gives, per algorithm, the seconds it took to reach 90%, 99% and
100% of two targets: the best value the default solve found in the whole
budget, and the best known value of the benchmark (from the literature, see
:data:`BEST_KNOWN`).  A fraction ``f`` of a target is reached when the best
value so far is at least ``v0 + f (target - v0)``, ``v0`` being the value of
the best one-node (open-loop) policy, what a planner gets at once
(:func:`decpomdp.planners.best_open_loop`); a best known value counts as
reached within half a unit of its last published digit.  "-" means not
reached within the budget.  The curve (``anytime.png``) is the
best value so far against seconds, both algorithms, one panel per benchmark.

This is the project's headline speed figure.

Usage::

    python benchmarks/anytime.py [--time-limit 600] [--only tiger mars ...] [--out benchmarks/results] [--quick]
    python benchmarks/anytime.py --plot benchmarks/results/anytime.json   # redraw anytime.png beside it
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import decpomdp as dp  # noqa: E402

PROBLEMS = harness.PROBLEMS

#: name -> (label, model file or spec)
BENCHMARKS = {
    "tiger": ("Dec-Tiger", PROBLEMS / "dectiger.dpomdp"),
    "broadcast": ("broadcast", PROBLEMS / "broadcastChannel.dpomdp"),
    "recycling": ("recycling", PROBLEMS / "recycling.dpomdp"),
    "meeting": ("meeting 2x2", "meeting"),
    "box": ("box pushing", PROBLEMS / "boxPushingUAI07.dpomdp"),
    "mars": ("Mars rovers", PROBLEMS / "Mars.dpomdp"),
}

#: The best values of finite-state controllers reported for these benchmarks at gamma 0.9 (Dec-Tiger,
#: broadcast, recycling, box pushing, Mars rovers: Pajarinen & Peltonen, NIPS 2011 and Kumar, Zilberstein &
#: Toussaint, IJCAI 2011); meeting 2x2: the best this project reached (``benchmarks/results/quality.md``),
#: no published controller value at this discount being known to us.  Strings: their printed precision
#: is the tolerance (half a unit of the last digit).
BEST_KNOWN = {"tiger": "13.45", "broadcast": "9.271", "recycling": "31.929", "meeting": "6.996", "box": "224.43",
              "mars": "26.94"}


def known(name: str) -> tuple:
    """``(value, tolerance)`` of a best known value."""
    text = BEST_KNOWN[name]
    decimals = len(text.split(".")[1]) if "." in text else 0
    return float(text), 0.5 * 10.0 ** -decimals

FRACTIONS = (0.9, 0.99, 1.0)


def load(source):
    warnings.simplefilter("ignore")
    if isinstance(source, Path):
        return dp.load(source, discount=0.9)
    return dp.models.get(source).with_discount(0.9)


def run(name: str, algorithm: str, limit: float) -> dict:
    """One (benchmark, algorithm) solve: the best-so-far curve over the solve's clock."""
    model = load(BENCHMARKS[name][1])
    result = dp.solve(model, seed=0, time_limit=limit, algorithm=algorithm)
    curve = harness.best_so_far(result)
    start = result.runs[0].history[0].value
    return {"problem": name, "algorithm": algorithm, "best": result.value, "start": start, "curve": curve,
            "restarts": len(result.runs), "evaluate": dp.evaluate(model, result.policy)}


def reached(curve, start: float, target: float, fraction: float, tolerance: float = 0.0):
    """The first second at which the best so far reaches ``start + fraction (target - start)``."""
    level = start + fraction * (target - start) - tolerance - 1e-12 * max(1.0, abs(target))
    return next((s for s, v in curve if v >= level), None)


def plot(rows, path, names, limit: float) -> None:
    from decpomdp.plot import figure

    fig = figure((1200, 700), 100)
    axes = fig.subplots(2, 3).ravel()
    for ax, name in zip(axes, names):
        by = {r["algorithm"]: r for r in rows if r["problem"] == name}
        harness.anytime_panel(ax, by, limit, BENCHMARKS[name][0], {"pipeline": "default (pipeline)", "em": "plain EM"})
        top, low = known(name)[0], by["em"]["one_node"]
        ax.axhline(top, color="gray", ls=":", lw=1, label="best known")
        ax.set_ylim(low - 0.1 * (top - low), top + 0.05 * (top - low))  # from the best one-node policy up
    harness.save_panels(fig, axes, len(names), path)


def main(argv=None) -> int:
    parser = harness.parser(__doc__, out=harness.RESULTS, quick="Dec-Tiger only, 3 s per algorithm")
    parser.add_argument("--only", nargs="+", choices=list(BENCHMARKS))
    parser.add_argument("--time-limit", type=float, default=600.0, help="seconds per benchmark and algorithm")
    parser.add_argument("--workers", type=int, default=2, help="processes (2: the two algorithms side by side)")
    parser.add_argument("--plot", metavar="RESULTS", help="redraw the curves of a results file (anytime.json) and stop")
    args = harness.parse_args(parser, argv)
    if args.plot:
        rows = harness.figures(args.plot)
        names = list(dict.fromkeys(r["problem"] for r in rows))
        path = Path(args.plot).with_suffix(".png")
        limit = max(s for r in rows for s, _ in r["curve"])
        plot(rows, path, names, max(limit, args.time_limit if args.time_limit else limit))
        print(f"wrote {path}")
        return 0
    harness.quick_defaults(parser, args, only=["tiger"], time_limit=3.0)
    names = args.only or list(BENCHMARKS)
    jobs = [(n, a, args.time_limit) for n in names for a in ("pipeline", "em")]
    rows = harness.in_processes(run, jobs, args.workers, on_result=lambda job, row: print(
        f"  {job[0]:10s} {job[1]:9s} best {row['best']:.6g} after {row['restarts']} restarts", flush=True))
    headers = ["benchmark", "algorithm", "best in the budget", "best known"]
    headers += [f"{int(f * 100)}% of the default's best (s)" for f in FRACTIONS]
    headers += [f"{int(f * 100)}% of the best known (s)" for f in FRACTIONS]
    table = harness.Table(headers, title=f"Anytime: seconds to the values (gamma 0.9, seed 0, {args.time_limit:g} s "
                                         "per benchmark and algorithm, the two side by side)",
                          note="Fraction f of a target: the best value so far at least v0 + f (target - v0), v0 the "
                               "value of the best one-node policy; a best known value within half a unit of its "
                               "last digit; seconds on the solve's "
                               "clock (wall); -: not reached. Every best value equals `decpomdp evaluate` of its "
                               "policy to 1e-9.", echo=False)
    figures = []
    for n in names:
        default = next(r for r in rows if r["problem"] == n and r["algorithm"] == "pipeline")
        start = dp.planners.best_open_loop(load(BENCHMARKS[n][1]))[1]
        target, tolerance = known(n)
        for algorithm in ("pipeline", "em"):
            row = next(r for r in rows if r["problem"] == n and r["algorithm"] == algorithm)
            assert abs(row["best"] - row["evaluate"]) <= 1e-9 * max(1.0, abs(row["best"])), row
            to_own = [reached(row["curve"], start, default["best"], f) for f in FRACTIONS]
            to_known = [reached(row["curve"], start, target, f, tolerance) for f in FRACTIONS]
            table.add(*[BENCHMARKS[n][0], "default (pipeline)" if algorithm == "pipeline" else "plain EM",
                       f"{row['best']:.6g}", BEST_KNOWN[n]]
                      + ["-" if s is None else harness.seconds(s) for s in to_own + to_known])
            figures.append({**row, "one_node": start, "best_known": target, "fractions": list(FRACTIONS),
                            "seconds_to_default_best": to_own, "seconds_to_best_known": to_known})
    print(table.markdown())
    if args.out:
        out = Path(args.out)
        harness.write_results("anytime", figures, table.markdown(), out, args.argv)
        plot(figures, out / "anytime.png", names, args.time_limit)
        print(f"wrote {out / 'anytime.md'}, {out / 'anytime.json'} and {out / 'anytime.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
