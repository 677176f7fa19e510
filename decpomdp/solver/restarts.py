"""Restarts: reproducible seeds and the one function that runs restart ``k`` with its planner.

Restart ``k`` of a solve draws everything random from the ``k``-th child of
``numpy.random.SeedSequence(seed)`` (or continues a saved state), and the
planners are deterministic given their draws, so a restart's result depends
only on the settings and ``k``, whether it runs here, in a worker process
or on a Dask cluster (:mod:`decpomdp.solver.parallel`).
"""

from __future__ import annotations

import numpy as np

from ..controllers import JointPolicy, random_policy
from ..planners import Context, PlannerError, run_planner
from ..runs import Clock, RunResult, StopReason
from .schedules import schedule_for


def restart_seeds(seed, restarts: int) -> list:
    """Independent, reproducible seeds for each restart (numpy SeedSequence spawn).

    Child ``k`` depends only on ``seed`` and ``k`` (not on ``restarts``), so
    restart ``k`` starts from the same policy however the restarts are split
    among workers.

    Examples
    --------
    >>> restart_seeds(0, 3)[2].spawn_key == restart_seeds(0, 8)[2].spawn_key
    True
    """
    return np.random.SeedSequence(seed).spawn(restarts)


def restart_seed(seed, k: int) -> np.random.SeedSequence:
    """Restart ``k``'s child of ``SeedSequence(seed)`` (``restart_seeds(seed, n)[k]`` for any ``n > k``).

    Examples
    --------
    >>> restart_seed(0, 2).spawn_key == restart_seeds(0, 3)[2].spawn_key
    True
    """
    return np.random.SeedSequence(seed, spawn_key=(k,))


def start_policy(model, nodes, seed, k: int, restarts: int | None = None) -> JointPolicy:
    """EM's restart ``k``'s random Moore starting policy (drawn from restart ``k``'s seed).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> a, b = start_policy(m, 2, 0, 1), start_policy(m, 2, 0, 1, 4)
    >>> bool((a.controllers[0].pi == b.controllers[0].pi).all())
    True
    """
    return random_policy(model, nodes, seed=np.random.default_rng(restart_seed(seed, k)))


def run_restart(model, k: int, state, settings, clock: Clock | None = None, callback=None, on_state=None,
                schedule=None) -> RunResult:
    """Restart ``k`` of a solve with ``settings``: the planner the schedule names for it, run
    from its start or on from ``state``.

    Parameters
    ----------
    model : DecPOMDP
    k : int
    state : object or None
        What restart ``k`` saved when it was cut (EM's state), or None.
    settings : Settings
    clock : Clock, optional
        The solve's clock and deadline (default: started now, no limit).
    callback : callable, optional
        ``callback(record, policy)`` for every record; True stops the run.
    on_state : callable, optional
        ``on_state(state)`` after every resumable step (checkpoints).
    schedule : optional
        The schedule (default: the one ``settings.algorithm`` names).

    Raises
    ------
    PlannerError
        The planner failed; the message names it and the restart.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); s = dp.Settings(nodes=2, restarts=2, max_iter=5)
    >>> r = run_restart(m, 1, None, s)  # the pipeline's restart 1: a periodic start
    >>> r.seed, r.planner, r.history[0].phase
    ((0, 1), 'periodic', 'mbdp')
    """
    schedule = schedule_for(settings.algorithm) if schedule is None else schedule
    name, planner = schedule.planner_for(model, settings, k)
    context = Context(model, settings, k, restart_seed(settings.seed, k), Clock.started() if clock is None else clock,
                      name, state, callback, on_state, solve_other=run_round)
    return run_planner(planner, context)


def run_round(model, settings, time_limit: float | None = None) -> RunResult:
    """The best run of restarts 0 to ``settings.restarts - 1`` of ``settings.algorithm`` on
    ``model``, one after another until ``time_limit`` seconds have passed (the first always
    runs): a short solve of another model inside a restart (a
    :class:`~decpomdp.planners.Context`'s ``solve_other``), without a solve's bounds, estimate,
    checkpoints or workers.  ``model`` is taken at ``settings.discount`` (its own where None).

    Raises
    ------
    PlannerError
        Every restart failed (the first failure).
    KeyboardInterrupt
        A restart was interrupted.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); s = dp.Settings(nodes=2, restarts=2, max_iter=5, seed=0, discount=0.9)
    >>> r = run_round(m, s)
    >>> r.restart in (0, 1), r.value == max(run_restart(m.with_discount(0.9), k, None, s).value for k in (0, 1))
    (True, True)
    """
    settings = settings.resolved(model)  # a seed drawn where None, the discount made explicit
    if model.discount != settings.discount:
        model = model.with_discount(settings.discount)
    clock = Clock.started(time_limit)
    schedule = schedule_for(settings.algorithm)
    best, failure = None, None
    for k in range(settings.restarts):
        if k > 0 and clock.late():
            break
        try:
            run = run_restart(model, k, None, settings, clock, schedule=schedule)
        except PlannerError as exc:
            failure = failure or exc
            continue
        if run.stopped == StopReason.INTERRUPTED or run.interrupted:
            raise KeyboardInterrupt(f"interrupted while solving {model.name}")
        if best is None or run.value > best.value:
            best = run
    if best is None:
        raise failure
    return best
