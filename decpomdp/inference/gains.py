"""One-step gains of a Moore FSC agent's choices: what each action and successor is worth.

With the E-step's messages of the current joint policy -- alpha^, how often
each (state, nodes) is occupied, and beta^, what each one is worth -- the
likelihood's part that agent i's node q controls at one step is

    sum_a pi(a | q) [ R(q, a) + sum_{o, n'} lam(n' | q, o) F(q, a, o, n') ]

where ``R(q, a)`` is the expected rescaled reward of action ``a`` at node ``q``
(the other agents acting by their controllers) and ``F(q, a, o, n')`` the
discounted value of moving, after ``a`` and observing ``o``, to node ``n'``
(the others, and agent i later on, by their current controllers).  Both are
derivatives of the one-slice network (:mod:`decpomdp.inference.counts`):
``R`` by the agent's action table, ``F`` by its joint step table
``pi(a | q) lam(n' | q, o)``.  The best deterministic choice for node q
against the current policy is then ``a* = argmax_a R(q, a) + sum_o max_n'
F(q, a, o, n')`` with the maximising successors: a policy-improvement step
for one node (Pajarinen & Peltonen's update for periodic controllers), which
:mod:`decpomdp.planners.improve` accepts only when the exact value rises.  The
start node's worth, ``S(q)``, is the derivative by ``nu``.

:class:`NetworkGains` computes them on the general network; the sparse
engine has its own (:meth:`~decpomdp.inference.engines.sparse.SparseEngine.node_gains`), and the
factored engine builds them from its approximate likelihood's gradients (:func:`gradient_gains`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dbn import Gradient, Slot
from .counts import _operands, _rescaled_rewards


class GainsError(ValueError):
    """Node gains were asked of a controller that is not a Moore FSC."""


@dataclass(frozen=True)
class NodeGains:
    """What an agent's choices are worth against the current joint policy (likelihood units).

    Attributes
    ----------
    reward : (Q, A)        ``R(q, a)``: the expected rescaled reward of action a at node q
    future : (Q, A, O, Q)  ``F(q, a, o, n')``: the discounted value of moving to n' after a and o
    start : (Q,)           ``S(q)``: the value of starting at node q
    """

    reward: np.ndarray
    future: np.ndarray
    start: np.ndarray

    def best(self, allowed=None) -> tuple:
        """Per node, the best action and successors: ``(actions (Q,), successors (Q, O), worth (Q,))``.

        ``allowed`` (Q, Q) bool, optional: ``allowed[q, n']`` when node q may
        move to n' (a periodic controller's next layer).

        Examples
        --------
        >>> g = NodeGains(np.array([[0.0, 1.0]]), np.array([[[[0.5], [0.2]], [[0.1], [0.3]]]]), np.ones(1))
        >>> g.best()
        (array([1]), array([[0, 0]]), array([1.4]))
        """
        future = self.future
        if allowed is not None:
            future = np.where(np.asarray(allowed, dtype=bool)[:, None, None, :], future, -np.inf)
        successors = future.argmax(axis=3)  # (Q, A, O)
        worth = self.reward + np.take_along_axis(future, successors[..., None], axis=3)[..., 0].sum(axis=2)
        actions = worth.argmax(axis=1)
        q = np.arange(worth.shape[0])
        return actions, successors[q, actions], worth[q, actions]


def gradient_gains(lam, pi_gradient, lam_gradient, nu_gradient) -> NodeGains:
    """:class:`NodeGains` from the likelihood's gradients by an agent's tables alone, for engines
    that give no derivative by the joint step ``pi(a | q) lam(n' | q, o)`` (the factored one).

    ``dL/dpi(q, a)`` is the worth of action ``a`` at node ``q`` with the current successors, and
    ``dL/dlam(q, o, n')`` that of successor ``n'`` after the current action.  The future is taken
    as the latter for every action, and the reward as the rest of the former, so that
    :meth:`NodeGains.best` picks, per node, the action that is best with the current successors and
    the successors that are best after the current action: the joint choice to first order, which
    :mod:`decpomdp.planners.improve` keeps only where the value rises.  Constants per node (the
    gradients of normalised tables are defined up to them) do not change the choice.

    Examples
    --------
    >>> lam = np.ones((1, 2, 1)); g = gradient_gains(lam, np.array([[1.0, 3.0]]), np.full((1, 2, 1), 0.5), np.ones(1))
    >>> g.best()[0], g.reward.tolist()
    (array([1]), [[0.0, 2.0]])
    """
    lam, pi_gradient, lam_gradient = (np.asarray(x, dtype=float) for x in (lam, pi_gradient, lam_gradient))
    Q, A = pi_gradient.shape
    current = np.einsum("qon,qon->q", lam, lam_gradient)  # the successors' part of dL/dpi(q, .)
    future = np.broadcast_to(lam_gradient[:, None, :, :], (Q, A) + lam_gradient.shape[1:])
    return NodeGains(pi_gradient - current[:, None], future, np.asarray(nu_gradient, dtype=float))


def fsc_slots(network, agent: int) -> tuple:
    """Positions of agent ``agent``'s ``pi`` and ``lam`` among the network's step slots
    and of its ``nu`` among the prior slots (a :class:`GainsError` unless it is a Moore FSC)."""
    owners = network.step_owners
    mine = {name: k for k, (i, name) in enumerate(owners) if i == agent}
    prior = [k for k, (i, name) in enumerate(network.prior_owners) if i == agent]
    if set(mine) != {"pi", "lam"} or len(prior) != 1:
        raise GainsError(f"agent {agent}: node gains need a Moore FSC (tables nu, pi, lam), not tables "
                         f"{sorted(mine)}")
    pi, lam = network.step_slots[mine["pi"]], network.step_slots[mine["lam"]]
    if len(pi.inds) != 2 or len(lam.inds) != 3 or pi.inds[0] != lam.inds[0]:
        raise GainsError(f"agent {agent}: node gains need pi(a|n) and lam(n'|n,o'), got {pi.inds}, {lam.inds}")
    return mine["pi"], mine["lam"], prior[0]


class NetworkGains:
    """:class:`NodeGains` of one agent on a :class:`~decpomdp.inference.policy_network.PolicyNetwork` (planned once).

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.inference.messages import linear_messages
    >>> from decpomdp.inference.policy_network import compile_network
    >>> from decpomdp.inference.scale import reward_scale
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0); net = compile_network(m, pol)
    >>> priors, tables, scale = net.prior_tables(pol), net.step_tables(pol), reward_scale(m)
    >>> g = NetworkGains(net, 0)(priors, tables, linear_messages(net, priors, tables, scale), scale)
    >>> g.reward.shape, g.future.shape, g.start.shape
    ((2, 3), (2, 3, 2, 2), (2,))
    """

    def __init__(self, network, agent: int):
        self.network, self.agent = network, agent
        self.pi, self.lam, self.nu = fsc_slots(network, agent)
        model_step, alpha, beta_next, beta_now, rewards_hat = _operands(network)
        steps = network.step_slots
        pi, lam = steps[self.pi], steps[self.lam]
        joint = Slot((pi.inds[0], pi.inds[1], lam.inds[1], lam.inds[2]),
                     (pi.shape[0], pi.shape[1], lam.shape[1], lam.shape[2]), "pi*lam")
        self.others = [k for k in range(len(steps)) if k not in (self.pi, self.lam)]
        operands = [alpha] + model_step + [steps[k] for k in self.others] + [joint, beta_next]
        self._future = Gradient(operands, wrt=[len(operands) - 2])
        current = [k for k in network.current_step]
        self.current = current
        position = current.index(self.pi)
        self._rewards = [Gradient([alpha, r] + [steps[k] for k in current], wrt=[2 + position]) for r in rewards_hat]
        initial = list(network.model.initial)
        self._start = Gradient(initial + list(network.prior_slots) + [beta_now], wrt=[len(initial) + self.nu])

    def __call__(self, priors, tables, msg, scale) -> NodeGains:
        k = scale.gamma / (1 - scale.gamma)
        joint = tables[self.pi][:, :, None, None] * tables[self.lam][:, None, :, :]  # pi(a|q) lam(n'|q,o)
        _, (future,) = self._future(msg.alpha, *[tables[j] for j in self.others], joint, msg.beta)
        reward = 0.0
        chosen = [tables[j] for j in self.current]
        for plan, r in zip(self._rewards, _rescaled_rewards(self.network.model, scale.span)):
            _, (g,) = plan(msg.alpha, r, *chosen)
            reward = reward + g
        _, (start,) = self._start(*priors, msg.beta)
        reward = np.broadcast_to(reward, tables[self.pi].shape) if np.ndim(reward) == 0 else reward
        return NodeGains(np.array(reward), k * future, start)
