"""The open-loop start: the best one-node policy, improved by sweeps, then grown node by node.

Each agent repeating one action is a one-node controller; the best such
joint policy is found by enumerating joint actions (up to
``OPEN_LOOP_ENUMERATION``), beyond that exactly by max-sum over the reward
groups where the plan decomposes the model (:func:`best_open_loop_by_groups`),
else by coordinate ascent; then sweeps improve it and growth adds nodes up to
``Settings.nodes`` while the value rises
(:func:`~decpomdp.planners.improve.grow_run`).
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from ..controllers import FSC, JointPolicy
from ..inference import evaluate, reward_scale
from ..inference.plan import EngineChoice, plan
from ..runs import Record, RunResult, StopReason
from .improve import Improver, grow_run, improve_run
from .registry import builtin

#: The open-loop start enumerates every joint action up to this many.
OPEN_LOOP_ENUMERATION = 256
#: Max-sum refuses an elimination step whose table would exceed this many entries.
MAX_SUM_TABLE = 10**7


def max_sum(sizes, factors, limit: float = MAX_SUM_TABLE) -> tuple:
    """Exact ``max_x sum_f f(x_scope)`` over discrete variables of ``sizes``, by variable
    elimination (greedy smallest-table order): ``(best value, assignment list)``.

    ``factors`` are ``[(scope tuple of variable indices, table)]``; a variable in no factor
    gets 0.  An elimination step whose table would exceed ``limit`` entries is refused.

    Examples
    --------
    >>> f = [((0, 1), np.array([[0.0, 2.0], [1.0, 0.0]])), ((1, 2), np.array([[0.0, 0.0], [0.0, 3.0]]))]
    >>> max_sum([2, 2, 2], f)
    (5.0, [0, 1, 1])
    """
    live = [(tuple(s), np.asarray(t, dtype=float)) for s, t in factors]
    remaining = {v for s, _ in live for v in s}
    trace = []  # (variable, scope of the max, argmax table)
    constant = 0.0
    while remaining:
        def cost(v):
            return math.prod(sizes[u] for u in {u for s, _ in live if v in s for u in s})

        v = min(sorted(remaining), key=cost)
        if cost(v) > limit:
            raise ValueError(f"max-sum: eliminating variable {v} needs a table of {cost(v):,} entries "
                             f"(more than {limit:,.0f})")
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
    assignment = [0] * len(sizes)
    for v, rest, arg in reversed(trace):
        assignment[v] = int(arg[tuple(assignment[u] for u in rest)]) if rest else int(arg)
    return constant, assignment


def one_node_policy(model, actions) -> JointPolicy:
    """Each agent ``i`` always doing ``actions[i]`` (a one-node deterministic FSC each).

    Examples
    --------
    >>> import decpomdp as dp
    >>> dp.evaluate(dp.models.dectiger(), one_node_policy(dp.models.dectiger(), [0, 0]))  # both listen
    -20.000000000000004
    """
    return JointPolicy([FSC.deterministic([int(a)], [[0] * ag.observation.size], ag.action.size)
                        for a, ag in zip(actions, model.agents)])


def best_open_loop_by_groups(model, discount=None) -> tuple | None:
    """The best one-node policy ``(policy, value)`` exactly, where the plan splits the model into
    reward groups (a locally interacting model); None where it does not, or where a group has
    more than ``OPEN_LOOP_ENUMERATION`` joint actions of its own.

    A one-node controller plays a fixed action distribution, so the value is multilinear in
    them and a deterministic choice is optimal.  With ``V = sum_k V_k(a_k)`` over the groups
    (each ``V_k`` the group's value when its agents always do ``a_k``, by locality) the best
    joint action is a max-sum problem on the groups' hypergraph (:func:`max_sum`).  The value
    returned is :func:`decpomdp.evaluate`'s.

    Examples
    --------
    >>> import decpomdp as dp
    >>> p, v = best_open_loop_by_groups(dp.models.get("sensors-chain:3"))
    >>> round(v, 6) == round(dp.evaluate(dp.models.get("sensors-chain:3"), p), 6)
    True
    """
    structure = one_node_policy(model, [0] * model.n_agents)
    groups = plan(model, structure).groups
    if not groups:
        return None
    index = {a.name: i for i, a in enumerate(model.agents)}
    scopes = [tuple(index[name] for name in g.agents) for g in groups]
    if any(math.prod(model.agents[i].action.size for i in agents) > OPEN_LOOP_ENUMERATION for agents in scopes):
        return None  # a group's own joint actions are too many to enumerate
    tables = []
    for g in groups:
        agents = tuple(index[name] for name in g.agents)
        sub_model = g.plan.engine.model
        sizes = [model.agents[i].action.size for i in agents]
        table = np.empty(sizes)
        for acts in itertools.product(*(range(n) for n in sizes)):
            table[acts] = evaluate(sub_model, one_node_policy(sub_model, acts), discount)
        tables.append((agents, table))
    _, actions = max_sum([a.action.size for a in model.agents], tables)
    policy = one_node_policy(model, actions)
    return policy, evaluate(model, policy, discount)


def best_open_loop(model, discount=None, engines="auto") -> tuple:
    """The best one-node (open-loop, each agent repeating one action) policy: ``(policy, value)``;
    every joint action up to ``OPEN_LOOP_ENUMERATION``, beyond that max-sum over the reward
    groups where the model decomposes (exact, :func:`best_open_loop_by_groups`), else
    coordinate ascent.

    ``engines`` is the :class:`~decpomdp.inference.plan.EngineChoice` (or a method name) of
    the values compared.

    Examples
    --------
    >>> import decpomdp as dp
    >>> p, v = best_open_loop(dp.models.dectiger())
    >>> round(v, 6), [int(c.pi.argmax()) for c in p.controllers]  # always listen
    (-20.0, [0, 0])
    """
    engines = engines if isinstance(engines, EngineChoice) else EngineChoice(engines)
    actions = [a.action.size for a in model.agents]
    observations = [a.observation.size for a in model.agents]

    def policy_of(joint):
        return JointPolicy([FSC.deterministic([a], [[0] * o], n) for a, o, n in zip(joint, observations, actions)])

    if int(np.prod(actions)) <= OPEN_LOOP_ENUMERATION:
        best = None
        for joint in itertools.product(*(range(n) for n in actions)):
            p = policy_of(joint)
            v = engines.value(model, p, discount)
            if best is None or v > best[1]:
                best = (p, v)
        return best
    grouped = best_open_loop_by_groups(model, discount)
    if grouped is not None:
        return grouped[0], engines.value(model, grouped[0], discount)
    p = policy_of([0] * len(actions))
    policy, value, _ = Improver(model, discount, engines).sweep(p)
    return policy, value


@builtin("open-loop")
class OpenLoopPlanner:
    """The best one-node policy, then sweeps, then growth up to ``Settings.nodes`` nodes per agent,
    every change kept only where the value rises.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.get("meeting"), algorithm="open-loop", nodes=3, restarts=1)
    >>> [h.phase for h in r.history][:2], [c.size for c in r.policy.controllers], round(r.value, 2)
    (['open-loop', 'grow'], [3, 3], 6.36)
    """

    name = "open-loop"

    def describe(self, model, settings) -> str:
        """What a restart of this planner starts from and does (the solve's restart lines)."""
        return "the best one-node (open-loop) policy, then greedy sweeps and growth"

    def sizes_note(self, model, settings) -> str | None:
        """Why its controllers' sizes are not ``Settings.nodes``."""
        return "it starts from one node and adds nodes only while the value rises, up to the nodes asked"

    def __call__(self, context) -> RunResult:
        policy, value = best_open_loop(context.model, context.discount, context.engines)
        scale = reward_scale(context.model, context.discount)
        first = Record(0, scale.likelihood(value), value, context.clock.seconds(), 0, 0, "open-loop")
        context.report(first, policy)
        run = RunResult(policy=policy, value=value, likelihood=first.likelihood, history=[first],
                        stopped=StopReason.FINISHED, seed=context.seed, restart=context.restart, planner=self.name)
        if context.late():
            return run
        run = improve_run(context, run)
        if context.late():
            return run
        return grow_run(context, run)

    def __repr__(self) -> str:
        return "OpenLoopPlanner()"
