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
except ModuleNotFoundError:  # loaded by path (tests/test_nd_em.py) rather than run: the harness beside this file
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import harness

import math  # noqa: E402
import warnings  # noqa: E402
from itertools import product  # noqa: E402

import numpy as np  # noqa: E402

import decpomdp as dp  # noqa: E402

PROBLEMS = harness.PROBLEMS / "ndpomdp"
FILES = [
    "example4_3-1", "example4_star_3-1", "example5P_3-1", "example5_star_3-1",
    "example7H_3-1", "example11_3-1", "example15-mod_3-1", "example15-3D_3-1",
]
#: The solve settings (see the module notes for how they were chosen).
NODES, MAX_ITER, TOL = 2, 2000, 1e-8


def load(name, problems=PROBLEMS):
    """An expanded file as a model (the files' data warnings silenced: test_ndpomdp covers them)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return dp.load(Path(problems) / f"{name}.ndpomdp", discount=0.9)


# ---------------------------------------------------------------------------------
# the one-node baseline


def one_node_policy(model, actions) -> dp.JointPolicy:
    """Each agent ``i`` always does ``actions[i]`` (a one-node deterministic FSC)."""
    return dp.JointPolicy([
        dp.FSC.deterministic([int(a)], [[0] * ag.observation.size], ag.action.size)
        for a, ag in zip(actions, model.agents)
    ])


def groups(model, policy) -> list:
    """The plan's reward groups: ``(agent indices, sub-model)`` each, or the whole model as one."""
    index = {a.name: i for i, a in enumerate(model.agents)}
    plan = dp.plan(model, policy)
    return ([(tuple(index[name] for name in g.agents), g.plan.engine.model) for g in plan.groups]
            or [(tuple(range(model.n_agents)), model)])


def group_tables(model, discount=None) -> list:
    """Per reward group: ``(agent indices, V_k table over their actions)``.

    ``V_k[a]`` is the exact value of the group's rewards when its agents
    always do ``a``: by locality it depends on those agents' actions only, and
    the total value of an open-loop joint policy is ``sum_k V_k``.
    """
    structure = one_node_policy(model, [0] * model.n_agents)
    out = []
    for agents, sub_model in groups(model, structure):
        sizes = [model.agents[i].action.size for i in agents]
        table = np.empty(sizes)
        for acts in product(*[range(n) for n in sizes]):
            table[acts] = dp.evaluate(sub_model, one_node_policy(sub_model, acts), discount)
        out.append((agents, table))
    return out


def max_sum(n_vars: int, sizes, factors, limit: float = 1e7) -> tuple:
    """Exact ``max_x sum_f f(x_scope)`` by variable elimination (greedy smallest-table order).

    ``factors``: ``[(scope tuple of variable indices, table)]``.  Returns
    ``(best value, assignment list)``.  Variables in no factor get 0.

    Examples
    --------
    >>> f = [((0, 1), np.array([[0.0, 2.0], [1.0, 0.0]])), ((1, 2), np.array([[0.0, 0.0], [0.0, 3.0]]))]
    >>> max_sum(3, [2, 2, 2], f)
    (5.0, [0, 1, 1])
    """
    live = [(tuple(s), np.asarray(t, dtype=float)) for s, t in factors]
    remaining = {v for s, _ in live for v in s}
    trace = []  # (variable, scope of the max, argmax table)
    constant = 0.0
    while remaining:
        def cost(v):
            scope = {u for s, _ in live if v in s for u in s}
            return math.prod(sizes[u] for u in scope)

        v = min(sorted(remaining), key=cost)
        if cost(v) > limit:
            raise ValueError(f"eliminating variable {v} needs a table of {cost(v)} entries (> {limit:g})")
        mine = [f for f in live if v in f[0]]
        live = [f for f in live if v not in f[0]]
        scope = sorted({u for s, _ in mine for u in s})
        total = np.zeros([sizes[u] for u in scope])
        for s, t in mine:
            order = sorted(s, key=scope.index)
            moved = np.transpose(t, [s.index(u) for u in order])
            total = total + moved.reshape([sizes[u] if u in s else 1 for u in scope])
        axis = scope.index(v)
        rest = tuple(u for u in scope if u != v)
        trace.append((v, rest, np.argmax(total, axis=axis)))
        reduced = np.max(total, axis=axis)
        if rest:
            live.append((rest, reduced))
        else:
            constant += float(reduced)
        remaining.discard(v)
    constant += sum(float(t) for s, t in live if not s)
    assignment = [0] * n_vars
    for v, rest, arg in reversed(trace):
        assignment[v] = int(arg[tuple(assignment[u] for u in rest)]) if rest else int(arg)
    return constant, assignment


def best_one_node(model, discount=None) -> tuple:
    """The best one-node joint policy: ``(value, actions, policy)``, exactly.

    A one-node controller plays a fixed distribution over its actions, so the
    joint value is multilinear in those distributions and a deterministic
    choice is optimal.  With ``V = sum_k V_k(a_k)`` over the reward groups
    (:func:`group_tables`) the best deterministic joint action is a max-sum
    problem on the groups' hypergraph, solved exactly by variable elimination
    (:func:`max_sum`) - no coordinate ascent needed at these sizes.  The value
    returned is re-evaluated with :func:`decpomdp.evaluate`.
    """
    tables = group_tables(model, discount)
    sizes = [a.action.size for a in model.agents]
    predicted, actions = max_sum(model.n_agents, sizes, tables)
    policy = one_node_policy(model, actions)
    value = dp.evaluate(model, policy, discount)
    if abs(value - predicted) > 1e-8 * max(1.0, abs(value)):
        raise AssertionError(f"{model.name}: max-sum value {predicted} but the policy evaluates to {value}")
    return value, actions, policy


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
