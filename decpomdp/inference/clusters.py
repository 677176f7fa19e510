"""The factored engine's clusters: a partition of the interface into groups of variables.

The interface X = (state variables, controller nodes) of a model too large
to enumerate is split into *clusters* over which the Boyen-Koller messages
(:mod:`decpomdp.inference.factored_messages`) keep marginals.  Here: the
default clusters (one per state variable, each agent's nodes beside a
variable it acts on), the check that a caller's clusters partition the
interface (:class:`ClusterError` saying which name is wrong), and the
command line's ``--clusters`` syntax.
"""

from __future__ import annotations

from ..dbn import base_name


class ClusterError(ValueError):
    """Clusters that do not partition the interface (the message says which name is wrong)."""


def agent_nodes(model, policy) -> list:
    """Per agent, the names of its controller's node variables (as bound to ``model``).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.firefighting(2)
    >>> agent_nodes(m, dp.random_policy(m, 2, seed=0))
    [['n_1'], ['n_2']]
    """
    return [[v.name for v in c.bind(i, a)[0]] for i, (c, a) in enumerate(zip(policy.controllers, model.agents))]


def _candidates(model, agent) -> list:
    """Indices of the state variables an agent's nodes may join (in the model's state order): those
    whose transitions its action enters and its observation depends on, else those its action
    enters, else those its observation depends on."""
    index = {v.name: k for k, v in enumerate(model.states)}
    acted = {index[base_name(c)] for f in model.transitions if agent.action.name in f.inds
             for c in f.children if base_name(c) in index}
    observed = {index[base_name(i)] for f in model.observations if agent.observation.next in f.children
                for i in f.inds if base_name(i) in index}
    return sorted((acted & observed) or acted or observed)


def default_clusters(model, policy) -> tuple:
    """One cluster per state variable; each agent's node variables join the cluster of a state
    variable its action acts on and its observation depends on (else one its action acts on,
    else one it observes, else a cluster of their own): of those, the one with the fewest
    agents so far, so that neighbours acting on each other's variables spread out.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.firefighting(2)
    >>> default_clusters(m, dp.random_policy(m, 2, seed=0))
    (('h1', 'n_1'), ('h2', 'n_2'), ('h3',))
    >>> t = dp.models.get("recycling-team:3")
    >>> default_clusters(t, dp.random_policy(t, 2, seed=0))
    (('b1', 'n_1'), ('b2', 'n_2'), ('b3', 'n_3'))
    """
    clusters = [[v.name] for v in model.states]
    joined = [0] * len(clusters)
    for agent, nodes in zip(model.agents, agent_nodes(model, policy)):
        candidates = _candidates(model, agent)
        if candidates:
            k = min(candidates, key=lambda c: (joined[c], c))
            clusters[k].extend(nodes)
            joined[k] += 1
        elif nodes:
            clusters.append(list(nodes))
    return tuple(tuple(c) for c in clusters)


def check_clusters(model, policy, clusters) -> tuple:
    """``clusters`` as a partition of the interface, each cluster in the interface's order.

    Parameters
    ----------
    clusters : sequence of sequence of str, or None
        Names of state variables, controller node variables (``n_1``) or
        agents (``"1"``: all its node variables); ``None`` for
        :func:`default_clusters`, ``"joint"`` for one cluster of everything
        (the exact case).

    Raises
    ------
    ClusterError
        A name that is none of these, a variable in two clusters or in none,
        an empty cluster.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.firefighting(2); pol = dp.random_policy(m, 2, seed=0)
    >>> check_clusters(m, pol, [["h2", "h1", "1"], ["h3", "2"]])
    (('h1', 'h2', 'n_1'), ('h3', 'n_2'))
    >>> check_clusters(m, pol, [["h1"], ["h2", "h3", "1"]])
    Traceback (most recent call last):
    ...
    decpomdp.inference.clusters.ClusterError: clusters of model firefighting-2-3-3: n_2 in no cluster (every state variable and controller node must be in exactly one)
    """
    nodes = agent_nodes(model, policy)
    order = [v.name for v in model.states] + [n for ns in nodes for n in ns]
    if clusters is None:
        return default_clusters(model, policy)
    if isinstance(clusters, str):
        if clusters != "joint":
            raise ClusterError(f"clusters must be a list of lists of names, None or 'joint', got {clusters!r}")
        return (tuple(order),)
    by_agent = {a.name: ns for a, ns in zip(model.agents, nodes)}
    position = {n: k for k, n in enumerate(order)}
    where: dict = {}
    out = []
    try:
        groups = [list(c) for c in clusters]
    except TypeError:
        raise ClusterError(f"clusters must be a list of lists of names, got {clusters!r}") from None
    for k, group in enumerate(groups, start=1):
        if not group:
            raise ClusterError(f"cluster {k} is empty")
        names = []
        for name in group:
            if not isinstance(name, str):
                raise ClusterError(f"cluster {k}: {name!r} is not a name")
            if name in position:
                names.append(name)
            elif name in by_agent:
                names.extend(by_agent[name])
            else:
                raise ClusterError(
                    f"cluster {k}: {name!r} is neither a state variable, a controller node nor an agent of model "
                    f"{model.name} (state variables {', '.join(v.name for v in model.states)}; agents "
                    f"{', '.join(a.name for a in model.agents)}; nodes {', '.join(n for ns in nodes for n in ns)})")
        for name in names:
            if name in where and where[name] != k:
                raise ClusterError(f"clusters of model {model.name}: {name} is in clusters {where[name]} and {k}")
            where[name] = k
        out.append(tuple(sorted(set(names), key=position.get)))
    missing = [n for n in order if n not in where]
    if missing:
        raise ClusterError(f"clusters of model {model.name}: {', '.join(missing)} in no cluster (every state "
                           "variable and controller node must be in exactly one)")
    return tuple(out)


def parse_clusters(text: str):
    """The command line's ``--clusters``: ``"h1,1;h2,2;h3"`` (clusters split by ``;``, names by
    ``,``), ``"joint"`` or ``"default"``.

    Examples
    --------
    >>> parse_clusters("h1,1; h2,2 ;h3")
    [['h1', '1'], ['h2', '2'], ['h3']]
    >>> parse_clusters("default") is None
    True
    """
    text = text.strip()
    if text in ("joint", "default"):
        return None if text == "default" else "joint"
    return [[name.strip() for name in part.split(",") if name.strip()] for part in text.split(";")]
