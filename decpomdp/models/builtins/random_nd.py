"""Random ND-POMDPs (Nair, Varakantham, Tambe & Yokoo, AAAI 2005), for
scaling experiments on any interaction graph.

Each agent ``i`` has a local state ``s_i`` with transition-independent
dynamics ``P(s_i' | s_i, a_i)`` and observes ``P(o_i' | s_i', a_i)``; the
reward is a sum over the links (or hyperedges) ``l`` of
``R_l(s_l, a_l)``.  Optionally an uncontrollable world state ``u`` (Nair's
``s_u``, dynamics ``P(u' | u)``) enters every local transition, observation
and reward, and per-link uncontrollable states ``u<l>`` enter their link's
reward and its agents' observations.

Every distribution is drawn from a flat Dirichlet, every reward uniformly from
``reward_range``, with ``numpy.random.default_rng(seed)`` in a fixed order, so
a seed determines the model.
"""

from __future__ import annotations

import numbers

import numpy as np

from ...dbn import Factor, Variable
from ..model import Agent, DecPOMDP
from ...lazy import lazy_module

nx = lazy_module("networkx")


def _per_agent(value, n: int, what: str) -> list:
    values = [int(value)] * n if np.isscalar(value) else [int(v) for v in value]
    if len(values) != n or min(values) < 1:
        raise ValueError(f"{what} must be a positive int or one per agent ({n}), got {value!r}")
    return values


def _interaction(graph) -> tuple:
    """``(agent ids, links, default name)`` of an interaction graph (a networkx graph or a list of
    hyperedges), checked: at least one agent, each link of distinct agents."""
    if isinstance(graph, nx.Graph):
        agents_ids = list(graph.nodes)
        links = [tuple(e) for e in graph.edges]
        default_name = graph.graph.get("name") or f"{len(agents_ids)}"
    else:
        links = [tuple(e) for e in graph]
        agents_ids = list(dict.fromkeys(a for e in links for a in e))
        default_name = f"{len(agents_ids)}h"
    if not agents_ids:
        raise ValueError("the interaction graph has no agents")
    for e in links:
        if len(e) < 1 or len(set(e)) != len(e):
            raise ValueError(f"link {e!r} must name distinct agents")
    return agents_ids, links, default_name


def _local_agents(agents_ids, label, S, A, O) -> tuple:
    """Each agent's local state variable ``s<id>`` and its :class:`Agent` (actions ``a<id>``,
    observations ``o<id>``)."""
    local = [Variable(f"s{label[v]}", S[k]) for k, v in enumerate(agents_ids)]
    agents = [Agent(label[v], Variable(f"a{label[v]}", A[k]), Variable(f"o{label[v]}", O[k]))
              for k, v in enumerate(agents_ids)]
    return local, agents


def random_ndpomdp(
    graph,
    n_local_states=2,
    n_actions=2,
    n_observations=2,
    seed: int = 0,
    shared_states: int = 0,
    edge_states: int = 0,
    reward_range: tuple = (0.0, 10.0),
    discount: float = 0.9,
    name: str | None = None,
) -> DecPOMDP:
    """A random transition-independent ND-POMDP on an interaction graph.

    Parameters
    ----------
    graph : networkx.Graph or sequence of tuples
        Agents are the nodes and links the edges; or a list of hyperedges
        (tuples of agent labels; the agents are their members in order of
        appearance).
    n_local_states, n_actions, n_observations : int or sequence of int
        Per agent (one value for all, or one each).
    seed : int
    shared_states : int
        Size of the uncontrollable world state ``u`` (0: none).
    edge_states : int
        Size of an uncontrollable state per link (0: none).
    reward_range : (float, float)
    discount : float
    name : str, optional

    Returns
    -------
    DecPOMDP
        Variables ``s<i>``, ``a<i>``, ``o<i>`` per agent ``i``, ``u`` and
        ``u<i>-<j>`` when asked; one reward factor ``r<i>-<j>`` per link.

    Examples
    --------
    >>> import networkx as nx
    >>> m = random_ndpomdp(nx.path_graph(3), seed=1)
    >>> [f.inds for f in m.rewards]
    [('s0', 's1', 'a0', 'a1'), ('s1', 's2', 'a1', 'a2')]
    >>> m.transitions[0].inds, m.observations[0].inds
    (('s0', 'a0', "s0'"), ("s0'", 'a0', "o0'"))
    """
    agents_ids, links, default_name = _interaction(graph)
    n = len(agents_ids)
    S = _per_agent(n_local_states, n, "n_local_states")
    A = _per_agent(n_actions, n, "n_actions")
    O = _per_agent(n_observations, n, "n_observations")
    rng = np.random.default_rng(seed)
    label = {v: str(v) for v in agents_ids}
    pos = {v: k for k, v in enumerate(agents_ids)}

    local, agents = _local_agents(agents_ids, label, S, A, O)
    shared = [Variable("u", shared_states)] if shared_states else []
    link_name = {e: "-".join(label[v] for v in e) for e in links}
    edge_vars = {e: Variable(f"u{link_name[e]}", edge_states) for e in links} if edge_states else {}
    states = local + shared + list(edge_vars.values())
    domains = {v.name: v for v in states}
    for ag in agents:
        domains[ag.action.name] = ag.action
        domains[ag.observation.name] = ag.observation
    u = [shared[0].name] if shared else []

    def dirichlet(shape):
        return rng.dirichlet(np.ones(shape[-1]), size=shape[:-1])

    initial, transitions, observations, rewards = [], [], [], []
    for k, v in enumerate(agents_ids):
        s, ag = local[k], agents[k]
        initial.append(Factor(dirichlet((S[k],)), [s.name], children=[s.name], name=f"b0({s.name})", domains=domains))
        shape = (S[k],) + ((shared_states,) if shared else ()) + (A[k], S[k])
        transitions.append(
            Factor(dirichlet(shape), [s.name, *u, ag.action.name, s.next], children=[s.next],
                   name=f"P({s.next}|...)", domains=domains)
        )
        mine = [edge_vars[e] for e in links if v in e] if edge_vars else []
        obs_inds = [s.next] + [x + "'" for x in u] + [x.next for x in mine] + [ag.action.name, ag.observation.next]
        obs_shape = (S[k],) + ((shared_states,) if shared else ()) + (edge_states,) * len(mine) + (A[k], O[k])
        observations.append(
            Factor(dirichlet(obs_shape), obs_inds, children=[ag.observation.next], name=f"Z{ag.name}",
                   domains=domains)
        )
    for x in shared + list(edge_vars.values()):
        initial.append(Factor(dirichlet((x.size,)), [x.name], children=[x.name], name=f"b0({x.name})",
                              domains=domains))
        transitions.append(Factor(dirichlet((x.size, x.size)), [x.name, x.next], children=[x.next],
                                  name=f"P({x.next}|{x.name})", domains=domains))
    lo, hi = reward_range
    for e in links:
        ks = [pos[v] for v in e]
        inds = [local[k].name for k in ks] + u + ([edge_vars[e].name] if edge_vars else []) + [
            agents[k].action.name for k in ks
        ]
        shape = [S[k] for k in ks] + ([shared_states] if shared else []) + ([edge_states] if edge_vars else []) + [
            A[k] for k in ks
        ]
        rewards.append(Factor(rng.uniform(lo, hi, size=shape), inds, name=f"r{link_name[e]}", domains=domains))
    return DecPOMDP(
        agents, states, initial, transitions, observations, rewards, discount=discount,
        name=name or f"random-ndpomdp-{default_name}-s{seed}",
    )


#: Largest table :func:`random_coupled` draws for one agent's transition (entries).
MAX_COUPLED_TABLE = 2 ** 20


def random_coupled(
    graph,
    n_local_states=2,
    n_actions=2,
    n_observations=2,
    seed: int = 0,
    coupling: float = 0.5,
    neighbour_actions: bool = False,
    reward_range: tuple = (0.0, 10.0),
    discount: float = 0.9,
    name: str | None = None,
) -> DecPOMDP:
    """A random factored DEC-POMDP whose local states are coupled along the interaction graph.

    As :func:`random_ndpomdp` (local states, local observations, rewards on
    links), but each agent's local transition also depends on its
    neighbours' local states (and, with ``neighbour_actions``, their
    actions), as fire spreads between neighbouring houses:

    ``P(s_i' | s_i, s_N(i), a_i[, a_N(i)]) = (1 - coupling) P_own(s_i' | s_i, a_i)
    + coupling P_nbr(s_i' | s_i, s_N(i), a_i[, a_N(i)])``

    with ``N(i)`` the agents sharing a link with ``i`` and both tables drawn
    from flat Dirichlets.  On a connected graph every link's reward then
    depends, a few steps back, on every agent's state: locality fails
    whenever ``coupling > 0``.  ``coupling = 0`` keeps the neighbour axes,
    with tables constant along them (transition independence declared as
    coupled).

    Draws, with ``numpy.random.default_rng(seed)``, per agent in order: the
    initial distribution, ``P_own``, ``P_nbr`` (agents with neighbours), the
    observation table; then one reward table per link, uniform in
    ``reward_range``.  A seed determines the model.

    Parameters
    ----------
    graph : networkx.Graph or sequence of tuples
        As for :func:`random_ndpomdp`.
    n_local_states, n_actions, n_observations : int or sequence of int
        Per agent (one value for all, or one each).
    seed : int
    coupling : float
        The weight of the neighbours' influence, in [0, 1].
    neighbour_actions : bool
        Whether the neighbours' actions enter the transition too.
    reward_range : (float, float)
    discount : float
    name : str, optional

    Returns
    -------
    DecPOMDP
        Variables ``s<i>``, ``a<i>``, ``o<i>`` per agent ``i``; transition
        factors over ``s<i>``, the neighbours' states in graph order,
        ``a<i>`` (and the neighbours' actions); one reward factor ``r<i>-<j>``
        per link.

    Raises
    ------
    ValueError
        A graph without agents, a link repeating an agent, sizes that are not
        positive, ``coupling`` outside [0, 1], or a transition table above
        :data:`MAX_COUPLED_TABLE` entries (a high-degree agent: use a sparser
        graph or ``neighbour_actions=False``).

    Examples
    --------
    >>> import networkx as nx
    >>> m = random_coupled(nx.path_graph(3), seed=1)
    >>> [f.inds for f in m.transitions]
    [('s0', 's1', 'a0', "s0'"), ('s1', 's0', 's2', 'a1', "s1'"), ('s2', 's1', 'a2', "s2'")]
    >>> random_coupled(nx.path_graph(2), neighbour_actions=True).transitions[0].inds
    ('s0', 's1', 'a0', 'a1', "s0'")
    >>> [f.inds for f in m.rewards]
    [('s0', 's1', 'a0', 'a1'), ('s1', 's2', 'a1', 'a2')]
    """
    agents_ids, links, default_name = _interaction(graph)
    if isinstance(coupling, bool) or not isinstance(coupling, numbers.Real) or not 0.0 <= coupling <= 1.0:
        raise ValueError(f"coupling must be a number in [0, 1], got {coupling!r}")
    n = len(agents_ids)
    S = _per_agent(n_local_states, n, "n_local_states")
    A = _per_agent(n_actions, n, "n_actions")
    O = _per_agent(n_observations, n, "n_observations")
    pos = {v: k for k, v in enumerate(agents_ids)}
    near = [[] for _ in range(n)]
    for e in links:
        for v in e:
            for w in e:
                if w != v and pos[w] not in near[pos[v]]:
                    near[pos[v]].append(pos[w])
    near = [sorted(ks) for ks in near]  # graph order
    for k, ks in enumerate(near):
        entries = S[k] * A[k] * S[k] * int(np.prod([S[j] * (A[j] if neighbour_actions else 1) for j in ks]))
        if entries > MAX_COUPLED_TABLE:
            raise ValueError(f"agent {agents_ids[k]!r} has {len(ks)} neighbours: its coupled transition table would "
                             f"have {entries:,} entries (more than {MAX_COUPLED_TABLE:,}); use a sparser graph"
                             + ("" if not neighbour_actions else " or neighbour_actions=False"))
    rng = np.random.default_rng(seed)
    label = {v: str(v) for v in agents_ids}
    local, agents = _local_agents(agents_ids, label, S, A, O)
    domains = {v.name: v for v in local}
    for ag in agents:
        domains[ag.action.name] = ag.action
        domains[ag.observation.name] = ag.observation

    def dirichlet(shape):
        return rng.dirichlet(np.ones(shape[-1]), size=shape[:-1])

    initial, transitions, observations, rewards = [], [], [], []
    for k in range(n):
        s, ag, ks = local[k], agents[k], near[k]
        initial.append(Factor(dirichlet((S[k],)), [s.name], children=[s.name], name=f"b0({s.name})", domains=domains))
        own = dirichlet((S[k], A[k], S[k]))
        acts = ks if neighbour_actions else []
        shape = (S[k],) + tuple(S[j] for j in ks) + (A[k],) + tuple(A[j] for j in acts) + (S[k],)
        # own[s_i, a_i, s_i'] placed on the axes (s_i, ..., a_i, ..., s_i') of the coupled table
        own = own.reshape((S[k],) + (1,) * len(ks) + (A[k],) + (1,) * len(acts) + (S[k],))
        table = own if not ks else (1.0 - coupling) * own + coupling * dirichlet(shape)
        table = np.broadcast_to(table, shape).copy()
        inds = [s.name] + [local[j].name for j in ks] + [ag.action.name] + [agents[j].action.name for j in acts]
        transitions.append(Factor(table, inds + [s.next], children=[s.next], name=f"P({s.next}|...)",
                                  domains=domains))
        observations.append(Factor(dirichlet((S[k], A[k], O[k])), [s.next, ag.action.name, ag.observation.next],
                                   children=[ag.observation.next], name=f"Z{ag.name}", domains=domains))
    lo, hi = reward_range
    for e in links:
        ks = [pos[v] for v in e]
        inds = [local[k].name for k in ks] + [agents[k].action.name for k in ks]
        shape = [S[k] for k in ks] + [A[k] for k in ks]
        rewards.append(Factor(rng.uniform(lo, hi, size=shape), inds, name=f"r{'-'.join(label[v] for v in e)}",
                              domains=domains))
    return DecPOMDP(
        agents, local, initial, transitions, observations, rewards, discount=discount,
        name=name or f"random-coupled-{default_name}-s{seed}",
    )
