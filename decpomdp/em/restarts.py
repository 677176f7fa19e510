"""Random restarts: reproducible starting policies and the one function that runs a restart.

Restart ``k`` of a solve starts from a random policy drawn from the ``k``-th
child of ``numpy.random.SeedSequence(seed)`` (or continues a saved state);
EM is deterministic given the policy, so a restart's result depends only on
the settings and ``k``, whether it runs here, in a worker process or on a
Dask cluster (:mod:`decpomdp.em.parallel`).
"""

from __future__ import annotations

import numpy as np

import time

from ..controllers import JointPolicy, random_policy
from ..inference import evaluate, reward_scale
from .improve import GAIN_TOL, Improver, round_policy
from .pipeline import pipeline_restart
from .results import Record, RunResult
from .run import run_em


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


def start_policy(model, nodes, seed, k: int, restarts: int) -> JointPolicy:
    """Restart ``k``'s starting policy: drawn from ``restart_seeds(seed, restarts)[k]``.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> a, b = start_policy(m, 2, 0, 1, 4), start_policy(m, 2, 0, 1, 4)
    >>> bool((a.controllers[0].pi == b.controllers[0].pi).all())
    True
    """
    child = restart_seeds(seed, restarts)[k]
    return random_policy(model, nodes, seed=np.random.default_rng(child))


def run_restart(model, k: int, state, settings, start_time: float, callback=None, on_state=None,
                deadline: float | None = None) -> RunResult:
    """Restart ``k`` of a solve with ``settings``: EM from its start, or on from ``state``,
    then, for ``settings.algorithm == "improve"``, the deterministic improvements.

    ``start_time`` is the ``time.perf_counter()`` value the solve's clock
    counts from; ``callback`` and ``on_state`` are :func:`~decpomdp.em.run_em`'s;
    ``deadline`` (a ``time.perf_counter()`` value) stops the restart where it stands.

    Examples
    --------
    >>> import time, decpomdp as dp
    >>> from decpomdp.em import Settings
    >>> m = dp.models.dectiger(); s = Settings(nodes=2, restarts=2, max_iter=5)
    >>> run_restart(m, 1, None, s, time.perf_counter()).seed
    (0, 1)
    """
    if settings.algorithm == "em":
        return _em_restart(model, k, state, settings, start_time, callback, on_state, deadline)
    # The improve and pipeline restarts have phases outside EM's own Ctrl-C handler
    # (MBDP, sweeps, growth): one cut there returns the best policy its records reached.
    best: dict = {}
    records: list = []

    def tracked(record, policy):
        records.append(record)
        if policy is not None and ("value" not in best or record.value > best["value"]):
            best.update(value=record.value, policy=policy)
        return callback(record, policy) if callback is not None else False

    try:
        if settings.algorithm == "pipeline":
            return pipeline_restart(
                model, k, state, settings, start_time, tracked, on_state, deadline,
                child=restart_seeds(settings.seed, settings.restarts)[k], improve_run=improve_run,
                moore=lambda s: _em_restart(model, k, state, s, start_time, tracked, on_state, deadline))
        return _em_restart(model, k, state, settings, start_time, tracked, on_state, deadline)
    except KeyboardInterrupt:
        if "policy" not in best:
            raise
        # Re-evaluated so the value is decpomdp evaluate's; no state: a resume reruns the restart.
        value = evaluate(model, best["policy"], settings.discount)
        return RunResult(best["policy"], value, reward_scale(model, settings.discount).likelihood(value),
                         records, False, "interrupted", (settings.seed, k), True, None, k)


def _em_restart(model, k: int, state, settings, start_time, callback, on_state, deadline) -> RunResult:
    """EM from restart ``k``'s start (or on from ``state``), then, for ``"improve"``, the sweeps."""
    start = None if state is not None else start_policy(model, settings.nodes, settings.seed, k, settings.restarts)
    run = run_em(model, start, settings, callback=callback, state=state, on_state=on_state, start_time=start_time,
                 seed=(settings.seed, k), restart=k, deadline=deadline)
    if settings.algorithm == "improve" and not run.interrupted and run.stopped != "time_limit":
        run = improve_run(model, run, settings, start_time, deadline, callback)
    return run


def improve_run(model, run: RunResult, settings, start_time: float, deadline=None, callback=None) -> RunResult:
    """``run`` continued by :func:`~decpomdp.em.improve.polish`'s rounding and sweeps,
    each improvement a record (phase ``"polish"`` or ``"sweep"``); never worse.

    Examples
    --------
    >>> import time, decpomdp as dp
    >>> from decpomdp.em import Settings, run_em
    >>> m = dp.models.dectiger(); s = Settings(nodes=2, max_iter=30)
    >>> r = improve_run(m, run_em(m, dp.random_policy(m, 2, seed=1), s), s, time.perf_counter())
    >>> r.value >= r.history[0].value, {h.phase for h in r.history} <= {"em", "polish", "sweep"}
    (True, True)
    """
    scale = reward_scale(model, settings.discount)
    improver = Improver(model, settings.discount, settings.method)
    improver.deadline = deadline
    history = list(run.history)
    counts = [run.e_steps, run.history[-1].m_steps if run.history else 0]

    def record(policy, value, phase):
        counts[0] += improver.evaluations
        improver.evaluations = 0
        r = Record(len(history), scale.likelihood(value), value, time.perf_counter() - start_time, counts[0],
                   counts[1], phase)
        history.append(r)
        if callback is not None:
            callback(r, policy)

    def late():
        return deadline is not None and time.perf_counter() >= deadline

    policy, value = run.policy, run.value
    rounded = round_policy(policy)
    v = improver.value(rounded)
    if v > value + GAIN_TOL * max(1.0, abs(value)):
        policy, value = rounded, v
        record(policy, value, "polish")
    stopped = [False]

    def on_change(p, v):
        record(p, v, "sweep")
        stopped[0] = late()
        return stopped[0]

    if not late():
        policy, value, _ = improver.sweep(policy, value, callback=on_change)
        stopped[0] = stopped[0] or late()
    if policy is run.policy:
        return run
    exact = evaluate(model, policy, settings.discount)  # the reported value: the automatic engine's
    return RunResult(policy, exact, scale.likelihood(exact), history, run.converged,
                     "time_limit" if stopped[0] else run.stopped, run.seed, False, run.state, run.restart)
