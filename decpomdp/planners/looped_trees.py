"""Looped policy trees: every deterministic policy tree of a small horizon, shared by each class of
interchangeable agents, with its leaves looping back to its root.

A policy tree of horizon ``H`` acts at its root, branches on each observation
and acts again, ``H`` times; looping its leaves back to the root makes it a
controller of ``sum_{d < H} O^d`` nodes that repeats the tree for ever.  Where
the agents are interchangeable (:func:`decpomdp.models.interchangeable_agents`)
one tree serves a whole class, so the candidates number ``A^nodes`` per class
instead of per agent, and every one of them is evaluated exactly: the largest
horizon whose candidates fit ``LoopedTreesPlanner.budget`` is searched
exhaustively, the best kept and then improved by greedy sweeps.  The search
ranks the candidates by one exact pass through the trees on the flat joint
tables (``LoopedTreeValues``); each new best is evaluated by the plan,
whose value is the one reported.

This finds what EM's local search misses where the good policies gather
information for a few steps and then act on it together: on Dec-Tiger with
three agents, "listen twice and open the door opposite to the side heard
twice, else listen once more" is such a tree (horizon 3, 7 nodes).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..controllers import FSC, JointPolicy
from ..files import ResourceError, check_memory
from ..inference import reward_scale
from ..inference.scale import discount_of
from ..models import joint_tables
from ..runs import Record, RunResult, StopReason
from .em_starts import shared_classes
from .improve import improve_run
from .registry import builtin

#: Candidates the exhaustive search evaluates at most (each an exact evaluation).
TREE_BUDGET = 3000
#: And the candidates' joint interfaces (states x joint nodes, what one evaluation solves over)
#: summed over them, at most: ``dectiger:3``'s horizon 3 is 2,187 trees of 686 entries.
TREE_WORK = 2_000_000


def tree_nodes(horizon: int, observations: int) -> int:
    """The nodes of a policy tree of ``horizon`` steps: ``sum_{d < horizon} observations^d``.

    Examples
    --------
    >>> tree_nodes(3, 2)
    7
    """
    return sum(observations ** d for d in range(horizon))


def looped_tree(actions, observations: int, n_actions: int) -> FSC:
    """The deterministic controller of the policy tree whose nodes, breadth first from the root, do
    ``actions``, with every leaf looping back to the root (node 0).

    Examples
    --------
    Listen, then open the door opposite to the side heard (Dec-Tiger's actions: listen,
    open-left, open-right; observations: hear-left, hear-right), then again:

    >>> c = looped_tree([0, 2, 1], observations=2, n_actions=3)
    >>> c.lam.argmax(axis=2).tolist()
    [[1, 2], [0, 0], [0, 0]]
    """
    n = len(actions)
    successors = [[observations * i + 1 + o if observations * i + 1 + o < n else 0 for o in range(observations)]
                  for i in range(n)]
    return FSC.deterministic([int(a) for a in actions], successors, n_actions)


def search_horizon(model, classes, budget: int = TREE_BUDGET, work: int = TREE_WORK) -> int:
    """The largest horizon whose looped trees, one per class of ``classes``, number at most
    ``budget`` and sum at most ``work`` interface entries over their evaluations (1: one-node
    policies, always searched).

    Examples
    --------
    >>> import decpomdp as dp
    >>> search_horizon(dp.models.dectiger(3), [(0, 1, 2)]), search_horizon(dp.models.dectiger(5), [(0, 1, 2, 3, 4)])
    (3, 2)
    """
    def count(h):
        return math.prod(model.agents[c[0]].action.size ** tree_nodes(h, model.agents[c[0]].observation.size)
                         for c in classes)

    def entries(h):
        return model.n_states * math.prod(tree_nodes(h, a.observation.size) for a in model.agents)

    horizon = 1
    while count(horizon + 1) <= budget and count(horizon + 1) * entries(horizon + 1) <= work:
        horizon += 1
    return horizon


class LoopedTreeValues:
    """Exact values of looped policy trees of one horizon on a model's flat joint tables, by one
    pass through the trees from each state at once: the discounted reward of a pass ``r(s)`` and
    where the state is when the leaves loop back to the roots, ``P(s, s')``, then ``V = (I -
    gamma^H P)^-1 r`` and the value ``b0 . V``.  The fast path of the search; its reference is
    :func:`decpomdp.evaluate` of :func:`looped_tree` controllers (``tests/test_planners_looped_trees.py``).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(3)
    >>> values = LoopedTreeValues(m, 3)
    >>> round(values([[0, 0, 0, 2, 0, 0, 1]] * 3), 4)  # listen twice, then open
    19.0822
    """

    def __init__(self, model, horizon: int, discount=None):
        obs = [a.observation.size for a in model.agents]
        S, JO = model.n_states, math.prod(obs)
        # The pass's largest arrays: a mass per (joint node, start state, state), split by joint observation.
        check_memory(2 * 8 * S * S * JO * math.prod(o ** (horizon - 1) for o in obs),
                     f"the looped trees' pass on {model.name}", "the search evaluates each tree by the plan instead")
        self.b0, self.T, self.O, self.R = joint_tables(model)
        self.gamma = discount_of(model, discount)
        self.horizon = horizon
        acts = [a.action.size for a in model.agents]
        self.action_strides = [math.prod(acts[i + 1:]) for i in range(len(acts))]
        # Per depth d: each agent's local node (its observation history, mixed radix) of every joint
        # node, agent 0 most significant; and each (joint node, joint observation)'s child.
        self.local, self.child = [], []
        for d in range(horizon):
            sizes = [o ** d for o in obs]
            local = np.array(list(itertools.product(*(range(n) for n in sizes))), dtype=np.int64).reshape(-1, len(obs))
            self.local.append(local)
            joint_obs = np.array(list(itertools.product(*(range(o) for o in obs))), dtype=np.int64).reshape(-1, len(obs))
            nxt = local[:, None, :] * np.array(obs) + joint_obs[None, :, :]  # (J, JO, agents)
            nxt_sizes = [o ** (d + 1) for o in obs]
            strides = np.array([math.prod(nxt_sizes[i + 1:]) for i in range(len(obs))])
            self.child.append((nxt * strides).sum(axis=2))
        self.depth_offsets = [[sum(o ** e for e in range(d)) for o in obs] for d in range(horizon)]

    def __call__(self, trees) -> float:
        """The value of the joint policy in which agent ``i`` follows the looped tree whose nodes,
        breadth first, do ``trees[i]``."""
        S = self.T.shape[0]
        mass = np.eye(S)[None]  # (joint nodes, start state, state)
        reward = np.zeros(S)
        for d in range(self.horizon):
            local = self.local[d]
            ja = np.zeros(len(local), dtype=np.int64)
            for i, tree in enumerate(trees):
                ja += np.asarray(tree)[self.depth_offsets[d][i] + local[:, i]] * self.action_strides[i]
            reward += self.gamma ** d * np.einsum("jxs,sj->x", mass, self.R[:, ja])
            after = np.einsum("jxs,sjt->jxt", mass, self.T[:, ja, :])  # (J, S0, S')
            if d == self.horizon - 1:
                break  # every leaf loops to the roots, whatever is observed
            split = after[:, :, :, None] * self.O[ja][:, None, :, :]  # (J, S0, S', JO)
            mass = np.zeros((self.child[d].size, S, S))
            mass[self.child[d].ravel()] = split.transpose(0, 3, 1, 2).reshape(-1, S, S)
        loop = after.sum(axis=0)
        V = np.linalg.solve(np.eye(S) - self.gamma ** self.horizon * loop, reward)
        return float(self.b0 @ V)


@builtin("looped-trees")
@dataclass(frozen=True)
class LoopedTreesPlanner:
    """Every looped policy tree of the largest horizon within ``budget`` candidates (and
    ``TREE_WORK``), one tree per class of interchangeable agents, evaluated exactly; the best,
    improved by greedy sweeps.

    Examples
    --------
    A small budget searches horizon 2 (27 trees shared by Dec-Tiger's three agents); the
    default's horizon 3 (2,187 trees) finds "listen twice, then open" (19.0822):

    >>> import decpomdp as dp
    >>> from decpomdp.planners import register_planner
    >>> register_planner("looped-trees-27", LoopedTreesPlanner(budget=27))
    >>> r = dp.solve(dp.models.dectiger(3), algorithm="looped-trees-27", restarts=1, bounds=False)
    >>> r.policy.ties, [c.size for c in r.policy.controllers], r.value == dp.evaluate(dp.models.dectiger(3), r.policy)
    ([(0, 1, 2)], [3, 3, 3], True)
    >>> dp.planners.unregister_planner("looped-trees-27")
    """

    budget: int = TREE_BUDGET
    name = "looped-trees"

    def describe(self, model, settings) -> str:
        classes = shared_classes(model, 1)
        h = search_horizon(model, classes, self.budget)
        shared = "one per class of interchangeable agents" if len(classes) < model.n_agents else "one per agent"
        return (f"every looped policy tree of horizon {h} ({shared}), evaluated exactly, the best then improved by "
                "greedy sweeps")

    def sizes_note(self, model, settings) -> str | None:
        h = search_horizon(model, shared_classes(model, 1), self.budget)
        return f"a looped tree of horizon {h} has that many nodes per agent, whatever the nodes asked"

    def __call__(self, context) -> RunResult:
        model = context.model
        classes = shared_classes(model, 1)
        horizon = search_horizon(model, classes, self.budget)
        scale = reward_scale(model, context.discount)
        per_class = []
        for members in classes:
            agent = model.agents[members[0]]
            nodes = tree_nodes(horizon, agent.observation.size)
            per_class.append([(members, choice) for choice in
                              itertools.product(range(agent.action.size), repeat=nodes)])
        try:  # the fast path where the flat joint tables fit; the plan's evaluation otherwise
            fast = LoopedTreeValues(model, horizon, context.discount)
        except (ResourceError, MemoryError):
            fast = None
        best, history = None, []
        for k, combo in enumerate(itertools.product(*per_class)):
            if k % 64 == 0 and best is not None and context.late():
                break
            trees = [None] * model.n_agents
            for members, choice in combo:
                for i in members:
                    trees[i] = choice
            ranked = fast(trees) if fast is not None else None
            if best is not None and ranked is not None and ranked <= best[2] + 1e-9 * max(1.0, abs(best[2])):
                continue  # not better by the exact pass: no controller built
            controllers = [None] * model.n_agents
            for members, choice in combo:
                agent = model.agents[members[0]]
                shared = looped_tree(choice, agent.observation.size, agent.action.size)
                for i in members:
                    controllers[i] = shared
            policy = JointPolicy(controllers)
            value = context.evaluate(policy)  # the value reported: the plan's, as decpomdp evaluate's
            if best is None or value > best[1]:
                best = (policy, value, value if ranked is None else ranked)
                record = Record(len(history), scale.likelihood(value), value, context.clock.seconds(), 0, 0, "trees")
                history.append(record)
                context.report(record, policy)
        policy, value, _ = best
        run = RunResult(policy=policy, value=value, likelihood=history[-1].likelihood, history=history,
                        stopped=StopReason.FINISHED, seed=context.seed, restart=context.restart, planner=self.name)
        if context.late():
            return run
        return improve_run(context, run)
