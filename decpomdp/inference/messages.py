"""Mixture-of-DBNs messages on the general network (Kumar & Zilberstein 2010, section 4.1).

The forward messages ``alpha_t(X) = P(X_t = X)`` and backward messages
``beta_tau(X) = P(r=1 | X, tau steps to go)`` are summed into

    alpha^ = sum_t (1 - gamma) gamma^t alpha_t,   beta^ = sum_tau (1 - gamma) gamma^tau beta_tau,

the likelihood is ``L = P(r=1) = sum_X P(X_0) beta^(X)`` and, by Theorem 1
(:mod:`decpomdp.inference.scale`), ``V = (span L + Rmin) / (1 - gamma)``.

Two ways to get the sums: :func:`series_messages` propagates the messages
step by step and stops with the paper's rule (the newest likelihood term is
negligible against the accumulated likelihood); :func:`linear_messages`
solves ``(I - gamma P) beta^ = (1 - gamma) R^`` and its transpose exactly.
Forward messages are distributions and backward messages lie in [0, 1], so
neither underflows however long the horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..runs import poll
from .linear import MESSAGE_TOL, DenseSystem
from .scale import RewardScale


@dataclass(frozen=True)
class Messages:
    """The E-step's summed messages over the interface ``inds``.

    Attributes
    ----------
    alpha : ndarray     alpha^ (sums to 1)
    beta : ndarray      beta^
    reward : ndarray    R^_pi(X), the rescaled expected immediate reward
    likelihood : float  P(r = 1)
    value : float       Theorem 1's value in original reward units
    steps : int         propagation steps used (0 for the linear method)
    inds : tuple of str the interface's indices
    """

    alpha: np.ndarray
    beta: np.ndarray
    reward: np.ndarray
    likelihood: float
    value: float
    steps: int
    inds: tuple


def _inputs(network, priors, tables, scale: RewardScale):
    reward = (network.reward_table(tables) - scale.rmin) / scale.span
    return reward, network.initial_table(priors)


def linear_messages(network, priors, tables, scale: RewardScale) -> Messages:
    """alpha^, beta^ and the likelihood by the two exact linear solves (one factorisation).

    ``priors`` and ``tables`` are the policy's tables in prior- and step-slot
    order (:meth:`PolicyNetwork.prior_tables`, :meth:`PolicyNetwork.step_tables`).

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.inference.policy_network import compile_network
    >>> from decpomdp.inference.scale import reward_scale
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0); net = compile_network(m, pol)
    >>> msg = linear_messages(net, net.prior_tables(pol), net.step_tables(pol), reward_scale(m))
    >>> abs(msg.value - dp.evaluate(m, pol)) < 1e-9, round(float(msg.alpha.sum()), 12)
    (True, 1.0)
    """
    gamma = scale.gamma
    reward, start = _inputs(network, priors, tables, scale)
    system = DenseSystem(network, tables, gamma)
    beta = (1 - gamma) * system.values(reward, MESSAGE_TOL)
    alpha = (1 - gamma) * system.occupancy(start, MESSAGE_TOL)
    likelihood = float(np.sum(start * beta))
    return Messages(alpha, beta, reward, likelihood, scale.value(likelihood), 0, network.state_inds)


def series_steps(gamma: float, tol: float = 1e-10, max_steps: int = 100000) -> int:
    """The steps :func:`series_messages` takes at most at discount ``gamma``: until the neglected
    tail ``gamma^(k+1)`` is below ``tol``.

    Examples
    --------
    >>> series_steps(0.9), series_steps(1.0)
    (218, 100000)
    """
    if not 0.0 < gamma < 1.0:
        return max_steps
    return min(max_steps, max(1, math.ceil(math.log(tol) / math.log(gamma)) - 1))


def series_messages(network, priors, tables, scale: RewardScale, tol: float = 1e-10,
                    max_steps: int = 100000) -> Messages:
    """alpha^, beta^ and the likelihood by step-by-step propagation (the paper's method).

    Stops when the newest likelihood term is below ``tol`` times the
    accumulated likelihood (the paper's rule) and the neglected tail of the
    geometric weights, ``gamma^(k+1)``, is below ``tol``.

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.inference.policy_network import compile_network
    >>> from decpomdp.inference.scale import reward_scale
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0); net = compile_network(m, pol)
    >>> msg = series_messages(net, net.prior_tables(pol), net.step_tables(pol), reward_scale(m))
    >>> abs(msg.value - dp.evaluate(m, pol)) < 1e-6, msg.steps > 100
    (True, True)
    """
    gamma = scale.gamma
    reward, start = _inputs(network, priors, tables, scale)
    a, b = start, reward
    alpha_hat = (1 - gamma) * a
    beta_hat = (1 - gamma) * b
    # L_T for T = t + tau; accumulate sum_T P(T) L_T over T < 2k + 1.
    accumulated = (1 - gamma) * float(np.sum(a * b))
    weight = 1 - gamma
    steps = 0
    for steps in range(1, max_steps + 1):
        poll()  # one long E-step honours the time limit and a stop request
        a_next = network.forward(*tables, a)
        b_next = network.backup(*tables, b)
        weight *= gamma
        alpha_hat += weight * a_next
        beta_hat += weight * b_next
        # The two new mixture components: T = 2k - 1 and T = 2k.
        newest = weight * gamma ** (steps - 1) * float(np.sum(a_next * b)) + weight * gamma**steps * float(
            np.sum(a_next * b_next)
        )
        accumulated += newest
        a, b = a_next, b_next
        # The paper's rule, plus a bound on the neglected tail mass of the sums.
        if newest <= tol * accumulated and gamma ** (steps + 1) <= tol:
            break
    likelihood = float(np.sum(start * beta_hat))
    return Messages(alpha_hat, beta_hat, reward, likelihood, scale.value(likelihood), steps, network.state_inds)
