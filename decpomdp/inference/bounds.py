"""Upper bounds on the value any joint policy can reach: how far a solve's value may be from the optimum.

Each bound is the value of a relaxation in which the agents know more than
they do, so no decentralised policy, controller or not, can pass it:

* ``mdp``: every agent sees the state (the joint MDP's optimal value at
  ``b0``), ``b0 . V*``;
* ``qmdp``: the agents act on ``b0`` knowing they will see the state from the
  next step on, ``max_a b0 . Q*(., a)``; at most the MDP bound;
* ``fib``: the fast informed bound (Hauskrecht 2000) of the centralised POMDP,
  in which the agents pool their observations; at most the QMDP bound.

All three run on the model's flat joint tables, so they exist where those fit
the memory limit; the fast informed bound also needs its
``|S|^2 |A|^2 |O|`` products per iteration to stay below
:data:`~decpomdp.inference.bounds.FIB_WORK`.
Each value is certified: the iteration's residual bounds the distance to the
fixed point, and that slack is added, so a bound is never below the relaxed
problem's exact value.

A caller that must not wait long (a solve, which reports the bounds beside its
value) passes ``max_work``: an iteration stops after that many products, and
its value is still a certified bound (the slack of its last change is added),
only looser; ``Bounds.notes`` says by how much at most.  Where the flat
tables and one sweep take more, the bound is missing.  The iterations call
:func:`decpomdp.runs.poll` between sweeps, so under
:func:`decpomdp.runs.watching` a deadline cuts them (the bounds it cuts are
missing, :data:`~decpomdp.inference.bounds.TIME_UP`) and a stop request
interrupts them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..files import ResourceError, check_memory
from ..models import joint_tables
from ..runs import TimeUp, poll
from .scale import discount_of

#: The fast informed bound is computed where one iteration takes at most this many products.
FIB_WORK = 2 * 10 ** 8

#: Value iteration stops when no value moves by more than this, relative to the reward span.
TOL = 1e-10

#: Iterations at most (the tolerance is met far sooner at the discounts of the field).
MAX_ITER = 100_000

#: The reason of a bound a deadline cut (:func:`decpomdp.runs.watching`).
TIME_UP = "the time limit passed"


class BoundsWarning(UserWarning):
    """Bounds that could not be computed for a reason no estimate foresaw (a solve goes on without them)."""


def mdp_action_values(R: np.ndarray, Tt: np.ndarray, gamma: float, tol: float = TOL, max_sweeps=None) -> tuple:
    """The joint MDP's optimal action values by value iteration from 0: ``(Q, residual)``.

    Parameters
    ----------
    R : numpy.ndarray, shape (S, A)
    Tt : numpy.ndarray, shape (A, S, S)
        ``Tt[a, s, s'] = P(s' | s, a)``.
    gamma : float
    tol : float
        Stop when no value moves by more than ``tol`` times the reward span.
    max_sweeps : int, optional
        Stop after this many sweeps (the residual returned then certifies the
        values all the same, more loosely).

    Returns
    -------
    (numpy.ndarray, float)
        ``Q[s, a]`` after the last sweep and the last sweep's largest change of ``V``;
        ``max_a Q(s, a) + gamma / (1 - gamma) * residual`` bounds ``V*(s)`` from above.

    Examples
    --------
    >>> import numpy as np
    >>> R = np.array([[1.0, 0.0]]); Tt = np.ones((2, 1, 1))  # one state, two actions
    >>> Q, residual = mdp_action_values(R, Tt, 0.5)
    >>> np.round(Q, 6).tolist()
    [[2.0, 1.0]]
    """
    V = np.zeros(R.shape[0])
    span = float(R.max() - R.min()) or 1.0
    residual = float("inf")
    for _ in range(MAX_ITER if max_sweeps is None else min(MAX_ITER, max_sweeps)):
        poll()  # a deadline or a stop request cuts a long iteration between sweeps
        Qv = R + gamma * (Tt @ V).T
        new = Qv.max(axis=1)
        residual = float(np.abs(new - V).max())
        V = new
        if residual <= tol * span:
            break
    return R + gamma * (Tt @ V).T, residual


@dataclass(frozen=True)
class Bounds:
    """Upper bounds on ``V(b0)`` (original reward units, at ``discount``).

    Attributes
    ----------
    values : dict
        ``{"mdp": ..., "qmdp": ..., "fib": ...}``: the bounds computed.
    missing : dict
        For each bound not computed, why (too large for the memory limit, too
        much work, the time limit passed).
    discount : float
    notes : dict
        For each bound whose iteration stopped at the work limit before it
        converged (``max_work``): its sweeps and how far at most it lies above
        the converged bound (still an upper bound, only looser).

    Examples
    --------
    >>> import decpomdp as dp
    >>> b = upper_bounds(dp.models.dectiger())
    >>> sorted(b.values), b.best == b.values["fib"], b.values["fib"] <= b.values["qmdp"] <= b.values["mdp"]
    (['fib', 'mdp', 'qmdp'], True, True)
    """

    values: dict
    missing: dict = field(default_factory=dict)
    discount: float = 0.0
    notes: dict = field(default_factory=dict)

    @property
    def best(self) -> float | None:
        """The tightest bound computed (None if none)."""
        return min(self.values.values()) if self.values else None

    def gap(self, value: float) -> float | None:
        """How far ``value`` may be from the optimum: the tightest bound minus it."""
        return None if self.best is None else self.best - value

    def to_dict(self) -> dict:
        return {"values": dict(self.values), "missing": dict(self.missing), "discount": self.discount,
                "notes": dict(self.notes)}


def _fib(Q0: np.ndarray, R, T, O, gamma: float, tol: float, max_sweeps=None) -> tuple:
    """The fast informed bound's action values from the upper bound ``Q0``: ``(Q, residual)``,
    after ``max_sweeps`` sweeps at most."""
    S, A = R.shape
    # P[s, a, o, s'] = T(s' | s, a) O(o | a, s'): the weight of reaching s' and seeing o.
    P = np.einsum("sax,axo->saox", T, O)
    span = float(R.max() - R.min()) or 1.0
    Q, residual = Q0, float("inf")
    for _ in range(MAX_ITER if max_sweeps is None else min(MAX_ITER, max_sweeps)):
        poll()
        # For each (s, a, o): the best next action against the informed continuation.
        inner = np.einsum("saox,xb->saob", P, Q).max(axis=3)  # (S, A, O)
        new = R + gamma * inner.sum(axis=2)
        residual = float(np.abs(new - Q).max())
        Q = new
        if residual <= tol * span:
            break
    return Q, residual


def _stopped(cap, per_sweep: int, slack: float) -> str:
    """The note of an iteration that stopped before it converged: at the work limit (``cap``
    sweeps) or, without one, at :data:`MAX_ITER`.  Its value ``v`` has the fixed point ``v*``
    within ``slack`` of ``v - slack``, so ``v`` is at most ``2 slack`` above ``v*``."""
    limit = "the work limit" if cap is not None and cap <= MAX_ITER else "the sweep limit (MAX_ITER)"
    sweeps = MAX_ITER if cap is None else min(cap, MAX_ITER)
    return (f"stopped at {limit} after {sweeps:,} sweeps of {per_sweep:,} products; at most {2 * slack:.3g} "
            "above the converged bound")


def upper_bounds(model, discount=None, which=("mdp", "qmdp", "fib"), memory_limit=None, tol: float = TOL,
                 max_work=None) -> Bounds:
    """Upper bounds on the value of any joint policy of ``model`` (see the module notes).

    Parameters
    ----------
    model : DecPOMDP
    discount : float, optional
        Overrides the model's discount.
    which : sequence of str
        Among ``"mdp"``, ``"qmdp"``, ``"fib"``.
    memory_limit : optional
        As :func:`decpomdp.files.check_memory`.
    tol : float
        The iterations' tolerance, relative to the reward span (the slack it leaves is added).
    max_work : int, optional
        Products each of the two iterations may take: the MDP's value
        iteration, on which all three bounds stand (building the flat tables
        counts a product per entry), and the fast informed bound's.  An
        iteration that reaches it stops there, its value still a certified
        bound (``Bounds.notes`` says how much looser at most); where not
        even one sweep fits, the bound is missing.  None: no limit.

    Returns
    -------
    Bounds
        The bounds computed and, for the others, why not: tables that do not
        fit the memory limit, too much work, or a deadline that passed
        (:data:`~decpomdp.inference.bounds.TIME_UP`, under :func:`decpomdp.runs.watching`).

    Examples
    --------
    >>> import decpomdp as dp
    >>> b = upper_bounds(dp.models.get("recycling"))
    >>> b.values["mdp"] >= b.values["qmdp"] >= b.values["fib"] > 31.929  # the best known FSC value
    True
    >>> tight, capped = upper_bounds(dp.models.dectiger()), upper_bounds(dp.models.dectiger(), max_work=10**5)
    >>> capped.notes["fib"]  # 77 of the fast informed bound's 203 sweeps
    'stopped at the work limit after 77 sweeps of 1,296 products; at most 0.119 above the converged bound'
    >>> 0 < capped.values["fib"] - tight.values["fib"] < 0.119, capped.values["mdp"] == tight.values["mdp"]
    (True, True)
    """
    unknown = [w for w in which if w not in ("mdp", "qmdp", "fib")]
    if unknown:
        raise ValueError(f"upper_bounds: unknown bound(s) {unknown}; valid: 'mdp', 'qmdp', 'fib'")
    gamma = discount_of(model, discount)
    S = int(model.n_states)
    JA = int(np.prod([a.action.size for a in model.agents]))
    JO = int(np.prod([a.observation.size for a in model.agents]))
    missing: dict = {}
    notes: dict = {}
    try:
        check_memory(8 * (2 * S * JA * S + JA * S * JO + 2 * S * JA), f"the flat joint tables of {model.name} "
                     f"({S:,} states, {JA:,} joint actions, {JO:,} joint observations)",
                     "the bounds need the flat joint model", memory_limit)
    except ResourceError as exc:
        return Bounds({}, {w: str(exc) for w in which}, gamma)
    entries = S * JA * S + JA * S * JO  # building T and O: a product per entry at least
    sweep = S * JA * S  # one sweep of the MDP's value iteration
    if max_work is not None and entries + sweep > max_work:
        # Refused before the tables are built: building them would already take too long.
        reason = (f"the flat tables ({entries:,} entries) and one sweep ({sweep:,} products) take more than the "
                  f"{max_work:,} products allowed")
        return Bounds({}, {w: reason for w in which}, gamma)
    b0, T, O, R = joint_tables(model)
    Tt = np.ascontiguousarray(T.transpose(1, 0, 2))
    span = float(R.max() - R.min()) or 1.0
    cap = None if max_work is None else (max_work - entries) // sweep
    try:
        Q, residual = mdp_action_values(R, Tt, gamma, tol, cap)
    except TimeUp:  # every bound stands on the MDP's values
        return Bounds({}, {w: TIME_UP for w in which}, gamma)
    slack = gamma / (1.0 - gamma) * residual
    if residual > tol * span:  # stopped at the cap: the MDP and QMDP bounds are looser (by their slack)
        notes.update({w: _stopped(cap, sweep, slack) for w in which if w != "fib"})
    values: dict = {}
    if "mdp" in which:
        values["mdp"] = float(b0 @ Q.max(axis=1)) + slack
    if "qmdp" in which:
        values["qmdp"] = float((b0 @ Q).max()) + slack
    if "fib" in which:
        work = S * JA * JO * S * JA
        if work > FIB_WORK:
            missing["fib"] = (f"{work:,} products per iteration (|S|^2 |A|^2 |O| of {model.name}) exceed "
                              f"{FIB_WORK:,}")
        elif max_work is not None and work > max_work:
            missing["fib"] = f"one sweep takes {work:,} products, more than the {max_work:,} allowed"
        else:
            cap = None if max_work is None else max_work // work
            try:
                check_memory(8 * S * JA * JO * (S + JA), f"the fast informed bound's tables of {model.name}",
                             "use the MDP or QMDP bound", memory_limit)
                Qf, res = _fib(Q + slack, R, T, O, gamma, tol, cap)
            except ResourceError as exc:  # the MDP and QMDP bounds stand
                missing["fib"] = str(exc)
            except TimeUp:
                missing["fib"] = TIME_UP
            else:
                fib_slack = gamma / (1.0 - gamma) * res
                fib = float((b0 @ Qf).max()) + fib_slack
                # Never above the QMDP bound (it is not, exactly; the slacks may differ by round-off).
                values["fib"] = min(fib, float((b0 @ Q).max()) + slack)
                if res > tol * span:
                    notes["fib"] = _stopped(cap, work, fib_slack)
    return Bounds(values, missing, gamma, notes)
