"""One EM run: iterate E and M steps from a starting policy, keeping an anytime history.

A run is *anytime*: between two iterations its whole state is a
:class:`~decpomdp.em.RunState` (the policy entering the next
iteration, the history so far, the best policy seen and the engine's
state), committed with a single assignment, so a run cut anywhere (Ctrl-C,
SIGTERM turned into ``KeyboardInterrupt``) returns its best policy, and a
saved state continues to exactly the trajectory an uninterrupted run
follows (EM is deterministic given the policy and the engine's state).
"""

from __future__ import annotations

from ..controllers import JointPolicy
from ..inference import reward_scale
from ..inference.plan import EngineChoice
from ..runs import Clock, Record, RunResult, StopReason, TimeUp
from .accelerate import ACCELERATORS, Iteration
from .mstep import m_step
from .options import EMOptions
from .state import RunState


def em_iteration(model, policy: JointPolicy, discount=None, floor: float = 0.0, method: str = "auto",
                 state=None, clusters=None):
    """One EM iteration: E-step messages and counts, then the M-step.

    Returns ``(new_policy, estep_of_old_policy)``; the latter carries the old
    policy's ``likelihood``, ``value`` and the engine's new ``state``.
    ``method`` and ``clusters`` choose the engine (:func:`decpomdp.inference.plan`).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> new, e = em_iteration(m, pol)
    >>> abs(e.value - dp.evaluate(m, pol)) < 1e-9
    True
    """
    estep = EngineChoice(method, clusters).plan(model, policy).engine.e_step(policy, reward_scale(model, discount),
                                                                          state)
    return m_step(policy, estep.counts, floor), estep


def _stop_reason(history, tol, last: bool):
    """Why a run ends after its newest record: the tolerance, the iteration cap or None."""
    if len(history) >= 2:
        previous, current = history[-2].likelihood, history[-1].likelihood
        if abs(current - previous) <= tol * abs(previous):
            return StopReason.TOLERANCE
    return StopReason.MAX_ITER if last else None


def run_em(model, policy: JointPolicy | None, settings=None, *, callback=None, state: RunState | None = None,
           on_state=None, clock: Clock | None = None, start_time: float | None = None, seed=None,
           restart: int | None = None, deadline: float | None = None, **fields) -> RunResult:
    """EM from ``policy`` until the relative likelihood change is below ``tol``.

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
        The starting policy (ignored when ``state`` is given).
    settings : EMOptions or Settings, optional
        Of them a run uses :class:`~decpomdp.em.EMOptions`' fields:
        ``max_iter`` (at most ``max_iter + 1`` E-steps, so plain EM's history
        has at most ``max_iter + 1`` records), ``tol`` (negative: never stop
        on it), ``floor``, ``method``, ``clusters``, ``accelerate`` and
        ``discount``; default :class:`~decpomdp.em.EMOptions`.
    **fields
        Options given by name instead (``max_iter=100``), over ``settings``.
    callback : callable, optional
        ``callback(record, policy)`` after every record; returning ``True``
        stops the run.
    state : RunState, optional
        Continue a run from where it stood (e.g. ``result.state`` of an
        interrupted run, or a checkpoint).  The continued run follows exactly
        the trajectory the uninterrupted run would have; its clock continues
        from the last record's ``seconds`` unless ``start_time`` is given.
    on_state : callable, optional
        ``on_state(state)`` with the new :class:`RunState` after every step
        (one iteration of plain EM, one cycle of an accelerator), before the
        step's callbacks; used for checkpoints.
    clock : Clock, optional
        The solve's clock: ``Record.seconds`` counts from its start, and past
        its deadline the run stops at the next commit, or, after its first
        step, within the step in progress (a long E-step is cut, through
        :func:`decpomdp.runs.poll`, and the run ends at its last commit):
        ``stopped == "time_limit"``, the result complete, not interrupted.  Without
        it, ``start_time`` and ``deadline`` (``time.perf_counter()`` values)
        make one; a continued run's clock goes on from its last record.
    seed, restart : optional
        Stored in the result (the start's seed, the restart index within a solve).

    Returns
    -------
    decpomdp.runs.RunResult
        Ctrl-C (KeyboardInterrupt) ends the run and returns the best policy so
        far with ``stopped == "interrupted"`` and ``interrupted == True``; a
        second interrupt during the final evaluation propagates.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); start = dp.random_policy(m, 2, seed=0)
    >>> r = run_em(m, start, max_iter=20)  # SQUAREM: converged to the tolerance within 20 iterations
    >>> r.value > dp.evaluate(m, start), str(r.stopped), r.e_steps < 21
    (True, 'tolerance', True)

    Plain EM, stopped after 8 iterations and continued: the same policy as one run.

    >>> plain = run_em(m, start, max_iter=20, accelerate="none")
    >>> cut = run_em(m, start, max_iter=20, accelerate="none", callback=lambda rec, pol: rec.iteration == 7)
    >>> more = run_em(m, None, max_iter=20, accelerate="none", state=cut.state)
    >>> len(plain.history), len(more.history), more.value == plain.value
    (21, 21, True)
    """
    options = EMOptions.of(settings, **fields)
    max_iter, tol, discount = options.max_iter, options.tol, options.discount
    accelerate = ACCELERATORS[options.accelerate]
    if state is not None:
        policy = state.policy if state.policy is not None else state.best_policy
    if policy is None:
        raise ValueError("run_em needs a starting policy or a state to continue")
    engine = options.engines.plan(model, policy).engine
    scale = reward_scale(model, discount)
    if state is not None:
        history = list(state.records)
        committed = RunState(state.iteration, state.policy, history, state.best_policy, state.best_index,
                             state.stopped, engine.restore(state.engine_state), state.accel_state, state.e_steps,
                             state.m_steps, 0)
        policy = state.policy
        if clock is None and start_time is None:
            clock = Clock.started(elapsed=history[-1].seconds if history else 0.0)
    else:
        history, committed = [], None
    if clock is None:
        clock = Clock.started() if start_time is None else Clock(start_time)
    if deadline is not None:
        clock = Clock(clock.start, deadline)
    best_policy = committed.best_policy if committed else policy
    best = committed.best if committed and history else None
    best_index = committed.best_index if committed else -1
    stopped = committed.stopped if committed and committed.stopped else StopReason.MAX_ITER
    engine_state = committed.engine_state if committed else None
    em = Iteration(engine, scale, options.floor, engine.start() if engine_state is None else engine_state,
                   committed.e_steps if committed else 0, committed.m_steps if committed else 0, clock)
    accel_state = committed.accel_state if committed else None
    interrupted = False
    try:
        while committed is None or committed.stopped is None:
            budget = max_iter + 1 - em.e_steps
            # Past the deadline an E-step in progress is cut (a long E-step): the run ends at its
            # last commit, or the step at its last E-step.  The run's first E-step always runs, so
            # that it has a policy to return.
            em.unwatched = 1 if committed is None else 0
            try:
                step = accelerate(em, policy, budget, accel_state)
            except TimeUp:
                stopped = StopReason.TIME_LIMIT
                break
            reason, new = None, []
            for evaluated, estep, e_steps, m_steps in step.accepted:
                record = Record(len(history), estep.likelihood, estep.value, clock.seconds(), e_steps, m_steps)
                history.append(record)
                new.append((record, evaluated))
                if best is None or estep.likelihood >= best.likelihood:
                    best_policy, best, best_index = evaluated, record, record.iteration
                reason = _stop_reason(history, tol, False)
                if reason is not None:
                    break
            if reason is None and (step.next is None or em.e_steps > max_iter):
                reason = StopReason.MAX_ITER
            if reason is None and clock.late():
                reason = StopReason.TIME_LIMIT
            # One assignment commits the step: an interrupt before it leaves
            # the previous state, one after it this state, never a mix.
            committed = RunState(len(history), step.next, history, best_policy, best_index, reason,
                                 em.engine_state, step.state, em.e_steps, em.m_steps, len(new))
            accel_state = step.state
            if on_state is not None:
                on_state(committed)
            if callback is not None and any(callback(record, evaluated) for record, evaluated in new):
                stopped = StopReason.CALLBACK
                break
            if reason is not None:
                stopped = reason
                break
            policy = step.next
    except KeyboardInterrupt:
        interrupted, stopped = True, StopReason.INTERRUPTED
        if committed is None:
            raise
        # Records appended but not committed are dropped: they were never reported.
        del history[committed.iteration:]
        if committed.stopped is not None:
            stopped = committed.stopped
    best_policy = committed.best_policy
    best = committed.best
    # The reported value is what `decpomdp evaluate` gives: the automatic engine (with the clusters).
    reported = options.engines.reported()
    try:
        value = reported.value(model, best_policy, discount)
    except KeyboardInterrupt:
        if interrupted:
            raise
        # The first interrupt came during the final evaluation: the run is
        # complete, so finish the evaluation and let the caller see the flag.
        interrupted = True
        value = reported.value(model, best_policy, discount)
    return RunResult(policy=best_policy, value=value, likelihood=best.likelihood, history=history,
                     converged=stopped == StopReason.TOLERANCE, stopped=stopped, seed=seed, interrupted=interrupted,
                     state=committed, restart=restart)


def result_from_state(model, state: RunState, discount=None, seed=None, restart=None, clusters=None,
                      planner: str | None = None) -> RunResult:
    """The :class:`~decpomdp.runs.RunResult` a run cut at ``state`` returns (evaluates its best policy).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> r = run_em(m, dp.random_policy(m, 2, seed=0), max_iter=5)
    >>> result_from_state(m, r.state).value == r.value
    True
    """
    history = list(state.records)
    stopped = state.stopped or StopReason.INTERRUPTED
    value = EngineChoice(clusters=clusters).value(model, state.best_policy, discount)
    return RunResult(policy=state.best_policy, value=value, likelihood=state.best.likelihood, history=history,
                     converged=stopped == StopReason.TOLERANCE, stopped=stopped, seed=seed,
                     interrupted=state.stopped is None, state=state, restart=restart, planner=planner)
