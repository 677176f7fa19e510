"""Time one EM iteration per benchmark beside the paper's naive algorithm.

For each benchmark and controller size (nodes per agent) a random joint
policy (seed 0) is built; both algorithms are warmed once, then timed on the
same policy, side by side (below):

* ours: :func:`decpomdp.em.em_iteration` (E-step messages and counts, M-step),
  on the engine :func:`decpomdp.inference.plan` chooses for that model and
  policy -- ``dense`` (one LU factorisation), ``series`` (message
  propagation) or ``sparse`` (the joint chain as a block-sparse matrix over
  reachable state pairs, preconditioned Krylov solves of
  :mod:`decpomdp.inference.linear`);
* reference: :func:`decpomdp.em.paper.paper_em_iteration` with
  ``steps=150``: the explicit joint Markov chain of the paper's equation (1)
  as a dense (nodes x states) matrix, built with ``numpy.einsum`` every
  iteration, 150 matrix-vector products each way for the messages, one einsum
  per parameter update.  Its flat tables are built once, outside the timing.

The cost of our iteration depends on the policy (the sparse path's Krylov
solves need about twice the steps once controllers are nearly deterministic), so
``--run K`` adds a second table: the mean time per iteration over a whole
``run_em`` of K iterations from the same start, split into its first and last
halves, beside the same reference (whose cost does not depend on the policy).

The two run side by side (:func:`harness.side_by_side`): ``--rounds`` rounds,
each timing ``--repeats`` calls of ours and then of the reference, so machine
noise hits both alike; the table gives median wall milliseconds and the
speed-up (reference / ours); the JSON has the CPU times too.  The reference
(:mod:`decpomdp.em.paper`) is this benchmark's subject, so it is imported
directly; our iteration is the public :func:`decpomdp.em.em_iteration`.

Usage::

    python benchmarks/em_speed.py [--nodes 2 3] [--repeats 3] [--rounds 3] [--models dectiger mars ...] [--run 3000]
        [--budget 4] [--out DIR] [--quick]

Benchmark files are looked up in ``../shared/problems`` beside the
repository; a missing file is skipped with a note.  BLAS threads: one, by the
harness, unless ``OPENBLAS_NUM_THREADS`` (or the OpenMP/MKL equivalents) is
set: the matrices here are small and the machines shared, so extra threads
only contend with each other and with other processes.
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import math  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.em import em_iteration, run_em  # noqa: E402
from decpomdp.em.paper import paper_em_iteration, paper_tables  # noqa: E402

PROBLEMS = harness.PROBLEMS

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


def path_of(model, policy) -> str:
    """The engine ``em_iteration`` runs on."""
    return dp.plan(model, policy).name


def measure(model, nodes: int, repeats: int, rounds: int, budget: float, seed: int = 0) -> dict:
    """Ours and the reference side by side on one random policy: their timings (seconds) and the engine."""
    policy = dp.random_policy(model, nodes=nodes, seed=seed)
    tables = paper_tables(model)
    times = harness.side_by_side(
        {"ours": lambda: em_iteration(model, policy),
         "reference": lambda: paper_em_iteration(model, policy, steps=150, tables=tables)},
        repeats, rounds, baseline="reference", budget=2 * budget, min_rounds=math.ceil(3 / max(repeats, 1)))
    return {"ours": times["ours"].as_dict(), "reference": times["reference"].as_dict(),
            "speedup": 1.0 / times["ours"].ratio_wall, "engine": path_of(model, policy),
            "size": model.n_states * nodes**model.n_agents}


def run_times(model, nodes: int, iterations: int, seed: int = 0) -> dict:
    """Mean wall seconds per iteration over the first and second halves of a run of ``iterations``,
    and the CPU seconds per iteration of the whole run."""
    t = harness.timed(run_em, model, dp.random_policy(model, nodes=nodes, seed=seed), max_iter=iterations, tol=-1,
                      accelerate="none")  # plain EM: one E-step per record
    seconds = [h.seconds for h in t.value.history]
    half = len(seconds) // 2
    done = len(seconds) - 1
    return {"first": seconds[half] / half, "second": (seconds[-1] - seconds[half]) / (done - half),
            "iterations": done, "cpu": t.cpu / done, "wall": t.wall / done}


def verdict(name, nodes, ours_ms, ratio) -> str:
    target = TARGETS.get((name, nodes))
    if target is None:
        return ""
    ms, speedup = target
    parts = [f"<= {ms:g} ms: " + ("met" if ours_ms <= ms else "NOT met")]
    if speedup is not None:
        parts.append(f">= {speedup:g}x: " + ("met" if ratio >= speedup else "NOT met"))
    return "; ".join(parts)


def main(argv=None) -> int:
    parser = harness.parser(__doc__, repeats=3, rounds=3,
                            quick="Dec-Tiger and broadcast, 2 nodes, 3 rounds of 1 call, runs of at most 20 iterations")
    parser.add_argument("--nodes", type=int, nargs="+", default=[2, 3], help="nodes per agent")
    parser.add_argument("--budget", type=float, default=4.0,
                        help="seconds per cell and algorithm after which no further round starts (at least 3 calls)")
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    parser.add_argument("--run", type=int, default=0, metavar="K",
                        help="also time whole runs of K iterations (models on the sparse engine only; 0: off)")
    args = harness.parse_args(parser, argv)
    if args.quick:
        harness.quick_defaults(parser, args, models=["dectiger", "broadcast"], nodes=[2], repeats=1, budget=1.0)
        args.run = min(args.run, 20)

    threads = " ".join(f"{k}={v}" for k, v in sorted(os.environ.items()) if k.endswith("_NUM_THREADS"))
    table = harness.Table(
        ["model", "nodes", "|X| (X=S,N)", "engine", "ours ms", "reference ms", "speed-up",
         "target"],
        title="EM iteration beside the paper's naive algorithm",
        note=f"Warm, median wall time of up to {args.repeats} x {args.rounds} calls each, side by side; {threads}. "
             "Reference: paper_em_iteration(steps=150), the dense joint chain of equation (1) built every iteration.")
    rows, runs = [], []
    for name in args.models:
        model = load(name)
        if model is None:
            continue
        label = MODELS[name][0]
        for n in args.nodes:
            r = measure(model, n, args.repeats, args.rounds, args.budget)
            ours_ms, ref_ms = r["ours"]["median_wall"] * 1e3, r["reference"]["median_wall"] * 1e3
            ratio = r["speedup"]
            rows.append({"model": name, "label": label, "nodes": n, **r, "target": verdict(name, n, ours_ms, ratio)})
            table.add(label, n, r["size"], r["engine"], f"{ours_ms:.3f}", f"{ref_ms:.3f}", f"{ratio:.1f}x",
                      verdict(name, n, ours_ms, ratio))
            if args.run and r["engine"] == "sparse":
                runs.append((name, label, n, ref_ms))
    text = table.markdown()
    run_rows = []
    if runs:
        print()
        whole = harness.Table(["model", "nodes", "first half ms", "second half ms", "CPU ms (whole run)",
                               "reference ms", "speed-up"],
                              title=f"Whole runs of {args.run} iterations from the same start (tol -1)",
                              note="Mean wall ms per iteration over each half; CPU ms per iteration of the whole run.")
        for name, label, n, ref_ms in runs:
            t = run_times(load(name), n, args.run)
            run_rows.append({"model": name, "label": label, "nodes": n, **t, "reference_ms": ref_ms})
            whole.add(label, n, f"{t['first'] * 1e3:.3f}", f"{t['second'] * 1e3:.3f}", f"{t['cpu'] * 1e3:.3f}",
                      f"{ref_ms:.3f}", f"{ref_ms / (t['first'] * 1e3):.1f}x / {ref_ms / (t['second'] * 1e3):.1f}x")
        text += "\n\n" + whole.markdown().replace("# ", "## ", 1)
    if args.out:
        for path in harness.write_results("em_speed", {"iterations": rows, "runs": run_rows}, text, args.out,
                                          args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
