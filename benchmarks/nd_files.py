"""EM on the eight expanded SDM'Studio ``.ndpomdp`` files, with baselines.

For every expanded file in ``../shared/problems/ndpomdp/`` (beside the
repository; ``--problems`` to point elsewhere) this loads the model (discount
0.9, the loader's default: the files have none), solves it with 2-node
controllers by EM on the decomposed E-step::

    dp.solve(m, nodes=2, restarts=1, seed=0, max_iter=2000, tol=1e-8, algorithm="em")

and prints one row per file:

``agents``, ``groups``
    agents, and reward groups (reward factors grouped by relevant sub-network,
    :func:`decpomdp.inference.plan`).
``max group``
    the largest group's joint states x its agents' joint controller nodes
    (the interface its messages live on); ``whole`` is the same for the
    entire model (states x 2^agents), which the decomposition never builds.
``iters``, ``seconds``
    EM iterations until the relative likelihood change fell below ``tol``,
    and wall seconds of the whole solve (compilation, iterations, final
    exact evaluation).
``value``
    the exact value of the EM policy, computed component by component
    (``V = sum_k V_k``; for the 4- and 5-agent files ``--check-joint`` also
    solves the joint linear system and prints the difference).
``random``
    mean (and best) exact value of 10 random 2-node policies
    (``dp.random_policy(m, 2, seed=k)``, k = 0..9).
``one-node``
    the best one-node (open-loop) joint policy, exactly (see
    :func:`best_one_node`).  On example4_3-1 that policy is (near) optimal
    among 2-node ones too: EM approaches its value from below (443.69519 vs
    443.69519276 when the tolerance stops it, 6e-9 relative short).

Why ``tol=1e-8`` and ``max_iter=2000``: measured with ``tol=1e-10`` (this
script's ``--tol``), the runs reach a relative likelihood change of 1e-8
after 334-1084 iterations (15-3D the most, about 17 s on a shared 2-core
machine) and their value is then within 1e-6 (relative) of the value at
1e-10; a relative tolerance of 1e-6 stops 15-3D and 11 after about 430-660
iterations but up to 1e-4 short of the converged value.  2000 is a cap that
none of the files reaches.

Timings are wall seconds (the JSON also has CPU seconds, :func:`harness.timed`).
The reward groups and their sub-models come from the plan
(``dp.plan(model, policy).groups``).

Usage::

    python benchmarks/nd_files.py [--files example11_3-1 ...] [--check-joint] [--out DIR] [--quick]
"""

from __future__ import annotations

import sys
from pathlib import Path

try:
    import harness  # first: one BLAS thread unless set, before numpy is imported
except ModuleNotFoundError:  # imported from another directory: the harness beside this file
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import harness

import warnings  # noqa: E402

import numpy as np  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.planners.open_loop import best_open_loop_by_groups  # noqa: E402

PROBLEMS = harness.PROBLEMS / "ndpomdp"
FILES = [
    "example4_3-1", "example4_star_3-1", "example5P_3-1", "example5_star_3-1",
    "example7H_3-1", "example11_3-1", "example15-mod_3-1", "example15-3D_3-1",
]
#: The solve settings (see the module notes for how they were chosen).
NODES, MAX_ITER, TOL = 2, 2000, 1e-8


def load(name, problems=PROBLEMS):
    """An expanded file as a model (the files' data warnings silenced: test_models_ndpomdp covers them)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return dp.load(Path(problems) / f"{name}.ndpomdp", discount=0.9)


# ---------------------------------------------------------------------------------
# the one-node baseline


def best_one_node(model, discount=None) -> tuple:
    """The best one-node joint policy: ``(value, actions, policy)``, exactly
    (:func:`decpomdp.planners.open_loop.best_open_loop_by_groups`: max-sum over the reward
    groups' one-node values)."""
    policy, value = best_open_loop_by_groups(model, discount)
    return value, [int(c.pi.argmax()) for c in policy.controllers], policy


def random_values(model, nodes: int = NODES, count: int = 10, discount=None) -> list:
    """Exact values of ``dp.random_policy(model, nodes, seed=k)`` for k < count."""
    return [dp.evaluate(model, dp.random_policy(model, nodes, seed=k), discount) for k in range(count)]


# ---------------------------------------------------------------------------------
# the table


def sizes_of(model, nodes: int = NODES) -> tuple:
    """(reward groups, max group joint states, max group interface, whole interface)."""
    plan = dp.plan(model, dp.random_policy(model, nodes, seed=0))
    groups = [g.plan for g in plan.groups] or [plan]
    return len(groups), max(p.joint_states for p in groups), max(p.interface for p in groups), plan.interface


def run_file(name, problems=PROBLEMS, max_iter=MAX_ITER, tol=TOL, check_joint=False) -> dict:
    loaded = harness.timed(load, name, problems)
    m = loaded.value
    groups_, states, interface, whole = sizes_of(m)
    solved = harness.timed(dp.solve, m, nodes=NODES, restarts=1, seed=0, max_iter=max_iter, tol=tol, algorithm="em")
    r = solved.value
    rand = random_values(m)
    one, actions, _ = best_one_node(m)
    row = dict(file=name, agents=m.n_agents, groups=groups_, states=states, interface=interface, whole=whole,
               iterations=r.runs[0].iterations, stopped=str(r.runs[0].stopped), seconds=solved.wall,
               cpu_seconds=solved.cpu, load=loaded.wall, value=r.value, random_mean=float(np.mean(rand)),
               random_max=float(np.max(rand)), one_node=one, actions=actions, joint_diff=None)
    if check_joint and m.n_agents <= 5:
        row["joint_diff"] = abs(r.value - dp.evaluate(m, r.policy, method="dense"))
    return row


def main(argv=None) -> int:
    parser = harness.parser(__doc__, quick="example4_3-1 only, at most 100 iterations")
    parser.add_argument("--files", nargs="*", default=FILES)
    parser.add_argument("--problems", default=str(PROBLEMS))
    parser.add_argument("--max-iter", type=int, default=MAX_ITER)
    parser.add_argument("--tol", type=float, default=TOL)
    parser.add_argument("--check-joint", action="store_true",
                        help="also evaluate the EM policy on the joint network (files with <= 5 agents)")
    args = harness.parse_args(parser, argv)
    harness.quick_defaults(parser, args, files=["example4_3-1"], max_iter=100)
    if not Path(args.problems).is_dir():
        print(f"no benchmark files at {args.problems}", file=sys.stderr)
        return 2
    table = harness.Table(
        ["file", "agents", "groups", "max group", "whole", "iters", "seconds", "value", "random mean/best",
         "one-node"] + (["|V-V_joint|"] if args.check_joint else []),
        title="EM on the expanded SDM'Studio .ndpomdp files",
        note=f"dp.solve(m, nodes={NODES}, restarts=1, seed=0, max_iter={args.max_iter}, tol={args.tol:g}, "
             "algorithm='em'); discount 0.9.")
    rows = []
    for name in args.files:
        r = run_file(name, args.problems, args.max_iter, args.tol, args.check_joint)
        rows.append(r)
        cells = [r["file"], r["agents"], r["groups"], f"{r['states']} x {r['interface'] // r['states']}",
                 f"{r['whole']:.3g}", r["iterations"] if r["stopped"] == "tolerance"
                 else f"{r['iterations']} ({r['stopped']})", f"{r['seconds']:.2f}", f"{r['value']:.4f}",
                 f"{r['random_mean']:.2f}/{r['random_max']:.2f}", f"{r['one_node']:.4f}"]
        if args.check_joint:
            cells.append(f"{r['joint_diff']:.1e}" if r["joint_diff"] is not None else "-")
        table.add(*cells)
    table.text("max group: joint states x joint nodes of the largest reward group's sub-network; whole: joint states "
               "x joint nodes of the entire model (never built); seconds: the whole solve (wall); random: 10 random "
               "2-node policies; one-node: the best open-loop joint policy (exact max-sum over per-group values)")
    if args.out:
        for path in harness.write_results("nd_files", rows, table.markdown(), args.out, args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
