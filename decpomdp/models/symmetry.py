"""Interchangeable agents: permutations of the agents that leave the model unchanged.

Agents ``i`` and ``j`` are interchangeable when swapping their action and
observation variables (in both slices) maps the model's factors onto the
model's factors: the same initial distribution, transitions, observations and
rewards, table for table.  Swaps that hold form a group, so the relation is
an equivalence and its classes are found by comparing each agent with one
member of each class.  Where a class holds several agents, one controller
shared by all of them (a tied policy, :meth:`~decpomdp.controllers.JointPolicy.tied`)
loses nothing that symmetry would give, and searching it is a search in one
agent's controller space instead of the joint one.

Only permutations of agent variables are found: a model whose agents are
interchangeable only together with a permutation of state variables (agents
standing at different places, as in the sensor networks or fire fighting) has
singleton classes here.
"""

from __future__ import annotations

import numpy as np

from ..dbn import next_name
from .cache import per_model


def _swap(model, i: int, j: int) -> dict:
    """The renaming of index names that swaps agents ``i`` and ``j``."""
    a, b = model.agents[i], model.agents[j]
    mapping = {}
    for x, y in ((a.action.name, b.action.name), (a.observation.name, b.observation.name)):
        for u, v in ((x, y), (next_name(x), next_name(y))):
            mapping[u], mapping[v] = v, u
    return mapping


def _same(f, g, mapping) -> bool:
    """Whether factor ``f`` renamed by ``mapping`` is factor ``g`` (the same scope, children and table)."""
    inds = tuple(mapping.get(x, x) for x in f.inds)
    if set(inds) != set(g.inds):  # (index names within a factor are distinct)
        return False
    children = None if f.children is None else {mapping.get(c, c) for c in f.children}
    if children != (None if g.children is None else set(g.children)):
        return False
    table = np.transpose(f.data, [inds.index(x) for x in g.inds])
    return table.shape == g.data.shape and bool(np.array_equal(table, g.data))


def _factors_match(fs, mapping) -> bool:
    """Whether renaming maps the list of factors ``fs`` onto itself, each factor onto a distinct one."""
    unused = list(fs)
    for f in fs:
        for k, g in enumerate(unused):
            if _same(f, g, mapping):
                del unused[k]
                break
        else:
            return False
    return True


def swap_is_symmetry(model, i: int, j: int) -> bool:
    """Whether swapping agents ``i`` and ``j`` leaves ``model`` unchanged.

    Examples
    --------
    >>> import decpomdp as dp
    >>> swap_is_symmetry(dp.models.dectiger(3), 0, 2)
    True
    """
    if i == j:
        return True
    a, b = model.agents[i], model.agents[j]
    if a.action.labels != b.action.labels or a.observation.labels != b.observation.labels:
        return False
    mapping = _swap(model, i, j)
    return all(_factors_match(list(fs), mapping)
               for fs in (model.initial, model.transitions, model.observations, model.rewards))


@per_model
def interchangeable_agents(model) -> list:
    """The classes of interchangeable agents of ``model``, as sorted tuples of agent indices
    (each agent in exactly one class; a class of one where an agent has no twin).

    Examples
    --------
    >>> import decpomdp as dp
    >>> interchangeable_agents(dp.models.dectiger(3))
    [(0, 1, 2)]
    >>> interchangeable_agents(dp.models.firefighting(3))
    [(0,), (1,), (2,)]
    """
    classes: list = []  # (computed once per model: a solve asks for every restart)
    for i in range(model.n_agents):
        for members in classes:
            if swap_is_symmetry(model, members[0], i):
                members.append(i)
                break
        else:
            classes.append([i])
    return [tuple(c) for c in classes]


def is_symmetric(model) -> bool:
    """Whether every agent of ``model`` is interchangeable with every other.

    Examples
    --------
    >>> import decpomdp as dp
    >>> is_symmetric(dp.models.dectiger()), is_symmetric(dp.models.firefighting(2))
    (True, False)
    """
    return len(interchangeable_agents(model)) == 1
