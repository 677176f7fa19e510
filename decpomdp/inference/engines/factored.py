"""The approximate engine for factored models too large to enumerate (:mod:`decpomdp.inference.factored_messages`).

Its values and likelihoods are approximations (:attr:`Engine.exact` is
False): Boyen-Koller forward messages over clusters of state variables and
controller nodes, backward messages as sums of local terms.  With one
cluster holding every variable (``clusters="joint"``) it is exact, and slower
than the exact engines.  The automatic choice takes it when the exact
joint would exceed :data:`EXACT_LIMIT` interface entries and the model
splits into several clusters; ``method="factored"`` forces it on any model,
to compare.
"""

from __future__ import annotations

import math

from ...files import check_memory
from ...models.cache import per_model
from ..clusters import check_clusters, default_clusters
from ..factored_messages import FORWARD_TOL, FactoredNetwork
from ..gains import GainsError, NodeGains, gradient_gains
from .base import Assessment, Engine, EStep, agent_counts, interface_sizes, register, work_seconds

#: The exact engines' bound: from this many interface entries (joint states x
#: joint nodes: 512 KiB per message, and the exact engines hold tens of
#: messages and a kernel or matrix many times larger) the automatic choice
#: takes the factored engine for models that split into clusters.
EXACT_LIMIT = 2 ** 16


@per_model(key=lambda policy, clusters: (policy.structure, clusters))
def factored_network(model, policy, clusters) -> FactoredNetwork:
    """The :class:`~decpomdp.inference.factored_messages.FactoredNetwork` for a structure and clusters (built once)."""
    return FactoredNetwork(model, policy, clusters)


def forward_steps(gamma: float) -> int:
    """The most forward steps the factored series takes at discount ``gamma`` (its tail rule).

    Examples
    --------
    >>> forward_steps(0.9)
    241
    """
    return int(math.ceil(math.log(FORWARD_TOL) / math.log(gamma)))


def _entries(sizes) -> str:
    return f"{sizes:,} entr{'y' if sizes == 1 else 'ies'}"


@register
class FactoredEngine(Engine):
    """Factored (Boyen-Koller) messages over clusters; approximate values and E-steps.

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
    clusters : sequence of sequence of str, "joint" or None
        See :func:`~decpomdp.inference.clusters.check_clusters`; default one
        cluster per state variable with the nodes of the agents acting on it.

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.inference.scale import reward_scale
    >>> m = dp.models.firefighting(2); pol = dp.random_policy(m, 2, seed=0); scale = reward_scale(m)
    >>> exact = FactoredEngine(m, pol, clusters="joint")
    >>> abs(exact.value(pol, scale) - dp.evaluate(m, pol)) < 1e-9
    True
    >>> approx = FactoredEngine(m, pol)
    >>> approx.clusters
    (('h1', 'n_1'), ('h2', 'n_2'), ('h3',))
    >>> abs(approx.value(pol, scale) - dp.evaluate(m, pol)) < 0.05 * abs(dp.evaluate(m, pol))
    True
    """

    name = "factored"
    summary = "Boyen-Koller messages over clusters of state variables and nodes (approximate)"
    exact = False

    def __init__(self, model, policy, clusters=None):
        super().__init__(model, policy)
        self.clusters = check_clusters(model, policy, clusters)
        sizes = {v.name: v.size for v in model.states}
        for i, (c, a) in enumerate(zip(policy.controllers, model.agents)):
            sizes.update({v.name: v.size for v in c.bind(i, a)[0]})
        biggest = max(self.clusters, key=lambda c: math.prod(sizes[v] for v in c))
        check_memory(8 * 8 * math.prod(sizes[v] for v in biggest),
                     f"the factored engine's cluster {{{', '.join(biggest)}}} "
                     f"({_entries(math.prod(sizes[v] for v in biggest))})",
                     "split it into smaller clusters (--clusters)")
        self.network = factored_network(model, policy, self.clusters)
        net = self.network
        # The forward series keeps every step's marginals for the adjoints: at most
        # the steps its tail rule allows at the model's discount (a fixed point ends it sooner).
        steps = forward_steps(model.discount if 0.0 < model.discount < 1.0 else 0.99)
        check_memory(8 * net.working_entries(steps),
                     f"the factored engine for model {model.name} ({len(self.clusters)} clusters, largest "
                     f"{_entries(max(net.cluster_sizes))}; reward scopes up to "
                     f"{_entries(max(net.scope_sizes(), default=1))}; up to {steps:,} forward steps kept)",
                     "use smaller clusters (--clusters) or fewer controller nodes")

    @classmethod
    def build(cls, model, policy, facts):
        """The engine over the caller's clusters (``facts.clusters``; None for the defaults)."""
        return cls(model, policy, facts.clusters)

    @classmethod
    def assess(cls, model, policy) -> Assessment:
        states, nodes = interface_sizes(model, policy)
        size = states * nodes
        n = len(default_clusters(model, policy))
        if n < 2:
            return Assessment(True, False, "the model does not split into clusters (one state variable)")
        if size <= EXACT_LIMIT:
            return Assessment(True, False, f"{size:,} interface entries <= {EXACT_LIMIT:,}: exact engines fit")
        return Assessment(True, True, f"{size:,} interface entries > {EXACT_LIMIT:,} (the exact engines' bound): "
                                      f"approximate messages over {n} clusters")

    def e_step(self, policy, scale, state=None) -> EStep:
        net = self.network
        likelihood, prior, step = net.counts(net.tables(policy), scale.span, scale.gamma)
        counts = agent_counts(self.model, net.prior_owners + net.step_owners, prior + step)
        return EStep(counts, likelihood, scale.value(likelihood), None)

    def node_gains(self, policy, scale, agent: int) -> NodeGains:
        """:class:`~decpomdp.inference.gains.NodeGains` of a Moore FSC agent against ``policy``, from the
        approximate likelihood's gradients (:func:`gradient_gains`)."""
        net = self.network
        mine = {name: k for k, (i, name) in enumerate(net.step_owners) if i == agent}
        prior = [k for k, (i, name) in enumerate(net.prior_owners) if i == agent]
        if set(mine) != {"pi", "lam"} or len(prior) != 1:
            raise GainsError(f"agent {agent}: node gains need a Moore FSC (tables nu, pi, lam), not tables "
                             f"{sorted(mine)}")
        tables = net.tables(policy)
        _, prior_grads, step_grads = net.gradients(tables, scale.span, scale.gamma)
        return gradient_gains(tables["step"][mine["lam"]], step_grads[mine["pi"]], step_grads[mine["lam"]],
                              prior_grads[prior[0]])

    def value(self, policy, scale) -> float:
        """The approximate ``V(b0)``: Theorem 1's value of the forward likelihood under ``scale``."""
        return scale.value(self.network.likelihood(self.network.tables(policy), scale.span, scale.gamma))

    size_meanings = {"clusters": "the forward messages keep one distribution per cluster",
                     "largest cluster": "entries of the largest cluster's distribution",
                     "largest reward scope": "entries of the largest reward factor's table, one per joint value of "
                                             "its variables"}

    def e_step_seconds(self, gamma: float) -> float:
        """The forward series' steps (at most the tail rule's at ``gamma``), each a cluster update
        and the expected rewards, then as many reverse-mode steps (about three times each)."""
        net = self.network
        parts = list(net.forward) + list(net.expect)
        steps = forward_steps(gamma if 0.0 < gamma < 1.0 else 0.99)
        return work_seconds(4 * steps * sum(p.cost for p in parts), 2 * steps * len(parts))

    def sizes(self) -> dict:
        net = self.network
        return {"clusters": len(self.clusters), "largest cluster": max(net.cluster_sizes),
                "largest reward scope": max(net.scope_sizes(), default=1)}

    def describe(self, limit: int = 8) -> list:
        """Lines naming the clusters (the first ``limit``, then how many more)."""
        shown = " ".join("{" + ",".join(c) + "}" for c in self.clusters[:limit])
        more = len(self.clusters) - limit
        return [f"  the clusters: {shown}" + (f" ... and {more} more" if more > 0 else "")]
