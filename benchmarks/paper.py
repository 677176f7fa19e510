"""Reproduce Kumar & Zilberstein (UAI 2010), section 5: EM on the paper's benchmarks.

gamma = 0.9; values in original reward units from exact evaluation of each
final policy; best and mean over restarts (10 by default, as in the paper).
Writes ``paper.md`` and ``paper.json`` (the table), ``paper-<problem>.json``
(raw numbers, each with the command that produced it; all in the harness's
schema) and two PNG plots (value against controller size, value against time)
into ``--out``.  ``--merge`` rebuilds the table and plots from the JSON files
already in ``--out`` (problems run separately, e.g. in parallel).

    python benchmarks/paper.py                       # everything (long: Mars and box pushing)
    python benchmarks/paper.py --only broadcast tiger --restarts 3
    python benchmarks/paper.py --quick               # small problems and sizes, few restarts: a smoke test

Seconds are wall time; the JSON also has this process's CPU seconds (not the
workers' with ``--workers``).  BLAS threads are pinned to one by the harness
unless set: the matrices are small and two threads on a shared 2-core machine
only contend.
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.em import DEFAULT_MAX_ITER, DEFAULT_TOL  # noqa: E402

PROBLEMS = harness.PROBLEMS

#: (key, title, file, controller sizes, target check, target text)
EXPERIMENTS = [
    ("broadcast", "Broadcast channel", "broadcastChannel.dpomdp", [1, 2, 3, 4],
     lambda rows: _best(rows) >= 9.10, "best >= 9.10"),
    ("recycling", "Recycling robots", "recycling.dpomdp", [1, 2, 3, 4],
     lambda rows: round(_at(rows, 2), 2) >= 31.49, "best >= 31.49 at 2 nodes"),
    ("meeting", "Meeting on a 2 x 2 grid", "GridSmall.dpomdp", [1, 2, 3, 4],
     lambda rows: round(_at(rows, 4), 2) >= 6.6, "best >= 6.6 at 4 nodes"),
    ("tiger", "Dec-Tiger", "dectiger.dpomdp", [1, 2, 3, 4, 5, 6],
     lambda rows: _best(rows) >= -19, "best over sizes >= -19"),
    ("boxpushing", "Box pushing", "boxPushingUAI07.dpomdp", [2, 3],
     None, "report (best published EM-family value 106.68)"),
    ("mars", "Mars rovers", "Mars.dpomdp", [2, 3],
     lambda rows: round(_at(rows, 2), 2) >= 9.9 and round(_at(rows, 3), 2) >= 17.75,
     ">= 9.9 at 2 nodes, >= 17.75 at 3"),
]


def thin(points, most: int = 400):
    """At most ``most`` points of a history, the last one kept (keeps the JSON small)."""
    step = max(1, len(points) // most)
    return points[::step] + ([points[-1]] if (len(points) - 1) % step else [])


def _at(rows, nodes):
    return next((r["best"] for r in rows if r["nodes"] == nodes), float("-inf"))


def _best(rows):
    # Targets are quoted to two decimals; EM approaches some optima (broadcast's
    # 9.1) only asymptotically, so compare at that precision.
    return round(max(r["best"] for r in rows), 2)


def run_experiment(path, sizes, restarts, seed, max_iter, tol, log, workers=1):
    model = dp.load(path, discount=0.9)
    rows = []
    for nodes in sizes:
        solved = harness.timed(dp.solve, model, nodes=nodes, restarts=restarts, seed=seed, max_iter=max_iter, tol=tol,
                               workers=workers, accelerate="none", algorithm="em")  # the paper's plain EM
        result, seconds = solved.value, solved.wall
        values = [r.value for r in result.runs]
        rows.append({
            "nodes": nodes,
            "best": max(values),
            "mean": float(np.mean(values)),
            "values": values,
            "iterations": [r.iterations for r in result.runs],
            "seconds": seconds,
            "cpu_seconds": solved.cpu,
            "best_history": thin([(h.seconds, h.value) for h in result.best.history]),
        })
        log(f"  {nodes} nodes: best {max(values):.4f} mean {np.mean(values):.4f} "
            f"iterations {int(np.mean(rows[-1]['iterations']))} (mean) {seconds:.1f}s")
    return rows


def write_table(results, out, args) -> str:
    """The table of ``results`` (problem key -> rows); written as ``paper.md`` and ``paper.json`` into ``out``
    (unless None)."""
    note = ("Merged (`--merge`) from the per-problem runs' JSON files in this folder (`paper-<problem>.json`, each "
            "with the command that produced it).\n" if args.merge else "")
    table = harness.Table(["problem", "nodes", "best", "mean", "mean iterations", "seconds (all restarts)", "target"],
                          title="EM on the paper's benchmarks (Kumar & Zilberstein 2010, section 5)",
                          note=note + f"gamma 0.9, {args.restarts} restarts per size (seed {args.seed}), max_iter "
                                      f"{args.max_iter}, tol {args.tol:g}; values are exact evaluations of the final "
                                      "policies; seconds: wall.", echo=False)
    summary = []
    for key, title, _, _, check, target in EXPERIMENTS:
        if key not in results:
            continue
        rows = results[key]
        met = None if check is None else bool(check(rows))
        verdict = "" if met is None else (" (met)" if met else " (NOT met)")
        for i, r in enumerate(rows):
            summary.append({"problem": key, "nodes": r["nodes"], "best": r["best"], "mean": r["mean"],
                            "mean_iterations": float(np.mean(r["iterations"])), "seconds": r["seconds"],
                            "target": target, "met": met})
            table.add(title if i == 0 else "", r["nodes"], f"{r['best']:.4f}", f"{r['mean']:.4f}",
                      f"{np.mean(r['iterations']):.0f}", f"{r['seconds']:.1f}", target + verdict if i == 0 else "")
    text = table.markdown()
    if out is not None:
        harness.write_results("paper", summary, text, out, args.argv)
    return text


def write_plots(results, out: Path) -> list:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    keys = [e for e in EXPERIMENTS if e[0] in results]
    cols = min(3, len(keys))
    rows_n = (len(keys) + cols - 1) // cols

    def panels():
        fig, axes = plt.subplots(rows_n, cols, figsize=(4.5 * cols, 3.4 * rows_n), squeeze=False)
        return fig, axes, zip(axes.flat, keys)

    def save(fig, axes, name):
        for ax in list(axes.flat)[len(keys):]:
            ax.axis("off")
        fig.tight_layout()
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        return out / name

    fig, axes, pairs = panels()
    for ax, (key, title, *_rest) in pairs:
        rows = results[key]
        sizes = [r["nodes"] for r in rows]
        ax.plot(sizes, [r["best"] for r in rows], "o-", label="best")
        ax.plot(sizes, [r["mean"] for r in rows], "s--", label="mean")
        ax.set_title(title)
        ax.set_xlabel("controller size")
        ax.set_ylabel("value")
        ax.set_xticks(sizes)
        # A flat line (broadcast: 9.1 everywhere) would otherwise be drawn on a 1e-8 scale.
        values = [r["best"] for r in rows] + [r["mean"] for r in rows]
        lo, hi = min(values), max(values)
        pad = max(hi - lo, 0.05 * max(1.0, abs(hi))) * 0.15
        ax.set_ylim(lo - pad, hi + pad)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.legend()
    files = [save(fig, axes, "value_vs_size.png")]
    fig, axes, pairs = panels()
    for ax, (key, title, *_rest) in pairs:
        for r in results[key]:
            t, v = zip(*r["best_history"])
            ax.plot(np.array(t) - t[0], v, label=f"{r['nodes']} nodes")  # seconds since that restart began
        ax.set_title(title + " (best restart)")
        ax.set_xlabel("seconds since the restart began")
        ax.set_ylabel("value")
        ax.legend()
    files.append(save(fig, axes, "value_vs_time.png"))
    return files


def main(argv=None) -> int:
    parser = harness.parser(__doc__, out=harness.RESULTS,
                            quick="broadcast, recycling, tiger at 1 and 2 nodes; 2 restarts; 100 iterations; nothing "
                                  "written unless --out")
    parser.add_argument("--restarts", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-iter", type=int, default=DEFAULT_MAX_ITER)
    parser.add_argument("--tol", type=float, default=DEFAULT_TOL)
    parser.add_argument("--workers", type=int, default=1, help="restarts on K local processes (same result)")
    parser.add_argument("--sizes", type=int, nargs="*", help="controller sizes to run (default: the paper's)")
    parser.add_argument("--only", nargs="*", choices=[e[0] for e in EXPERIMENTS], help="run only these problems")
    parser.add_argument("--problems", type=Path, default=PROBLEMS, help="folder of the .dpomdp files")
    parser.add_argument("--merge", action="store_true", help="only rebuild paper.md and the plots from --out")
    args = harness.parse_args(parser, argv)
    if args.quick:
        args.only = args.only or ["broadcast", "recycling", "tiger"]
        args.sizes = args.sizes or [1, 2]
        args.restarts, args.max_iter = min(args.restarts, 2), min(args.max_iter, 100)
    if args.merge and args.out is None:
        args.out = harness.RESULTS
    if not args.problems.is_dir():
        print(f"benchmark files not found in {args.problems}", file=sys.stderr)
        return 2
    results = {}
    if args.merge:
        for key, *_ in EXPERIMENTS:
            f = args.out / f"paper-{key}.json"
            if f.exists():
                results[key] = harness.figures(f)
    for key, title, filename, sizes, _check, _target in EXPERIMENTS:
        if args.merge:
            break
        if args.only and key not in args.only:
            continue
        print(f"{title} ({filename})", flush=True)
        if args.sizes:
            sizes = [k for k in sizes if k in args.sizes]
        results[key] = run_experiment(args.problems / filename, sizes, args.restarts, args.seed, args.max_iter,
                                      args.tol, lambda s: print(s, flush=True), args.workers)
        if args.out is not None:
            harness.write_results(f"paper-{key}", results[key], None, args.out, args.argv, indent=None)
            write_table(results, args.out, args)
    print(write_table(results, args.out, args))
    if args.out is not None:
        for f in write_plots(results, args.out):
            print(f"wrote {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
