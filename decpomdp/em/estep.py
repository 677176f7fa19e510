"""The E-step: messages and expected counts, component by component.

What an E-step needs besides the policy's numbers -- the reward components,
their sub-networks and compiled contractions, which controller table feeds
which slot -- depends only on the model and the policy's structure
(:attr:`~decpomdp.controllers.JointPolicy.structure`), so it is worked out
once per structure and reused: an iteration only gathers the tables' arrays
and runs the planned contractions.  Nothing computed from one policy's
numbers is kept for the next.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..inference import sparse
from ..inference.counts import network_counts
from ..inference.decompose import Component, components, sub_model
from ..inference.messages import RewardScale, network_messages, reward_ranges, reward_scale
from ..inference.network import compile_network


@dataclass
class EStep:
    """Expected counts pooled per controller table, and the policy's likelihood.

    Attributes
    ----------
    counts : dict
        ``(id(controller), table name) -> array`` summed over the agents using
        the controller (ties) and over reward components.
    likelihood : float
        ``L = sum_k w_k L_k``.
    value : float
        Theorem 1's value, ``V = (span L + Rmin) / (1 - gamma)``.
    components : list of Component
    """

    counts: dict
    likelihood: float
    value: float
    components: list


@dataclass(frozen=True)
class _Group:
    """One reward group's compiled sub-network and where its slots' tables come from.

    ``prior`` / ``step``: ``(agent index in the model, table name)`` per slot,
    in ``bound.prior`` / ``bound.step`` order; ``pool``: for each count
    (prior then step), its agent, table name and whether it is pooled.
    """

    component: Component
    network: object
    prior: tuple
    step: tuple
    pool: tuple
    rmin: float


def _joint_components(model, bound) -> list:
    """The same reward groups, each on the whole network (the joint reference)."""
    out = []
    all_states = tuple(v.name for v in model.states)
    all_agents = tuple(range(model.n_agents))
    groups = components(model, bound)
    for c in groups:
        whole_model = model if len(groups) == 1 else sub_model(
            model, all_states, all_agents, c.rewards, f"{model.name}[joint:{c.rewards[0]}]")
        out.append((Component(c.rewards, all_states, all_agents, whole_model, True), set(c.agents)))
    return out


def _groups(model, policy, decompose: bool) -> list:
    """The :class:`_Group` list for ``policy``'s structure (built once, cached per model)."""
    per_model = model.cache("estep_plans")
    key = (policy.structure, bool(decompose))
    groups = per_model.get(key)
    if groups is not None:
        return groups
    bound = policy.bind(model)
    found = [(c, None) for c in components(model, bound)] if decompose else _joint_components(model, bound)
    ranges = reward_ranges(model)
    groups = []
    for c, keep in found:
        sub_bound = c.policy(policy).bind(c.model)
        slots = [(c.agents[j], name, part) for j, name, part in sub_bound.owners]
        groups.append(_Group(
            component=c,
            network=compile_network(c.model, sub_bound),
            prior=tuple((i, name) for i, name, part in slots if part == "prior"),
            step=tuple((i, name) for i, name, part in slots if part == "step"),
            pool=tuple((i, name, keep is None or i in keep) for i, name, _ in slots),
            rmin=sum(ranges[k][0] for k in c.rewards),
        ))
    per_model[key] = groups
    return groups


def e_step(model, policy, discount=None, method: str = "auto", decompose: bool = True, anchor=None) -> EStep:
    """Messages and expected counts of every controller table.

    Parameters
    ----------
    decompose : bool
        ``True``: each reward group on its relevant sub-network.  ``False``:
        each group on the whole network, counting only the agents relevant to
        it (the joint reference the decomposition must equal).
    anchor : JointPolicy, optional
        On the sparse path, the policy whose incomplete LU preconditions the
        message solves (an EM run passes a recent policy, see
        :data:`decpomdp.em.run.ANCHOR_EVERY`); other paths ignore it.  It
        changes the solves' rounding, not their results.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> e = e_step(m, pol)
    >>> abs(e.value - dp.evaluate(m, pol)) < 1e-9
    True
    """
    total = reward_scale(model, discount)
    if method in ("auto", "sparse") and sparse.applies(model, policy):
        counts, likelihood = sparse.sparse_e_step(model, policy, total, anchor=anchor)
        return EStep(counts, likelihood, total.value(likelihood), [])
    groups = _groups(model, policy, decompose)
    controllers = policy.controllers
    pooled: dict = {}
    likelihood = 0.0
    for g in groups:
        priors = [controllers[i].prior[name].data for i, name in g.prior]
        tables = [controllers[i].step[name].data for i, name in g.step]
        scale = RewardScale(g.rmin, total.span, total.gamma)
        msg = network_messages(g.network, priors, tables, scale, method)
        likelihood += msg.likelihood
        prior_counts, step_counts = network_counts(g.network, priors, tables, msg, scale)
        for (i, name, use), count in zip(g.pool, prior_counts + step_counts):
            if not use:
                continue
            k = (id(controllers[i]), name)
            pooled[k] = pooled[k] + count if k in pooled else count
    return EStep(pooled, likelihood, total.value(likelihood), [g.component for g in groups])
