"""Monte Carlo simulation of a joint policy, vectorised over episodes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numbers

import numpy as np

from ..controllers import check_policy, generator
from ..dbn import next_name
from ..models import check_model
from ..files import check_memory
from ..runs import poll
from .scale import EvaluationError


@dataclass(frozen=True)
class SimulationResult:
    """Mean discounted return over episodes and its standard error.

    Everywhere the library and the command line print ``mean +- h``, ``h`` is
    :attr:`half_width`: the 95% interval's half-width, 1.96 standard errors.

    Examples
    --------
    >>> r = SimulationResult(10.0, 0.5, 1000, 50)
    >>> r.half_width, r.interval, r.describe()
    (0.98, (9.02, 10.98), '10 +- 0.98 (95% interval; 1000 episodes, horizon 50)')
    """

    mean: float
    stderr: float
    episodes: int
    horizon: int

    #: Standard errors in the half-width of the printed (95%) interval.
    Z95 = 1.96

    @property
    def half_width(self) -> float:
        """Half the 95% interval: ``1.96 * stderr``."""
        return self.Z95 * self.stderr

    @property
    def interval(self) -> tuple:
        """The 95% interval ``(mean - half_width, mean + half_width)``."""
        return (self.mean - self.half_width, self.mean + self.half_width)

    def describe(self) -> str:
        """``mean +- half_width (95% interval; episodes, horizon)``, as the command line prints it;
        one episode has no standard error, and says so."""
        if self.stderr is None or not math.isfinite(self.stderr):
            spread = " (one episode: no standard error"
        else:
            spread = f" +- {self.half_width:.3g} (95% interval"
        return f"{self.mean:.6g}{spread}; {self.episodes} episodes, horizon {self.horizon})"


def sampling_order(factors, known) -> list:
    """Factors ordered so that each one's parents are known or sampled before it."""
    known = set(known)
    pending = list(factors)
    order = []
    while pending:
        ready = [f for f in pending if all(p in known for p in f.parents)]
        if not ready:
            names = ", ".join(f.name for f in pending)
            raise ValueError(f"cannot order factors for sampling (missing parents): {names}")
        for f in ready:
            order.append(f)
            known.update(f.children)
            pending.remove(f)
    return order


def _sampler(factor):
    """Precompute a flat (parents, children) table for vectorised sampling."""
    parents, children = factor.parents, factor.children
    table = factor.transpose(parents + children)
    pshape = table.shape[: len(parents)]
    cshape = table.shape[len(parents):]
    flat = table.reshape(int(np.prod(pshape)) if pshape else 1, -1)
    cumulative = np.cumsum(flat, axis=1)
    cumulative[:, -1] = np.inf  # guard against round-off at the top
    return parents, children, pshape, cshape, cumulative


def _draw(sampler, values, rng, n):
    parents, children, pshape, cshape, cumulative = sampler
    if parents:
        row = np.ravel_multi_index(tuple(values[p] for p in parents), pshape)
    else:
        row = np.zeros(n, dtype=np.intp)
    u = rng.random(n)
    flat_child = (cumulative[row] <= u[:, None]).sum(axis=1)
    for c, v in zip(children, np.unravel_index(flat_child, cshape)):
        values[c] = v


def check_simulation_memory(model, policy, episodes: int, option: str = "episodes") -> None:
    """Refuse (:class:`~decpomdp.files.ResourceError`) simulating ``episodes`` episodes of ``policy``
    (or any policy of its structure) at once where that would need more than the memory limit:
    per episode, the current and next value of every variable and node, the returns and a draw.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> check_simulation_memory(m, pol, 10**12)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    decpomdp.files.ResourceError: simulating 1,000,000,000,000 episodes at once would need about ... TiB, more than ...
    """
    n_values = 2 * (len(model.variables_list()) + len(policy.bind(model).nodes)) + 4
    check_memory(16 * episodes * n_values, f"simulating {episodes:,} episodes at once",
                 f"use fewer {option} (the standard error shrinks as 1/sqrt(episodes)) and average several runs")


def simulate(model, policy, episodes: int = 10000, horizon: int | None = None, seed=None,
             discount=None) -> SimulationResult:
    """Monte Carlo estimate of ``V(b0)``: mean discounted return of sampled episodes.

    Parameters
    ----------
    episodes : int
        Number of independent episodes (simulated together, vectorised), at least 1.
    horizon : int, optional
        Steps per episode, at least 1; default: the smallest H with
        ``gamma**H < 1e-4``.  Required when the discount is 1 (nothing else
        says when to stop).
    seed : int or numpy.random.Generator
    discount : float, optional
        Overrides the model's, in (0, 1].

    Raises
    ------
    EvaluationError
        ``episodes`` or ``horizon`` not an integer >= 1, a discount outside
        (0, 1], or a discount of 1 without a horizon.
    ResourceError
        When the episodes' arrays would need more than the memory limit
        (:func:`decpomdp.files.check_memory`).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> listen = dp.JointPolicy([dp.FSC.deterministic([0], [[0, 0]], 3)] * 2)
    >>> r = simulate(m, listen, episodes=100, seed=0)
    >>> round(r.mean, 6), r.horizon
    (-19.998119, 88)
    """
    check_model(model, "simulate")
    check_policy(policy, "simulate")
    for name, value in (("episodes", episodes), ("horizon", horizon)):
        if value is None and name == "horizon":
            continue
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
            raise EvaluationError(f"{name} must be an integer >= 1, got {value!r}")
    gamma = model.discount if discount is None else float(discount)
    if not 0.0 < gamma <= 1.0:
        raise EvaluationError(f"discount must be in (0, 1], got {gamma!r}")
    if horizon is None:
        if gamma >= 1.0:
            raise EvaluationError(f"model {model.name} has discount 1, so an episode has no natural "
                                  "end: give the number of steps (horizon=H; --horizon H on the command line), or a "
                                  "discount below 1")
        horizon = max(1, int(math.ceil(math.log(1e-4) / math.log(gamma))))
    episodes, horizon = int(episodes), int(horizon)
    try:
        rng = generator(seed)
    except ValueError as exc:
        raise EvaluationError(str(exc)) from None
    bound = policy.bind(model)
    check_simulation_memory(model, policy, episodes)
    prior = [(_sampler(f)) for f in sampling_order(list(model.initial) + list(bound.prior), [])]
    carried = [v.name for v in model.states] + [v.name for v in bound.nodes]
    step_factors = list(model.transitions) + list(model.observations) + list(bound.step)
    step = [_sampler(f) for f in sampling_order(step_factors, carried)]
    rewards = [(f.inds, f.data) for f in model.rewards]
    values: dict = {}
    for s in prior:
        _draw(s, values, rng, episodes)
    returns = np.zeros(episodes)
    weight = 1.0
    for _ in range(horizon):
        poll()  # a long estimate honours the time limit and a stop request
        for s in step:
            _draw(s, values, rng, episodes)
        for inds, data in rewards:
            returns += weight * data[tuple(values[i] for i in inds)]
        weight *= gamma
        values = {v: values[next_name(v)] for v in carried}
    std = float(returns.std(ddof=1)) if episodes > 1 else float("nan")
    return SimulationResult(float(returns.mean()), std / math.sqrt(episodes), episodes, horizon)
