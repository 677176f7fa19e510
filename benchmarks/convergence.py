"""Plain against accelerated EM from the same starts: E-steps and seconds to the same likelihood.

For each problem, EM runs from the same ``--starts`` random starts (restart
``k`` of ``dp.solve`` with seed 0) once plain (``accelerate="none"``) and
once with each accelerator of ``--accelerate``.  A run's target is the plain
run's final likelihood less ``1e-6`` of it; the table gives, per problem and
accelerator, the median E-steps (likelihood evaluations) and seconds to reach
the target, over the starts where both runs reach it, their ratio (plain /
accelerated), how many accelerated runs reached it, and the best and median
final values.

Problems (gamma 0.9 unless said): Dec-Tiger (4 nodes), recycling (2),
meeting 2 x 2 (4), box pushing (3), Mars rovers (2 and 3) from
``../shared/problems``; ``--wireless PATH`` adds a ``.dpomdp`` file at gamma
0.99 with 2 and 3 nodes (SDM'Studio's ``wirelessDelay``).

Runs go side by side on ``--workers`` processes (:func:`harness.in_processes`).

Usage::

    python benchmarks/convergence.py [--only tiger mars2 ...] [--starts 10] [--workers 2]
        [--accelerate squarem] [--max-iter 5000] [--tol 1e-8] [--wireless PATH] [--out benchmarks/results] [--quick]
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import statistics  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.em import ACCELERATORS, run_em  # noqa: E402
from decpomdp.solver import start_policy  # noqa: E402

PROBLEMS = harness.PROBLEMS

#: name -> (label, model spec or file, nodes, discount)
PROBLEM_SET = {
    "tiger": ("Dec-Tiger", "dectiger", 4, 0.9),
    "recycling": ("recycling", "recycling", 2, 0.9),
    "meeting": ("meeting 2x2", "meeting", 4, 0.9),
    "boxpushing": ("box pushing", "boxPushingUAI07.dpomdp", 3, 0.9),
    "mars2": ("Mars rovers", "Mars.dpomdp", 2, 0.9),
    "mars3": ("Mars rovers", "Mars.dpomdp", 3, 0.9),
}


def load(source, discount):
    if source.endswith(".dpomdp"):
        path = Path(source) if Path(source).is_file() else PROBLEMS / source
        return dp.load(path, discount=discount)
    return dp.models.get(source, discount=discount)


def run(source, discount, nodes, k, starts, accelerate, max_iter, tol):
    """One run: ``(history as rows, value, wall seconds, CPU seconds)``."""
    model = load(source, discount)
    start = start_policy(model, nodes, 0, k, starts)
    t = harness.timed(run_em, model, start, dp.Settings(nodes=nodes, max_iter=max_iter, tol=tol, accelerate=accelerate))
    rows = [(h.likelihood, h.e_steps, h.seconds) for h in t.value.history]
    return rows, t.value.value, t.wall, t.cpu


def reach(rows, target):
    """``(E-steps, seconds)`` at the first record with likelihood >= target, or None."""
    for likelihood, e_steps, seconds in rows:
        if likelihood >= target:
            return e_steps, seconds
    return None


def main(argv=None) -> int:
    parser = harness.parser(__doc__, out=None, quick="Dec-Tiger only, 2 starts, at most 200 iterations")
    parser.add_argument("--only", nargs="+", choices=list(PROBLEM_SET) + ["wireless2", "wireless3"])
    parser.add_argument("--starts", type=int, default=10)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--accelerate", nargs="+", default=[a for a in ACCELERATORS if a != "none"],
                        choices=[a for a in ACCELERATORS if a != "none"])
    parser.add_argument("--max-iter", type=int, default=dp.Settings.max_iter)
    parser.add_argument("--tol", type=float, default=dp.Settings.tol)
    parser.add_argument("--wireless", help="the wirelessDelay .dpomdp file (run at gamma 0.99)")
    args = harness.parse_args(parser, argv)
    harness.quick_defaults(parser, args, only=["tiger"], starts=2, max_iter=200)

    problems = dict(PROBLEM_SET)
    if args.wireless:
        problems["wireless2"] = ("wireless", args.wireless, 2, 0.99)
        problems["wireless3"] = ("wireless", args.wireless, 3, 0.99)
    names = args.only or list(problems)
    missing = [n for n in names if n not in problems]
    if missing:
        print(f"error: {missing} need --wireless PATH", file=sys.stderr)
        return 2
    runnable = []
    for name in names:
        _, source, _, _ = problems[name]
        if source.endswith(".dpomdp") and not (Path(source).is_file() or (PROBLEMS / source).is_file()):
            print(f"note: {source} not found; {name} skipped", file=sys.stderr)
            continue
        runnable.append(name)
    modes = ["none"] + args.accelerate
    jobs = [(name, mode, k) for name in runnable for mode in modes for k in range(args.starts)]
    calls = [(problems[n][1], problems[n][3], problems[n][2], k, args.starts, mode, args.max_iter, args.tol)
             for n, mode, k in jobs]
    done = harness.timed(harness.in_processes, run, calls, args.workers)
    results = dict(zip(jobs, done.value))
    total = done.wall

    table = harness.Table(
        ["problem", "nodes", "gamma", "accelerator", "plain E-steps", "acc. E-steps", "ratio", "plain s", "acc. s",
         "ratio", "reached", "plain best / median value", "acc. best / median value"],
        title=f"Plain against accelerated EM ({args.starts} starts, max_iter {args.max_iter}, tol {args.tol:g})",
        note=f"{total:.0f} s in all, {args.workers} worker(s). Target: the plain run's final likelihood less 1e-6 of "
             "it; medians over the starts where both runs reach it (seconds: wall, from the runs' histories).")
    rows = []
    for name in runnable:
        label, _, nodes, gamma = problems[name]
        plain = [results[(name, "none", k)] for k in range(args.starts)]
        for mode in args.accelerate:
            acc = [results[(name, mode, k)] for k in range(args.starts)]
            pairs, reached = [], 0
            for p_run, a_run in zip(plain, acc):
                p_rows, a_rows = p_run[0], a_run[0]
                final = p_rows[-1][0]
                target = final - 1e-6 * abs(final)
                p, a = reach(p_rows, target), reach(a_rows, target)
                reached += a is not None
                if p is not None and a is not None:
                    pairs.append((p, a))
            med = (lambda xs: statistics.median(xs) if xs else float("nan"))
            pe, ae = med([p[0] for p, _ in pairs]), med([a[0] for _, a in pairs])
            ps, as_ = med([p[1] for p, _ in pairs]), med([a[1] for _, a in pairs])
            pv, av = [r[1] for r in plain], [r[1] for r in acc]
            row = {"problem": name, "label": label, "nodes": nodes, "gamma": gamma, "accelerate": mode,
                   "plain_e_steps": pe, "acc_e_steps": ae, "plain_seconds": ps, "acc_seconds": as_,
                   "reached": reached, "starts": args.starts, "plain_values": pv, "acc_values": av,
                   "plain_cpu": [r[3] for r in plain], "acc_cpu": [r[3] for r in acc]}
            rows.append(row)
            table.add(label, nodes, f"{gamma:g}", mode, f"{pe:.0f}", f"{ae:.0f}", f"{pe / ae:.1f}x", f"{ps:.2f}",
                      f"{as_:.2f}", f"{ps / as_:.1f}x", f"{reached}/{args.starts}",
                      f"{max(pv):.4f} / {statistics.median(pv):.4f}", f"{max(av):.4f} / {statistics.median(av):.4f}")
    if args.out:
        figures = {"rows": rows, "seconds": total, "workers": args.workers}
        for path in harness.write_results("convergence", figures, table.markdown(), args.out, args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
