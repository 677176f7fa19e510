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

Usage::

    python benchmarks/convergence.py [--only tiger mars2 ...] [--starts 10] [--workers 2]
        [--accelerate squarem] [--max-iter 5000] [--tol 1e-8] [--wireless PATH] [--out benchmarks/results]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import concurrent.futures as cf  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.solver import Settings, start_policy  # noqa: E402
from decpomdp.em import run_em  # noqa: E402
from decpomdp.em.accelerate import ACCELERATORS  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
PROBLEMS = REPO.parent / "shared" / "problems"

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
    """One run: ``(history as rows, value, seconds)``."""
    model = load(source, discount)
    start = start_policy(model, nodes, 0, k, starts)
    began = time.perf_counter()
    r = run_em(model, start, Settings(nodes=nodes, max_iter=max_iter, tol=tol, accelerate=accelerate))
    seconds = time.perf_counter() - began
    rows = [(h.likelihood, h.e_steps, h.seconds) for h in r.history]
    return rows, r.value, seconds


def reach(rows, target):
    """``(E-steps, seconds)`` at the first record with likelihood >= target, or None."""
    for likelihood, e_steps, seconds in rows:
        if likelihood >= target:
            return e_steps, seconds
    return None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", choices=list(PROBLEM_SET) + ["wireless2", "wireless3"])
    parser.add_argument("--starts", type=int, default=10)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--accelerate", nargs="+", default=[a for a in ACCELERATORS if a != "none"],
                        choices=[a for a in ACCELERATORS if a != "none"])
    parser.add_argument("--max-iter", type=int, default=Settings.max_iter)
    parser.add_argument("--tol", type=float, default=Settings.tol)
    parser.add_argument("--wireless", help="the wirelessDelay .dpomdp file (run at gamma 0.99)")
    parser.add_argument("--out", help="directory for convergence.md and convergence.json")
    args = parser.parse_args(argv)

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
    results = {}
    began = time.perf_counter()
    if args.workers > 1:
        with cf.ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(run, problems[n][1], problems[n][3], problems[n][2], k, args.starts, mode,
                                   args.max_iter, args.tol): (n, mode, k) for n, mode, k in jobs}
            for f in cf.as_completed(futures):
                results[futures[f]] = f.result()
    else:
        for n, mode, k in jobs:
            results[(n, mode, k)] = run(problems[n][1], problems[n][3], problems[n][2], k, args.starts, mode,
                                        args.max_iter, args.tol)
    total = time.perf_counter() - began

    command = "python benchmarks/convergence.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = [f"# Plain against accelerated EM ({args.starts} starts, max_iter {args.max_iter}, tol {args.tol:g})", "",
             f"`{command}` ({total:.0f} s in all, {args.workers} worker(s)). Target: the plain run's final likelihood "
             "less 1e-6 of it; medians over the starts where both runs reach it.", "",
             "| problem | nodes | gamma | accelerator | plain E-steps | acc. E-steps | ratio | plain s | acc. s | "
             "ratio | reached | plain best / median value | acc. best / median value |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    table = []
    for name in runnable:
        label, _, nodes, gamma = problems[name]
        plain = [results[(name, "none", k)] for k in range(args.starts)]
        for mode in args.accelerate:
            acc = [results[(name, mode, k)] for k in range(args.starts)]
            pairs, reached = [], 0
            for (p_rows, _, _), (a_rows, _, _) in zip(plain, acc):
                final = p_rows[-1][0]
                target = final - 1e-6 * abs(final)
                p, a = reach(p_rows, target), reach(a_rows, target)
                reached += a is not None
                if p is not None and a is not None:
                    pairs.append((p, a))
            med = (lambda xs: statistics.median(xs) if xs else float("nan"))
            pe, ae = med([p[0] for p, _ in pairs]), med([a[0] for _, a in pairs])
            ps, as_ = med([p[1] for p, _ in pairs]), med([a[1] for _, a in pairs])
            pv, av = [v for _, v, _ in plain], [v for _, v, _ in acc]
            row = {"problem": name, "label": label, "nodes": nodes, "gamma": gamma, "accelerate": mode,
                   "plain_e_steps": pe, "acc_e_steps": ae, "plain_seconds": ps, "acc_seconds": as_,
                   "reached": reached, "starts": args.starts, "plain_values": pv, "acc_values": av}
            table.append(row)
            lines.append(f"| {label} | {nodes} | {gamma:g} | {mode} | {pe:.0f} | {ae:.0f} | {pe / ae:.1f}x | "
                         f"{ps:.2f} | {as_:.2f} | {ps / as_:.1f}x | {reached}/{args.starts} | "
                         f"{max(pv):.4f} / {statistics.median(pv):.4f} | {max(av):.4f} / {statistics.median(av):.4f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "convergence.md").write_text(text)
        (out / "convergence.json").write_text(json.dumps({"command": command, "rows": table}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
