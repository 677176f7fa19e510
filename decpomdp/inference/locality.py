"""Locality: each reward component only needs the sub-network that can influence it.

The reward ``R = sum_k R_k`` makes the likelihood a mixture ``L = sum_k w_k L_k``.
Component k's likelihood depends only on the variables whose past can
influence ``R_k``'s scope: the ancestors of that scope in the *rolled-up*
dependency graph (every factor's parents -> children, slices merged), a
fixpoint of parents across slices computed with networkx.  Component k's
DBN is that sub-network; its messages, counts and value are computed there
alone.  For ND-POMDPs (transition and observation independence, rewards on
hyperedges) a sub-network holds one hyperedge's agents and the uncontrollable
state they observe, so the work grows with the number of hyperedges, not
exponentially with the number of agents.

Components with the same relevant sub-network are grouped (their rescaled
rewards add).  A group whose sub-network is the whole model is the joint path.

Groups whose sub-networks are equal up to the names of their variables (the
same factor tables in the same order, as on the repeated cells of a chain of
sensors) share one sub-model with canonical names (``s0, s1, ...`` for states,
agents ``"0", "1", ...`` with ``a0``/``o0``, ...), so its network is compiled
once: the compiled plans depend only on the sub-model and the controllers'
shapes, and each group passes its own agents' controller tables.
"""

from __future__ import annotations

from dataclasses import dataclass


from ..controllers import JointPolicy
from ..dbn import Factor, Variable, base_name
from ..models import Agent, DecPOMDP
from ..models.cache import per_model
from ..lazy import lazy_module

nx = lazy_module("networkx")


@dataclass(frozen=True)
class Component:
    """A group of reward factors and the sub-network that can influence them.

    Attributes
    ----------
    rewards : tuple of int      indices into ``model.rewards``
    states : tuple of str       relevant state variables (the model's names)
    agents : tuple of int       relevant agents (indices into the model's agents)
    model : DecPOMDP            the sub-model (those states, agents, factors and
                                rewards); for a local group its variables have
                                canonical names and it is shared with the groups
                                whose sub-networks are equal (see the module notes):
                                its agent ``j`` is the model's agent ``agents[j]``,
                                its state ``s{k}`` the state ``states[k]``
    whole : bool                the sub-network is the entire model
    """

    rewards: tuple
    states: tuple
    agents: tuple
    model: object
    whole: bool

    def policy(self, policy: JointPolicy) -> JointPolicy:
        """The sub-policy of the relevant agents (controller objects shared, so ties hold)."""
        return JointPolicy([policy.controllers[i] for i in self.agents])

    @property
    def size(self) -> int:
        """Number of joint states of the sub-model (nodes not included)."""
        return self.model.n_states


def dependency_graph(model, bound) -> nx.DiGraph:
    """Rolled-up dependencies over base variable names: parent -> child for every factor."""
    g = nx.DiGraph()
    factors = list(model.initial) + list(model.transitions) + list(model.observations)
    factors += list(bound.prior) + list(bound.step)
    for f in factors:
        for c in f.children:
            g.add_node(base_name(c))
            for p in f.parents:
                g.add_edge(base_name(p), base_name(c))
    return g


def relevant_sets(model, bound, reward, graph: nx.DiGraph | None = None) -> tuple:
    """``(state names, agent indices)`` whose past can influence ``reward``.

    ``graph`` is :func:`dependency_graph` of ``model`` and ``bound`` (built
    here when not given; :func:`components` builds it once for all rewards).
    """
    g = dependency_graph(model, bound) if graph is None else graph
    scope = {base_name(i) for i in reward.inds}
    relevant = set(scope)
    for v in scope:
        if v in g:
            relevant |= nx.ancestors(g, v)
    action_of = {a.action.name: i for i, a in enumerate(model.agents)}
    agents = set()
    while True:  # a relevant agent brings its observation (and its ancestors)
        new = {action_of[v] for v in relevant if v in action_of} - agents
        if not new:
            break
        agents |= new
        for i in new:
            obs = model.agents[i].observation.name
            relevant |= {obs} | (nx.ancestors(g, obs) if obs in g else set())
    states = tuple(v.name for v in model.states if v.name in relevant)
    return states, tuple(sorted(agents))


def _restrict(factor: Factor, keep) -> Factor | None:
    """``factor`` with its children outside ``keep`` summed out (None if no child is kept)."""
    kept = [c for c in factor.children if base_name(c) in keep]
    if not kept:
        return None
    if len(kept) == len(factor.children):
        return factor
    drop = [c for c in factor.children if c not in kept]
    missing = [p for p in factor.parents if base_name(p) not in keep]
    if missing:
        raise ValueError(f"factor {factor.name}: relevant children depend on {missing}, outside the sub-network")
    return factor.marginalize(drop, name=f"{factor.name}|{','.join(kept)}")


#: Name of the one-value state variable of a sub-network that no state
#: variable can influence (rewards on actions of blind agents, zero links).
NO_STATE = "_nostate"


def _child_index(factors) -> dict:
    """Base name of a child -> positions in ``factors`` of the factors defining it."""
    index: dict = {}
    for k, f in enumerate(factors):
        for c in f.children:
            index.setdefault(base_name(c), []).append(k)
    return index


def sub_model(model, states, agents, rewards, name: str, _index=None):
    """The DEC-POMDP restricted to ``states`` and ``agents`` with ``rewards``.

    Without any relevant state variable (e.g. a reward over the actions of
    agents whose observations depend on no state) the sub-model gets one
    state variable with a single value, :data:`NO_STATE`.
    """
    keep = set(states) | {model.agents[i].action.name for i in agents} | {
        model.agents[i].observation.name for i in agents
    }

    # Only factors with a child in ``keep`` can survive; ``_index`` (from
    # :func:`components`, per factor list) finds them without a scan of all.
    index = _index or {}

    def restrict_all(part, factors):
        if part in index:
            where = sorted({k for v in keep for k in index[part].get(v, ())})
            factors = [factors[k] for k in where]
        return [r for r in (_restrict(f, keep) for f in factors) if r is not None]

    state_vars = [v for v in model.states if v.name in states]
    initial, transitions = restrict_all("initial", model.initial), restrict_all("transitions", model.transitions)
    if not state_vars:
        dummy = Variable(NO_STATE, 1)
        state_vars = [dummy]
        initial = [Factor([1.0], [NO_STATE], children=[NO_STATE], name=f"b0({NO_STATE})")]
        transitions = [Factor([[1.0]], [NO_STATE, dummy.next], children=[dummy.next], name=f"P({dummy.next})")]
    return DecPOMDP(
        [model.agents[i] for i in agents],
        state_vars,
        initial,
        transitions,
        restrict_all("observations", model.observations),
        [model.rewards[k] for k in rewards],
        discount=model.discount,
        name=name,
    )


def _canonical(sub, name: str):
    """``(key, canonical sub-model)``: ``sub`` with variables renamed by position.

    Two sub-models with equal keys have the same variables (sizes) and the
    same factors (indices after renaming, children, tables) in the same order.
    """
    mapping: dict = {}
    states = []
    for k, v in enumerate(sub.states):
        new = Variable(f"s{k}", v.size)
        mapping[v.name], mapping[v.next] = new.name, new.next
        states.append(new)
    agents = []
    for j, a in enumerate(sub.agents):
        act, obs = Variable(f"a{j}", a.action.size), Variable(f"o{j}", a.observation.size)
        mapping[a.action.name], mapping[a.observation.name], mapping[a.observation.next] = act.name, obs.name, obs.next
        agents.append(Agent(str(j), act, obs))
    domains = {v.name: v for v in states}
    domains.update({v.name: v for a in agents for v in (a.action, a.observation)})
    parts = []
    key = [sub.discount, tuple(v.size for v in states), tuple((a.action.size, a.observation.size) for a in agents)]
    for factors in (sub.initial, sub.transitions, sub.observations, sub.rewards):
        renamed = []
        for f in factors:
            inds = [mapping.get(i, i) for i in f.inds]
            g = f.rename(mapping, domains={base_name(i): domains[base_name(i)] for i in inds})
            renamed.append(g)
            key.append((g.inds, g.children, g.data.shape, g.data.dtype.str, g.data.tobytes()))
        parts.append(renamed)
        key.append(None)  # separates the factor lists
    model = DecPOMDP(agents, states, *parts, discount=sub.discount, name=name)
    return tuple(key), model


@per_model
def _shared_subnetworks(model) -> dict:
    """Canonical sub-models of ``model`` by content key (see :func:`_canonical`)."""
    return {}


def _shared(model, sub, size_label: str):
    """The canonical sub-model equal to ``sub``, shared per ``model``."""
    key, canonical = _canonical(sub, f"{model.name}[local:{size_label}]")
    return _shared_subnetworks(model).setdefault(key, canonical)


@per_model(key=lambda policy: policy.structure)
def components(model, policy) -> tuple:
    """The reward components of ``model`` grouped by relevant sub-network
    (worked out once per policy structure).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> [c.whole for c in components(m, dp.random_policy(m, 2, seed=0))]
    [True]
    """
    bound = policy.bind(model)
    graph = dependency_graph(model, bound)
    groups: dict = {}
    for k, r in enumerate(model.rewards):
        states, agents = relevant_sets(model, bound, r, graph)
        groups.setdefault((states, agents), []).append(k)
    index = {part: _child_index(getattr(model, part)) for part in ("initial", "transitions", "observations")}
    out = []
    all_states = tuple(v.name for v in model.states)
    all_agents = tuple(range(model.n_agents))
    for (states, agents), ks in groups.items():
        whole = states == all_states and agents == all_agents
        if whole:
            sub = model if len(groups) == 1 else sub_model(model, states, agents, ks, f"{model.name}[joint]", index)
        else:
            label = ",".join(model.agents[i].name for i in agents)
            sub = sub_model(model, states, agents, ks, f"{model.name}[{label}]", index)
            sub = _shared(model, sub, f"{len(agents)} agents, {sub.n_states} states")
        out.append(Component(tuple(ks), states, agents, sub, whole))
    return tuple(out)


def whole_model_components(model, policy) -> tuple:
    """The same reward groups as :func:`components`, each on the whole network
    (the reference the locality must equal: a group's counts of the agents
    outside its sub-network are not used).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.random_ndpomdp([(0, 1), (1, 2)], seed=0)
    >>> [c.model.n_agents for c in whole_model_components(m, dp.random_policy(m, 2, seed=0))]
    [3, 3]
    """
    all_states = tuple(v.name for v in model.states)
    all_agents = tuple(range(model.n_agents))
    groups = components(model, policy)
    out = []
    for c in groups:
        whole = model if len(groups) == 1 else sub_model(
            model, all_states, all_agents, c.rewards, f"{model.name}[joint:{c.rewards[0]}]")
        out.append(Component(c.rewards, all_states, all_agents, whole, True))
    return tuple(out)


__all__ = [
    "Component",
    "components",
    "dependency_graph",
    "relevant_sets",
    "sub_model",
    "whole_model_components",
]
