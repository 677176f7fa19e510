"""Fire fighting on a graph (FFG), Oliehoek, Spaan, Whiteson & Vlassis,
"Exploiting locality of interaction in factored Dec-POMDPs", AAMAS 2008.

``N`` agents stand between ``N + 1`` houses in a row: agent ``i`` (1-based) can
fight the fire at house ``i`` ("left") or house ``i + 1`` ("right").  Each
house has a fire level ``0 .. L-1`` (0 = no fire).  The model is factored:

* one state variable per house (``h1 .. h{N+1}``); house ``h``'s next level
  depends on its own level, its neighbours' levels and the actions of the (at
  most two) agents that can reach it;
* per agent, ``P(o_i' | h_i', h_{i+1}', a_i)``: it sees flames at the house it
  went to;
* one reward factor per house.

It is local but does not decompose exactly: neighbouring houses' dynamics are
coupled, so beliefs over houses become correlated.

Constants and their sources
---------------------------
All from MADP's ``ProblemFireFightingGraph`` / ``ProblemFireFightingFactored``
(Oliehoek & Spaan), the reference implementation of the paper, and identical
to the 3-agent instance ``FFG343.pgmx`` (tested):

* no agent at a house: if a neighbour burns, the level rises by one w.p. 0.8
  (stays w.p. 0.2); otherwise a burning house rises w.p. 0.4 (stays w.p. 0.6)
  and a house without fire stays without fire;
* one agent: if a neighbour burns, the level drops by one w.p. 0.6 (stays
  w.p. 0.4); otherwise it drops by one w.p. 1;
* two agents: the fire is extinguished (level 0) w.p. 1;
  levels are clipped to ``0 .. L-1``;
* observation "flames" w.p. 0.2 at level 0, 0.5 at level 1, 0.8 above;
* reward: minus the house's fire level *at the next stage*, summed over houses;
* initial levels uniform and independent; MADP's discount is 1 (finite
  horizon), ours defaults to 0.9.

Our reward factors are over the current slice (the library's convention), so
the next-stage reward enters as its expectation,
``R_h(parents) = -E[h' | parents]``, which gives every policy the same value
(``reward="current"`` charges ``-h`` at the current stage instead).
"""

from __future__ import annotations

import numpy as np

from ...dbn import Factor, Variable
from ..model import Agent, DecPOMDP

ACTIONS = ("left", "right")
OBSERVATIONS = ("flames", "no-flames")
P_FLAMES = (0.2, 0.5, 0.8)  # at level 0, 1, >= 2


def house_transition(level: int, neighbour_burning: bool, agents_here: int, levels: int) -> np.ndarray:
    """``P(next level)`` of one house (the rules above).

    Examples
    --------
    >>> house_transition(1, True, 0, 3).tolist()
    [0.0, 0.2, 0.8]
    >>> house_transition(2, True, 1, 3).tolist()
    [0.0, 0.6, 0.4]
    """
    p = np.zeros(levels)
    higher, lower = min(level + 1, levels - 1), max(level - 1, 0)
    if agents_here >= 2:
        p[0] = 1.0
    elif agents_here == 1:
        if neighbour_burning:
            p[level] += 0.4
            p[lower] += 0.6
        else:
            p[lower] = 1.0  # a house without fire stays without fire (lower == 0)
    else:
        if neighbour_burning:
            p[level] += 0.2
            p[higher] += 0.8
        elif level == 0:
            p[0] = 1.0
        else:
            p[level] += 0.6
            p[higher] += 0.4
    return p


def firefighting(n_agents: int = 2, fire_levels: int = 3, discount: float = 0.9, reward: str = "next") -> DecPOMDP:
    """Fire fighting on a graph: N agents between N+1 houses (Oliehoek et al. 2008).

    Parameters
    ----------
    n_agents : int
        ``N``; there are ``N + 1`` houses.
    fire_levels : int
        ``L >= 2`` levels per house (0 = no fire).
    discount : float
    reward : {"next", "current"}
        ``"next"`` (the paper's, via its expectation): ``-sum_h h'``;
        ``"current"``: ``-sum_h h``.

    Returns
    -------
    DecPOMDP
        Agents ``"1" .. "N"`` with actions ``left``/``right`` and observations
        ``flames``/``no-flames``; state variables ``h1 .. h{N+1}``.

    Examples
    --------
    >>> m = firefighting(3)
    >>> [v.name for v in m.states], m.n_states
    (['h1', 'h2', 'h3', 'h4'], 81)
    >>> [f.inds for f in m.transitions][1]
    ('h1', 'h2', 'h3', 'a1', 'a2', "h2'")
    >>> m.observations[0].inds
    ("h1'", "h2'", 'a1', "o1'")
    """
    if n_agents < 1:
        raise ValueError(f"fire fighting needs at least one agent, got {n_agents}")
    if fire_levels < 2:
        raise ValueError(f"fire fighting needs at least 2 fire levels, got {fire_levels}")
    if reward not in ("next", "current"):
        raise ValueError(f"reward must be 'next' or 'current', got {reward!r}")
    L, H = fire_levels, n_agents + 1
    houses = [Variable(f"h{h}", L) for h in range(1, H + 1)]
    agents = [Agent(str(i), Variable(f"a{i}", ACTIONS), Variable(f"o{i}", OBSERVATIONS)) for i in range(1, n_agents + 1)]
    domains = {v.name: v for v in houses}
    for ag in agents:
        domains[ag.action.name] = ag.action
        domains[ag.observation.name] = ag.observation

    initial = [Factor(np.full(L, 1.0 / L), [v.name], children=[v.name], name=f"b0({v.name})", domains=domains)
               for v in houses]
    transitions, rewards = [], []
    for h in range(1, H + 1):
        neighbours = [k for k in (h - 1, h + 1) if 1 <= k <= H]
        # (agent, action that brings it to house h): agent h-1 goes right, agent h goes left.
        reach = [(i, a) for i, a in ((h - 1, 1), (h, 0)) if 1 <= i <= n_agents]
        parents = sorted([h] + neighbours)
        inds = [f"h{k}" for k in parents] + [f"a{i}" for i, _ in reach]
        shape = [L] * len(parents) + [2] * len(reach)
        P = np.zeros(shape + [L])
        for pos in np.ndindex(*shape):
            levels = dict(zip(parents, pos[: len(parents)]))
            here = sum(pos[len(parents) + k] == a for k, (_, a) in enumerate(reach))
            burning = any(levels[k] > 0 for k in neighbours)
            P[pos] = house_transition(levels[h], burning, here, L)
        transitions.append(
            Factor(P, inds + [f"h{h}'"], children=[f"h{h}'"], name=f"P(h{h}'|...)", domains=domains)
        )
        if reward == "next":
            rewards.append(Factor(-(P @ np.arange(L)), inds, name=f"R{h}", domains=domains))
        else:
            rewards.append(Factor(-np.arange(L, dtype=float), [f"h{h}"], name=f"R{h}", domains=domains))

    observations = []
    p_flames = np.array([P_FLAMES[min(level, 2)] for level in range(L)])
    for i, ag in enumerate(agents, start=1):
        Z = np.zeros((L, L, 2, 2))  # (h_i', h_{i+1}', a_i, o_i')
        for a, at_left in ((0, True), (1, False)):
            p = p_flames[:, None] if at_left else p_flames[None, :]
            Z[:, :, a, 0] = p
            Z[:, :, a, 1] = 1.0 - p
        observations.append(
            Factor(Z, [f"h{i}'", f"h{i + 1}'", ag.action.name, ag.observation.next],
                   children=[ag.observation.next], name=f"O{i}", domains=domains)
        )
    return DecPOMDP(
        agents, houses, initial, transitions, observations, rewards, discount=discount,
        name=f"firefighting-{n_agents}-{H}-{L}",
    )
