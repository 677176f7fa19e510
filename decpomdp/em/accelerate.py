"""Accelerated EM: extrapolate the fixed-point map theta -> M(E(theta)), keeping the history monotone.

EM is a fixed-point iteration on the controller tables; near a fixed point it
converges linearly, often very slowly.  An accelerator proposes better
points from a few EM steps without touching the E- or M-step, so it works
for any controller structure the generic M-step handles, on every engine,
for any number of agents.  Each accelerator is a *step* function::

    step(em, policy, budget, state) -> Step

that starts from ``policy`` (not yet evaluated), performs at most ``budget``
E-steps through ``em`` (:class:`Iteration`), and returns the evaluated
policies it accepts, in order, with non-decreasing likelihoods, the policy
the next step starts from, and its own state for the next step.  A run
commits between steps, so its state there (the policy, the engine's state and
the accelerator's JSON-able state) continues to exactly the uninterrupted
trajectory.  Under a time limit an E-step after the step's first may be cut
(:class:`~decpomdp.runs.TimeUp`); the step then returns the points evaluated
so far and the plain EM point after the last of them, as a plain step would
have, so that a run's first step (which always runs) passes the deadline by
one E-step at most.

* ``"none"``: plain EM, one E-step and one M-step per step (the paper).
* ``"squarem"``: SQUAREM (Varadhan & Roland 2008, scheme S3 with an adaptive
  maximal step): from ``theta0``, two EM steps give ``theta1``, ``theta2``; with
  ``r = theta1 - theta0``, ``v = theta2 - 2 theta1 + theta0`` and
  ``alpha = -|r| / |v|`` clipped to ``[-step_max, -1]``, the extrapolated
  ``theta' = theta0 - 2 alpha r + alpha^2 v`` is projected back onto the
  simplex (negative entries cut to 0, rows renormalised) and evaluated.  It is
  accepted only if its likelihood is at least ``theta1``'s; then the next step
  starts from ``M(E(theta'))`` (which EM guarantees is no worse).  Otherwise
  the step falls back to ``theta2``, the plain EM point, and the maximal step
  shrinks.  ``step_max`` grows fourfold each time a step at the bound is
  accepted.

``python benchmarks/convergence.py`` measures them against each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..runs import TimeUp, poll, watching
from .mstep import m_step

#: SQUAREM's maximal step starts at 1 (plain EM) and grows by this factor.
STEP_FACTOR = 4.0


class Iteration:
    """E- and M-steps of one run: counts them and carries the engine's state.

    Parameters
    ----------
    engine : Engine
    scale : RewardScale
    floor : float
        The M-step's floor.
    engine_state : object
        The engine's state before the next E-step.
    e_steps, m_steps : int
        Counts so far (a resumed run continues them).
    clock : Clock, optional
        Past its deadline an E-step is cut (:class:`~decpomdp.runs.TimeUp`), except the
        ``unwatched`` next ones.
    """

    def __init__(self, engine, scale, floor: float, engine_state=None, e_steps: int = 0, m_steps: int = 0,
                 clock=None):
        self.engine, self.scale, self.floor = engine, scale, floor
        self.engine_state = engine_state
        self.e_steps, self.m_steps = int(e_steps), int(m_steps)
        self.clock, self.unwatched = clock, 0

    def e(self, policy):
        """The E-step of ``policy`` (its likelihood and counts)."""
        watch = self.clock if self.unwatched <= 0 else None
        self.unwatched -= 1
        with watching(watch):
            poll()  # none begins past the deadline, whether or not the engine polls within it
            estep = self.engine.e_step(policy, self.scale, self.engine_state)
        self.engine_state = estep.state
        self.e_steps += 1
        return estep

    def m(self, policy, estep):
        """The M-step: the new policy from ``estep``'s counts."""
        self.m_steps += 1
        return m_step(policy, estep.counts, self.floor)


@dataclass
class Step:
    """What a step returns.

    Attributes
    ----------
    accepted : list of (policy, EStep, e_steps, m_steps)
        The evaluated policies it accepts, in order (likelihoods non-decreasing),
        each with the E- and M-step counts when it was evaluated.
    next : JointPolicy or None
        The policy the next step starts from (None when the budget ended).
    state : dict or None
        The accelerator's state for the next step.
    """

    accepted: list = field(default_factory=list)
    next: object = None
    state: object = None


# -- the controller tables as one vector ----------------------------------------------------
def _tables(policy) -> list:
    """``(controller, name, table)`` of every distinct controller (ties counted once)."""
    return [(c, name, t) for c, _ in policy.distinct() for name, t in c.tables.items()]


def _vector(policy) -> np.ndarray:
    return np.concatenate([t.data.ravel() for _, _, t in _tables(policy)])


def project(policy, vector, fallback, floor: float = 0.0):
    """``policy`` with its tables replaced by ``vector`` projected onto the
    simplex: negative entries cut to 0, each distribution renormalised over
    the children; a distribution left with no mass takes ``fallback``'s (a
    policy of the same structure and ties).  ``floor`` is the M-step's
    (:func:`~decpomdp.em.mstep.normalize_counts`): every distribution is then
    mixed with the uniform one, so the floor's bound holds for extrapolated
    points too.

    Examples
    --------
    >>> import numpy as np, decpomdp as dp
    >>> p = dp.JointPolicy([dp.FSC.uniform(1, 2, 1)])
    >>> project(p, np.array([1.0, -1.0, 3.0, 1.0]), p).controllers[0].pi.tolist()  # nu, pi, lam
    [[0.0, 1.0]]
    """
    new_tables: dict = {}
    offset = 0
    for (c, name, t), (_, _, old) in zip(_tables(policy), _tables(fallback)):
        x = np.maximum(vector[offset:offset + t.data.size].reshape(t.shape), 0.0)
        offset += t.data.size
        axes = tuple(t.inds.index(i) for i in t.children)
        sums = x.sum(axis=axes, keepdims=True)
        x = np.where(sums > 0, x / np.where(sums > 0, sums, 1.0), old.data)
        if floor > 0:
            k = int(np.prod([t.shape[a] for a in axes]))
            x = (x + floor) / (1.0 + floor * k)
        new_tables.setdefault(id(c), (c, {}))[1][name] = x / x.sum(axis=axes, keepdims=True)
    return policy.replace({key: c.with_normalised_tables(tables) for key, (c, tables) in new_tables.items()})


# -- the accelerators ----------------------------------------------------------------------
def plain(em: Iteration, policy, budget: int, state=None) -> Step:
    """One EM step: the E-step of ``policy``, then (budget allowing) the M-step."""
    estep = em.e(policy)
    accepted = [(policy, estep, em.e_steps, em.m_steps)]
    return Step(accepted, em.m(policy, estep) if budget > 1 else None, state)


def squarem(em: Iteration, policy, budget: int, state=None) -> Step:
    """One SQUAREM cycle (see the module notes): three E-steps, up to three accepted points."""
    step_max = float((state or {}).get("step_max", 1.0))
    if budget < 3:
        return plain(em, policy, budget, state)
    p0 = policy
    e0 = em.e(p0)
    accepted = [(p0, e0, em.e_steps, em.m_steps)]
    p1 = em.m(p0, e0)
    try:
        e1 = em.e(p1)
    except TimeUp:  # the deadline: the plain step's result
        return Step(accepted, p1, {"step_max": step_max})
    accepted.append((p1, e1, em.e_steps, em.m_steps))
    p2 = em.m(p1, e1)
    t0, t1, t2 = _vector(p0), _vector(p1), _vector(p2)
    r, v = t1 - t0, t2 - 2 * t1 + t0
    rr, vv = float(r @ r), float(v @ v)
    if vv == 0.0 or rr == 0.0:  # a fixed point (or a linear path): nothing to extrapolate
        return Step(accepted, p2, {"step_max": step_max})
    alpha = max(-step_max, min(-1.0, -math.sqrt(rr / vv)))
    candidate = project(p0, t0 - 2 * alpha * r + alpha * alpha * v, p2, em.floor)
    try:
        ec = em.e(candidate)
    except TimeUp:
        return Step(accepted, p2, {"step_max": step_max})
    if math.isfinite(ec.likelihood) and ec.likelihood >= e1.likelihood:
        accepted.append((candidate, ec, em.e_steps, em.m_steps))
        if alpha == -step_max:
            step_max *= STEP_FACTOR
        return Step(accepted, em.m(candidate, ec) if budget > 3 else None, {"step_max": step_max})
    # Rejected: the plain EM point, and a smaller maximal step.
    return Step(accepted, p2, {"step_max": max(1.0, step_max / STEP_FACTOR)})


#: Accelerators by name (``"none"``: plain EM).
ACCELERATORS = {"none": plain, "squarem": squarem}
