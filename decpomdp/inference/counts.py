"""Expected counts of controller parameters (the E-step's sufficient statistics).

For a policy factor ``theta`` the expected count is ``theta`` times the
derivative of the one-slice network

    sum  alpha^(X) * [policy and model factors] * (R^ + gamma / (1 - gamma) * beta^(X'))

with respect to ``theta``: the same contraction with ``theta`` left out and its
indices kept open.  The reward term contains only the current-slice factors
(the reward of the last slice of a T-step DBN is emitted before any transition),
the beta^ term the whole step.  A prior factor (nu) gets ``theta`` times the
derivative of ``sum P(X_0) beta^(X)``.  Kumar & Zilberstein's equations (4)-(6)
are the two-agent Moore special case.

:class:`CountPlans` takes all derivatives of one term from one
:class:`~decpomdp.dbn.Gradient` (a forward and a backward sweep over one
planned tree, sharing every intermediate); the slow reference, one
leave-one-out contraction per factor and term, is
:class:`decpomdp.inference.reference.ReferenceCounts`.
"""

from __future__ import annotations

from ..dbn import Gradient, Slot
from .scale import reward_ranges


def _operands(network):
    model = network.model
    X, Xn, shape = network.state_inds, network.next_inds, network.shape
    return (list(model.transitions) + list(model.observations), Slot(X, shape, "alpha^"), Slot(Xn, shape, "beta^'"),
            Slot(X, shape, "beta^"), [Slot(r.inds, r.shape, f"R^[{r.name}]") for r in model.rewards])


def _rescaled_rewards(model, span: float) -> list:
    """``(R_k - Rmin_k) / span`` for every reward factor of ``model``."""
    return [(r.data - lo) / span for r, (lo, _) in zip(model.rewards, reward_ranges(model))]


class CountPlans:
    """The expected counts of every policy factor of a :class:`PolicyNetwork`.

    One gradient per term (transition, each reward factor, prior), planned
    once; call with the policy's tables and the messages.

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.inference.policy_network import compile_network
    >>> from decpomdp.inference.messages import linear_messages
    >>> from decpomdp.inference.scale import reward_scale
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0); net = compile_network(m, pol)
    >>> priors, tables, scale = net.prior_tables(pol), net.step_tables(pol), reward_scale(m)
    >>> prior, step = CountPlans(net)(priors, tables, linear_messages(net, priors, tables, scale), scale)
    >>> [c.shape for c in step]
    [(2, 3), (2, 2, 2), (2, 3), (2, 2, 2)]
    """

    def __init__(self, network):
        self.network = network
        model_step, alpha, beta_next, beta_now, rewards_hat = _operands(network)
        steps, priors, current = network.step_slots, network.prior_slots, network.current_step
        operands = [alpha] + model_step + list(steps) + [beta_next]
        first = 1 + len(model_step)
        self.transition = Gradient(operands, wrt=range(first, first + len(steps)))
        self.rewards = [Gradient([alpha, r] + [steps[k] for k in current], wrt=range(2, 2 + len(current)))
                        for r in rewards_hat] if current else []
        self.prior = None
        if priors:
            initial = list(network.model.initial)
            self.prior = Gradient(initial + list(priors) + [beta_now],
                                  wrt=range(len(initial), len(initial) + len(priors)))
        self._rewards_hat: dict = {}

    def rewards_hat(self, span: float) -> list:
        """The rescaled reward tables for ``span`` (kept: a run uses one span)."""
        tables = self._rewards_hat.get(span)
        if tables is None:
            tables = self._rewards_hat[span] = _rescaled_rewards(self.network.model, span)
        return tables

    def __call__(self, priors, tables, msg, scale) -> tuple:
        """``(prior_counts, step_counts)`` shaped like the prior and step tables."""
        k = scale.gamma / (1 - scale.gamma)
        _, grads = self.transition(msg.alpha, *tables, msg.beta)
        grads = [k * g for g in grads]
        if self.rewards:
            current = self.network.current_step
            chosen = [tables[j] for j in current]
            for plan, r in zip(self.rewards, self.rewards_hat(scale.span)):
                _, extra = plan(msg.alpha, r, *chosen)
                for j, g in zip(current, extra):
                    grads[j] = grads[j] + g
        step_counts = [t * g for t, g in zip(tables, grads)]
        prior_counts = []
        if self.prior is not None:
            _, grads = self.prior(*priors, msg.beta)
            prior_counts = [t * g for t, g in zip(priors, grads)]
        return prior_counts, step_counts
