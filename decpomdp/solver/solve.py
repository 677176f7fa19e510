"""A solve: restarts by the planners the algorithm names, checkpoints, workers; the best run wins.

The problem is the model; the solver is :class:`~decpomdp.solver.Settings`
(what determines the result) and :class:`~decpomdp.solver.Execution` (how it
is run); the result is a :class:`~decpomdp.solver.SolveResult`.  Every
restart runs through :func:`~decpomdp.solver.restarts.run_restart`, here in
turn or as tasks of :mod:`decpomdp.solver.parallel`, whichever planner it is.
"""

from __future__ import annotations

import math
import time

import warnings

from ..controllers import random_policy
from ..em import result_from_state
from ..files import ResourceError, check_memory
from ..models import check_model
from ..inference import simulate
from ..inference.bounds import TIME_UP, Bounds, BoundsWarning, upper_bounds
from ..inference.plan import CostWarning
from ..inference.clusters import default_clusters
from ..inference.simulation import check_simulation_memory
from ..planners import PlannerError
from ..runs import Clock, StopReason, TimeUp, watching
from .checkpoint import Checkpoint, CheckpointWarning, Checkpointer, load_checkpoint
from .parallel import run_restarts
from .restarts import run_restart
from .results import SolveResult
from .schedules import schedule_for
from .settings import Execution, Settings, SettingsError

#: Bytes a restart holds at least, besides its policy's tables: its result, a record, its seed.
RESTART_BYTES = 4096

#: Without a time limit, an E-step estimated to take longer than this many seconds is warned of.
LONG_E_STEP = 600.0

#: A solve whose first E-step (which always runs, so that there is a result) is estimated to pass
#: the time limit by more than this many seconds is refused; by less, it is warned of.
OVERRUN = 60.0

#: Products each iteration of a solve's upper bounds may take, a fraction of a second (``max_work`` of
#: :func:`~decpomdp.inference.upper_bounds`: an iteration stopped there still gives a certified
#: bound, only looser).  A limit on work, not on seconds: a solve's bounds do not depend on the machine.
BOUNDS_WORK = 2 * 10 ** 8
#: A solve computes its bounds only where one sweep of value iteration (``|S|^2 |A|`` products, as
#: many entries of the flat joint transition table) is at most this: at least ten sweeps then fit
#: :data:`BOUNDS_WORK` and the tables stay small; beyond, ``upper_bounds`` computes them on request.
BOUNDS_SWEEP = 10 ** 8
#: A time-limited solve whose values are approximate keeps back, for its Monte Carlo estimate,
#: twice the time a few trial episodes say it takes, and at most this fraction of the limit.
ESTIMATE_SHARE = 0.2


def estimate_reserve(model, settings, seconds_left: float) -> float:
    """Seconds a time-limited solve keeps back from its restarts for the Monte Carlo estimate of its
    best policy: 0 where no episodes are asked or the reported values are exact whatever the
    controllers (the model does not split into clusters); else twice the time of
    ``Settings.episodes`` episodes, timed on a few of a random policy's, at most
    :data:`ESTIMATE_SHARE` of ``seconds_left``.

    Examples
    --------
    >>> import decpomdp as dp
    >>> estimate_reserve(dp.models.dectiger(), dp.Settings().resolved(dp.models.dectiger()), 60.0)
    0.0
    """
    if settings.episodes <= 0 or seconds_left <= 0:
        return 0.0
    start = random_policy(model, settings.nodes, seed=0)
    if len(default_clusters(model, start)) < 2:
        return 0.0  # one cluster: the automatic engine is exact for every policy
    # Where the model splits into clusters, a restart's larger controllers (a periodic start, growth)
    # may take the reported values to the factored engine even where the start's are exact.
    trial = min(settings.episodes, 20)
    simulate(model, start, episodes=1, seed=0)  # the first episode builds the sampler's tables: not timed
    began = time.perf_counter()
    simulate(model, start, episodes=trial, seed=0)
    per_episode = (time.perf_counter() - began) / trial
    return min(2.0 * per_episode * settings.episodes, ESTIMATE_SHARE * seconds_left)

#: The bounds a solve computes.
BOUND_NAMES = ("mdp", "qmdp", "fib")


def _format_seconds(seconds: float) -> str:
    """``seconds`` for people: ``'40 s'``, ``'20 min'``, ``'2.1 h'``.

    Examples
    --------
    >>> _format_seconds(40), _format_seconds(1200), _format_seconds(7560)
    ('40 s', '20 min', '2.1 h')
    """
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.2g} h"


def check_solve(model, settings: Settings, seconds_left: float | None = None) -> None:
    """What a solve can be refused for before any work: the restarts' bookkeeping and the final
    estimate's episodes against the memory limit, and one E-step of the start's plan against the
    time left (``seconds_left``).  The first E-step always runs (a solve always has a result), so
    one estimated to pass the limit by more than :data:`OVERRUN` seconds is refused, by less
    warned of (a :class:`~decpomdp.inference.plan.CostWarning`); without a time limit, one
    estimated to take more than :data:`LONG_E_STEP` seconds is warned of.  The estimates are
    lower bounds (:meth:`~decpomdp.inference.Plan.e_step_seconds`).

    Raises
    ------
    ResourceError
        Too many restarts, or too many episodes where the values are approximate.
    SettingsError
        One E-step would pass the time limit by more than :data:`OVERRUN` seconds.

    Examples
    --------
    >>> import decpomdp as dp
    >>> check_solve(dp.models.dectiger(), Settings(restarts=10**12))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    decpomdp.files.ResourceError: 1,000,000,000,000 restarts (their results, ...) would need about ...; use fewer restarts, or a time limit without a number of restarts
    """
    start = random_policy(model, settings.nodes, seed=0)  # any policy of the start's structure
    tables = sum(t.data.size for c in start.controllers for t in c.tables.values())
    check_memory(settings.restarts * (8 * tables + RESTART_BYTES),
                 f"{settings.restarts:,} restarts (their results, each with a policy of {tables:,} entries)",
                 "use fewer restarts, or a time limit without a number of restarts")
    how = settings.engines.plan(model, start)
    if settings.episodes > 0 and not settings.engines.reported().plan(model, start).exact:
        check_simulation_memory(model, start, settings.episodes)
    seconds = how.e_step_seconds(model.discount if settings.discount is None else settings.discount)
    if seconds is None:
        return
    what = (f"one E-step of the {how.name} engine on {model.name} ({how.interface:,} interface entries) would take "
            f"at least about {_format_seconds(seconds)}")
    if seconds_left is not None and seconds > seconds_left + OVERRUN:
        raise SettingsError(f"{what}, more than the {_format_seconds(seconds_left)} of the time limit: nothing would "
                            "be evaluated in time; use fewer controller nodes, the plan's own engine (method "
                            "'auto') or a longer time limit")
    if seconds_left is not None and seconds > seconds_left:
        warnings.warn(f"{what}, more than the {_format_seconds(seconds_left)} of the time limit: the first E-step "
                      "runs all the same (a solve always has a result), so the solve ends late", CostWarning,
                      stacklevel=3)
    elif seconds_left is None and seconds > LONG_E_STEP:
        warnings.warn(f"{what}; a time limit stops the solve in time (with the best policy so far)", CostWarning,
                      stacklevel=3)


def solve(model, settings: Settings | None = None, *, callback=None, on_restart=None, workers: int = 1,
          scheduler=None, checkpoint=None, checkpoint_every: int = Execution.checkpoint_every, resume=None,
          time_limit: float | None = None, **fields) -> SolveResult:
    """Plan finite-state controllers with restarts of the algorithm's planners; keep the best.

    Parameters
    ----------
    model : DecPOMDP
    settings : Settings, optional
        What determines the result; default :class:`Settings` (3 nodes, 10
        restarts, seed 0, ...).
    **fields
        Any :class:`Settings` field by name (``nodes=2, restarts=5, seed=1,
        algorithm="em", max_iter=..., tol=..., floor=..., method=...,
        discount=...``), over ``settings``.  Each is checked there;
        ``algorithm`` may name any planner (:func:`decpomdp.register_planner`).
    callback : callable, optional
        ``callback(restart_index, record, policy)``; returning True stops that
        run.  With ``workers > 1`` or a ``scheduler`` it is called in this
        process for every record, in order per restart but a little late
        (records come in batches), with ``policy=None``, and its return
        value is ignored.
    on_restart : callable, optional
        ``on_restart(restart_index, run_result)`` when a restart finishes.
    time_limit : float, optional
        Seconds for the whole solve (see :class:`Execution`): at the limit the
        best policy so far is returned (anytime), the runs that had not
        finished marked ``stopped == "time_limit"``.  Without ``settings`` or
        ``restarts``, restarts go on until the limit
        (:data:`~decpomdp.solver.settings.TIME_LIMIT_RESTARTS` at most).
    workers, scheduler, checkpoint, checkpoint_every
        How it is run (see :class:`Execution`): local processes (spawned, so
        a script needs the ``if __name__ == "__main__":`` guard), a Dask
        cluster (address or client; ``decpomdp[distributed]``), a checkpoint
        file or :class:`~decpomdp.solver.Checkpointer` saved every
        ``checkpoint_every`` iterations, after each restart and when
        interrupted.  The result is the same however it is run.
    resume : path or Checkpoint, optional
        Continue a checkpointed solve: finished restarts are kept, the
        restart in progress continues from its saved state, and the result
        is exactly that of the uninterrupted solve.  The settings must equal
        the checkpoint's (see :func:`resume`).

    Returns
    -------
    SolveResult
        Where the reported values are approximations (the factored engine:
        ``result.exact`` is False), ``result.estimate`` is the Monte Carlo
        estimate of the best policy's value (``Settings.episodes``).  Ctrl-C
        (or SIGTERM turned into KeyboardInterrupt) returns the best so far
        with ``interrupted == True``; it is re-raised only if no policy had
        been evaluated yet.

    Raises
    ------
    PlannerError
        After the other restarts ran, where a planner failed at some restart
        (it raised, returned nothing or returned what is not a policy of the
        model): the message names planner and restart, ``error.result`` is
        the solve's result without those restarts (None if none has one),
        and the checkpoint keeps the finished restarts.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), nodes=2, restarts=2, seed=0, max_iter=30)
    >>> len(r.runs), [run.restart for run in r.runs]
    (2, [0, 1])
    """
    if settings is None:
        settings = Settings.build(time_limit if resume is None else None, **fields)
    else:
        settings = settings.replace(**fields)
    check_model(model, "solve")
    execution = Execution(workers, scheduler, checkpoint, checkpoint_every, time_limit)
    if settings.discount is not None:
        model = model.with_discount(settings.discount)
    settings = settings.resolved(model)
    schedule = schedule_for(settings.algorithm)
    finished: dict = {}
    partial: dict = {}
    cut: dict = {}
    failures: dict = {}
    elapsed = 0.0
    limit = execution.time_limit
    if resume is not None:
        ck = resume if isinstance(resume, Checkpoint) else load_checkpoint(resume)
        ck.check(model, settings)
        ck.verify(model)
        finished, partial, elapsed = dict(ck.finished), dict(ck.partial), ck.elapsed
        if limit is None:
            limit = ck.time_limit  # the time limit is part of what a checkpoint resumes
    # The time limit counts over the whole solve: a resumed one has ``elapsed`` of it behind it.
    clock = Clock.started(None if limit is None else max(limit - elapsed, 0.0), elapsed)
    check_solve(model, settings, None if limit is None else max(limit - elapsed, 0.0))
    # The bounds do not depend on the policy: a time-limited solve computes them first (within
    # BOUNDS_WORK, a fraction of a second), since its restarts run until the deadline.
    bounds = solve_bounds(model, settings, clock) if limit is not None else None
    if bounds is not None and bounds[1]:
        raise KeyboardInterrupt("interrupted before any policy was evaluated")
    # Where the values are approximate, the restarts end early enough for the estimate to fit.
    final_clock, reserve = clock, 0.0
    if clock.deadline is not None:
        reserve = estimate_reserve(model, settings, clock.deadline - time.perf_counter())
        clock = Clock(clock.start, clock.deadline - reserve)
    writer = None
    if execution.checkpoint is not None:
        writer = (execution.checkpoint if isinstance(execution.checkpoint, Checkpointer)
                  else Checkpointer(execution.checkpoint, execution.checkpoint_every))
    live: dict = {}

    def save():
        nonlocal writer
        if writer is None:
            return
        try:
            writer.write(model, settings, finished, {**partial, **live}, final_clock.seconds(), final_clock.limit)
        except (OSError, ValueError) as exc:
            # A full disk, a path gone bad: the solve goes on, and its result still reaches its caller.
            warnings.warn(f"checkpoint {writer.path} not written ({exc}); the solve goes on without checkpoints",
                          CheckpointWarning, stacklevel=2)
            writer = None

    interrupted = False

    def accept(k, run):
        """File a restart's outcome (a run, or a planner's failure); True when the solve must stop."""
        nonlocal interrupted
        live.pop(k, None)
        if isinstance(run, PlannerError):
            failures[k] = run
            return False
        if run.stopped == StopReason.INTERRUPTED:
            cut[k] = run
            if run.state is not None:  # None: a run that cannot be continued, a resume reruns the restart
                partial[k] = run.state
            interrupted = True
            return True
        finished[k] = run
        partial.pop(k, None)
        save()
        if on_restart is not None:
            on_restart(k, run)
        interrupted = interrupted or run.interrupted
        return interrupted

    todo = (k for k in range(settings.restarts) if k not in finished)  # lazily: there may be many
    try:
        if execution.parallel:
            if run_restarts(model, ((k, partial.get(k)) for k in todo), settings, accept,
                            workers=execution.workers, scheduler=execution.scheduler, clock=clock, callback=callback,
                            schedule=schedule, have_result=lambda: bool(finished or cut or failures)):
                interrupted = True
        else:
            for k in todo:
                if clock.late() and (finished or failures):
                    break  # the time is up: no restart begins (the first always runs, to have a result)
                cb = None if callback is None else (lambda record, policy, k=k: callback(k, record, policy))

                def on_state(s, k=k):
                    live[k] = s
                    if writer is not None and writer.due(s):
                        save()

                try:
                    run = run_restart(model, k, partial.get(k), settings, clock, cb, on_state, schedule)
                except PlannerError as exc:
                    run = exc
                if accept(k, run):
                    break
    except KeyboardInterrupt:
        # Cut outside a run's own handler (between restarts, in a callback or
        # a checkpoint write): every committed state is still valid.
        interrupted = True
    if interrupted:
        partial.update(live)
        live.clear()
        save()
    runs = dict(finished)
    runs.update(cut)
    for k, st in partial.items():
        if k not in runs and st.iteration > 0:
            name = schedule.planner_for(model, settings, k)[0]
            runs[k] = result_from_state(model, st, seed=(settings.seed, k), restart=k, clusters=settings.clusters,
                                        planner=name)
    if not runs and not failures:
        raise KeyboardInterrupt("interrupted before any policy was evaluated")
    result = _result(model, settings, runs, interrupted, final_clock, bounds, reserve) if runs else None
    if not interrupted:
        save()
    if failures:
        raise _failed(failures, result, settings.restarts)
    return result


def solve_bounds(model, settings: Settings, clock: Clock | None = None, interrupted: bool = False) -> tuple:
    """A solve's upper bounds on the optimum (:func:`~decpomdp.inference.upper_bounds` at the
    solve's discount, each iteration within :data:`BOUNDS_WORK` products, cut by ``clock``'s
    deadline): ``(bounds, interrupted)``.  Never a failure: what keeps a bound from being
    computed is its reason in ``bounds.missing`` (the flat tables too large for the memory
    limit or the work limit, the time limit passed, an interrupt; anything else with a
    :class:`~decpomdp.inference.BoundsWarning`), so the solve's result always comes back.

    Returns
    -------
    (Bounds or None, bool)
        None where ``settings.bounds`` is False; whether an interrupt came while they were computed.

    Examples
    --------
    >>> import decpomdp as dp
    >>> b, _ = solve_bounds(dp.models.dectiger(), Settings(discount=0.9))
    >>> sorted(b.values), b.missing
    (['fib', 'mdp', 'qmdp'], {})
    >>> solve_bounds(dp.models.dectiger(), Settings(), interrupted=True)[0].missing["fib"]
    'the solve was interrupted'
    """
    if not settings.bounds:
        return None, interrupted
    gamma = model.discount if settings.discount is None else settings.discount

    def none(reason):
        return Bounds({}, {name: reason for name in BOUND_NAMES}, gamma)

    if interrupted:
        return none("the solve was interrupted"), True  # it returns at once, with what it has
    if clock is not None and clock.late():
        return none(TIME_UP), False
    sweep = model.n_states ** 2 * math.prod(a.action.size for a in model.agents)
    if sweep > BOUNDS_SWEEP:
        return none(f"{sweep:,} products per sweep of the flat joint tables of {model.name} exceed a solve's "
                    f"{BOUNDS_SWEEP:,} (decpomdp.inference.upper_bounds computes them on request)"), False
    try:
        with watching(clock):  # the deadline cuts a long iteration (upper_bounds keeps what was done)
            return upper_bounds(model, gamma, BOUND_NAMES, max_work=BOUNDS_WORK), False
    except KeyboardInterrupt:  # the policy and its value stand; only the bounds are missing
        return none("the solve was interrupted"), True
    except (ResourceError, MemoryError) as exc:
        return none(f"out of memory ({exc})" if isinstance(exc, MemoryError) else str(exc)), False
    except Exception as exc:  # noqa: BLE001 -- a solve's result must not be lost to its bounds
        warnings.warn(f"upper bounds of {model.name} not computed: {type(exc).__name__}: {exc}", BoundsWarning,
                      stacklevel=2)
        return none(f"failed: {type(exc).__name__}: {exc}"), False


def _result(model, settings, runs: dict, interrupted: bool, clock: Clock, bounds=None,
            reserve: float = 0.0) -> SolveResult:
    """The best of ``runs``, with its upper bounds (``bounds``: :func:`solve_bounds`'s, computed
    now where not given) and a Monte Carlo
    estimate where its value is approximate (within the time limit, or the ``reserve`` seconds
    kept for it where a restart's last iteration ran into them: an estimate the deadline cuts is
    left out, and ``estimate_note`` says why)."""
    ordered = [runs[k] for k in sorted(runs)]
    best = max(ordered, key=lambda r: r.value)
    # First the bounds: within BOUNDS_WORK they take a fraction of a second, the estimate may take long.
    if bounds is None:
        bounds, interrupted = solve_bounds(model, settings, clock, interrupted)
    else:
        bounds = bounds[0]
    exact, estimate, note = True, None, None
    if settings.episodes > 0 or not interrupted:
        exact = settings.engines.reported().plan(model, best.policy).exact  # the engine of the reported values
        if not exact and settings.episodes > 0 and not interrupted:
            try:
                if reserve > 0.0 and clock.deadline is not None:
                    clock = Clock(clock.start, max(clock.deadline, time.perf_counter() + reserve))
                with watching(clock):
                    estimate = simulate(model, best.policy, episodes=settings.episodes, seed=settings.seed)
            except KeyboardInterrupt:  # the policy and its value stand; only the estimate is missing
                interrupted = True
                note = "not simulated: interrupted"
            except TimeUp:
                note = "not simulated: the time limit passed"
    return SolveResult(policy=best.policy, value=best.value, likelihood=best.likelihood, history=best.history,
                       runs=ordered, interrupted=interrupted, exact=exact, estimate=estimate, estimate_note=note,
                       bounds=bounds)



def _failed(failures: dict, result, restarts: int) -> PlannerError:
    """One error for the restarts whose planner failed, keeping the others' result."""
    first = failures[min(failures)]
    kept = "no restart has a result" if result is None else f"the other {len(result.runs)} restarts' results are kept"
    more = f"; {len(failures) - 1} more restarts failed ({', '.join(map(str, sorted(failures)[1:9]))}" + (
        ", ...)" if len(failures) > 9 else ")") if len(failures) > 1 else ""
    error = PlannerError(f"{first}{more}; {kept} (error.result)", result=result,
                         failures={k: str(e) for k, e in failures.items()})
    error.__cause__ = first.__cause__
    return error


def resume(model, checkpoint, callback=None, *, workers: int = 1, scheduler=None, save_to=None,
           checkpoint_every: int | None = None, on_restart=None) -> SolveResult:
    """Continue a checkpointed :func:`solve` with the settings saved in it.

    Parameters
    ----------
    model : DecPOMDP
        The model that was being solved (checked against the checkpoint).
    checkpoint : path or Checkpoint
    save_to : path, optional
        Where to keep checkpointing (default: the checkpoint file itself,
        when ``checkpoint`` is a path).

    Examples
    --------
    >>> import decpomdp as dp, tempfile, os
    >>> m = dp.models.dectiger(); path = os.path.join(tempfile.mkdtemp(), "ck.json")
    >>> def ctrl_c_at(k, record, policy):
    ...     if (k, record.iteration) == (1, 3):
    ...         raise KeyboardInterrupt
    >>> first = dp.solve(m, nodes=2, restarts=2, max_iter=10, checkpoint=path, callback=ctrl_c_at)
    >>> again = resume(m, path)
    >>> first.interrupted, again.value == dp.solve(m, nodes=2, restarts=2, max_iter=10).value
    (True, True)
    """
    ck = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint)
    if save_to is None and not isinstance(checkpoint, Checkpoint):
        save_to = checkpoint
    every = ck.every if checkpoint_every is None else checkpoint_every
    return solve(model, ck.settings, callback=callback, workers=workers, scheduler=scheduler, checkpoint=save_to,
                 checkpoint_every=every, resume=ck, on_restart=on_restart)
