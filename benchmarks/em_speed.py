"""Time one EM iteration per benchmark beside the paper's naive algorithm.

For each benchmark and controller size (nodes per agent) a random joint
policy (seed 0) is built; both algorithms are warmed once, then timed on the
same policy, median over repeats:

* ours: :func:`decpomdp.em.em_iteration` (E-step messages and counts, M-step),
  on the engine :func:`decpomdp.inference.plan` chooses for that model and
  policy -- ``dense`` (one LU factorisation), ``series`` (message
  propagation) or ``sparse`` (the joint chain as a block-sparse matrix over
  reachable state pairs, GMRES preconditioned by the chain averaged over
  nodes);
* reference: :func:`decpomdp.em.paper.paper_em_iteration` with
  ``steps=150``: the explicit joint Markov chain of the paper's equation (1)
  as a dense (nodes x states) matrix, built with ``numpy.einsum`` every
  iteration, 150 matrix-vector products each way for the messages, one einsum
  per parameter update.  Its flat tables are built once, outside the timing.

The cost of our iteration depends on the policy (the sparse path's GMRES
needs about twice the steps once controllers are nearly deterministic), so
``--run K`` adds a second table: the mean time per iteration over a whole
``run_em`` of K iterations from the same start, split into its first and last
halves, beside the same reference (whose cost does not depend on the policy).

Usage::

    python benchmarks/em_speed.py [--nodes 2 3] [--repeats 9] [--models dectiger mars ...] [--run 3000]

Benchmark files are looked up in ``../shared/problems`` beside the
repository; a missing file is skipped with a note.

BLAS threads: ``OPENBLAS_NUM_THREADS`` (and the OpenMP/MKL equivalents) are
set to 1 before numpy is imported unless already set.  The matrices here are
small (at most a few thousand rows) and the benchmark machine is a shared
2-core box; extra BLAS threads only contend with each other and with other
processes -- measured: a 384x384 dense solve took 77 ms with default threads
under load against 5.6 ms with one.  Set the variables yourself to override.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402


import decpomdp as dp  # noqa: E402
from decpomdp.em import em_iteration  # noqa: E402
from decpomdp.em.paper import paper_em_iteration, paper_tables  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
PROBLEMS = REPO.parent / "shared" / "problems"

#: name -> (label, builder or file name)
MODELS = {
    "dectiger": ("Dec-Tiger", lambda: dp.models.dectiger()),
    "broadcast": ("broadcast", lambda: dp.models.broadcast_channel()),
    "recycling": ("recycling", lambda: dp.models.recycling_robots()),
    "meeting": ("meeting 2x2", lambda: dp.models.meeting_grid(2)),
    "boxpushing": ("box pushing", "boxPushingUAI07.dpomdp"),
    "mars": ("Mars rovers", "Mars.dpomdp"),
}

#: Targets (milliseconds per iteration, minimum speed-up over the reference)
#: by (model, nodes); None where no target is set.
TARGETS = {
    ("mars", 3): (15.0, 40.0),
    ("boxpushing", 3): (5.0, None),
    **{(m, n): (0.5, None) for m in ("dectiger", "broadcast", "recycling") for n in (2,)},
}


def load(name):
    """The model, or None (with a note on stderr) when its file is absent."""
    _, source = MODELS[name]
    if callable(source):
        return source()
    path = PROBLEMS / source
    if not path.is_file():
        print(f"note: {path} not found; {name} skipped", file=sys.stderr)
        return None
    return dp.load(path, discount=0.9)


def median_time(fn, repeats: int, budget: float) -> float:
    """Median seconds of ``fn()`` after one warm-up call: ``repeats`` calls, or
    fewer (at least 3) once ``budget`` seconds are spent."""
    fn()
    times = []
    spent = 0.0
    while len(times) < repeats and (len(times) < 3 or spent < budget):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
        spent += times[-1]
    return statistics.median(times)


def path_of(model, policy) -> str:
    """The engine ``em_iteration`` runs on."""
    return dp.plan(model, policy).name


def measure(model, nodes: int, repeats: int, budget: float, seed: int = 0) -> dict:
    policy = dp.random_policy(model, nodes=nodes, seed=seed)
    tables = paper_tables(model)
    ours = median_time(lambda: em_iteration(model, policy), repeats, budget)
    ref = median_time(lambda: paper_em_iteration(model, policy, steps=150, tables=tables), repeats, budget)
    return {"ours": ours, "reference": ref, "engine": path_of(model, policy),
            "size": model.n_states * nodes**model.n_agents}


def run_times(model, nodes: int, iterations: int, seed: int = 0):
    """Mean seconds per iteration over the first and second halves of a run of ``iterations``."""
    from decpomdp.em import run_em

    r = run_em(model, dp.random_policy(model, nodes=nodes, seed=seed), max_iter=iterations, tol=-1,
               accelerate="none")  # plain EM: one E-step per record
    seconds = [h.seconds for h in r.history]
    half = len(seconds) // 2
    return seconds[half] / half, (seconds[-1] - seconds[half]) / (len(seconds) - 1 - half), len(seconds) - 1


def verdict(name, nodes, ours_ms, ratio) -> str:
    target = TARGETS.get((name, nodes))
    if target is None:
        return ""
    ms, speedup = target
    parts = [f"<= {ms:g} ms: " + ("met" if ours_ms <= ms else "NOT met")]
    if speedup is not None:
        parts.append(f">= {speedup:g}x: " + ("met" if ratio >= speedup else "NOT met"))
    return "; ".join(parts)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, nargs="+", default=[2, 3], help="nodes per agent")
    parser.add_argument("--repeats", type=int, default=9, help="timed calls per cell (median reported)")
    parser.add_argument("--budget", type=float, default=4.0,
                        help="seconds per cell after which timing stops (at least 3 calls)")
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    parser.add_argument("--run", type=int, default=0, metavar="K",
                        help="also time whole runs of K iterations (models on the sparse engine only; 0: off)")
    args = parser.parse_args(argv)

    threads = " ".join(f"{k}={v}" for k, v in sorted(os.environ.items()) if k.endswith("_NUM_THREADS"))
    print(f"EM iteration, warm, median of up to {args.repeats} calls; {threads}")
    print("reference: paper_em_iteration(steps=150), dense joint chain of equation (1) built every iteration")
    header = (f"{'model':12s} {'nodes':>5s} {'|X| (X=S,N)':>12s} {'engine':>7s} {'ours ms':>10s} "
              f"{'reference ms':>13s} {'speed-up':>9s}  target")
    print(header)
    print("-" * len(header))
    runs = []
    for name in args.models:
        model = load(name)
        if model is None:
            continue
        label = MODELS[name][0]
        for n in args.nodes:
            r = measure(model, n, args.repeats, args.budget)
            ours_ms, ref_ms = r["ours"] * 1e3, r["reference"] * 1e3
            ratio = r["reference"] / r["ours"]
            print(f"{label:12s} {n:5d} {r['size']:12d} {r['engine']:>7s} {ours_ms:10.3f} {ref_ms:13.3f} "
                  f"{ratio:8.1f}x  {verdict(name, n, ours_ms, ratio)}", flush=True)
            if args.run and r["engine"] == "sparse":
                runs.append((name, label, n, ref_ms))
    if runs:
        print(f"\nwhole runs of {args.run} iterations from the same start (tol -1), mean ms per iteration")
        header = f"{'model':12s} {'nodes':>5s} {'first half':>11s} {'second half':>12s} {'reference ms':>13s}  speed-up"
        print(header)
        print("-" * len(header))
        for name, label, n, ref_ms in runs:
            first, second, _ = run_times(load(name), n, args.run)
            print(f"{label:12s} {n:5d} {first * 1e3:11.3f} {second * 1e3:12.3f} {ref_ms:13.3f}  "
                  f"{ref_ms / (first * 1e3):.1f}x / {ref_ms / (second * 1e3):.1f}x", flush=True)


if __name__ == "__main__":
    main()
