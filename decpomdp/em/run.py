"""EM runs: iterate E and M steps, keep an anytime history, restart from seeds.

A run is *anytime*: between two iterations its whole state is a
:class:`RunState` (the policy entering the next iteration, the history so far
and the best policy seen), committed with a single assignment, so a run cut
anywhere (Ctrl-C, SIGTERM turned into ``KeyboardInterrupt``) returns its best
policy, and a saved state continues to exactly the trajectory an
uninterrupted run follows (EM is deterministic given the policy).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..controllers import JointPolicy, random_policy
from ..inference.evaluation import evaluate
from .estep import e_step
from .mstep import m_step

#: Default iteration cap.  Large benchmarks keep improving for thousands of
#: iterations (Mars rovers past 2,000), so the cap is generous.
DEFAULT_MAX_ITER = 5000
#: Default relative likelihood change below which a run stops.  A plateau can
#: look converged at 1e-6 (Dec-Tiger sits near -20 for hundreds of
#: iterations before climbing), so the default is stricter.
DEFAULT_TOL = 1e-8
#: Default number of iterations between two checkpoints of a solve.
DEFAULT_CHECKPOINT_EVERY = 100
#: A run's *anchor* -- the policy whose incomplete LU preconditions the sparse
#: path's message solves -- is the policy entering every ``ANCHOR_EVERY``-th
#: iteration.  Measured on Mars rovers (3 nodes) by
#: ``benchmarks/gmres_steps.py``: factors 25 iterations old still cut GMRES
#: from 19-40 steps per message to 8-14, and refactorising costs two or
#: three E-steps.  The anchor is part of a run's state, so a resumed run uses
#: the same factors and follows the uninterrupted trajectory bit for bit.
ANCHOR_EVERY = 25


@dataclass
class Record:
    """One iteration of a run: the likelihood and value of the policy *entering* it.

    ``seconds`` is the time since the solve began (for a lone :func:`run_em`,
    since the run began); a resumed solve continues the clock from its
    checkpoint.
    """

    iteration: int
    likelihood: float
    value: float
    seconds: float

    def to_dict(self) -> dict:
        return {"iteration": self.iteration, "likelihood": self.likelihood, "value": self.value,
                "seconds": self.seconds}


@dataclass
class RunState:
    """Where a run stands between two iterations: enough to continue it exactly.

    Attributes
    ----------
    iteration : int
        Iterations done; the records are ``history[:iteration]`` (the list may
        be shared with the live run, which only appends to it).
    policy : JointPolicy or None
        The policy entering iteration ``iteration`` (``None`` after the last
        allowed iteration).
    history : list of Record
    best_policy : JointPolicy
        The policy of the record with the highest likelihood so far.
    best_index : int
        That record's index in ``history``.
    stopped : str or None
        ``"tolerance"`` or ``"max_iter"`` when the run has ended, else None.
    anchor : JointPolicy or None
        The policy that preconditions the sparse path's solves (see
        :data:`ANCHOR_EVERY`); None before the first iteration.

    Examples
    --------
    >>> import decpomdp as dp
    >>> states = []
    >>> m = dp.models.dectiger()
    >>> r = run_em(m, dp.random_policy(m, 2, seed=0), max_iter=5, on_state=states.append)
    >>> [s.iteration for s in states], states[-1].stopped
    ([1, 2, 3, 4, 5, 6], 'max_iter')
    """

    iteration: int
    policy: JointPolicy | None
    history: list
    best_policy: JointPolicy
    best_index: int
    stopped: str | None = None
    anchor: JointPolicy | None = None

    @property
    def records(self) -> list:
        """The records of the iterations done."""
        return self.history[: self.iteration]

    @property
    def best(self) -> Record:
        """The record of :attr:`best_policy`."""
        return self.history[self.best_index]

    @property
    def finished(self) -> bool:
        return self.stopped is not None


@dataclass
class RunResult:
    """The outcome of one EM run from one starting policy.

    Attributes
    ----------
    policy : JointPolicy     the best policy found (the last one: EM is monotone)
    value : float            its exact value (original reward units)
    likelihood : float       its likelihood
    history : list of Record
    converged : bool         stopped by the tolerance
    stopped : str            "tolerance", "max_iter", "callback" or "interrupted"
    seed : object            the seed the start was drawn from, if any
    interrupted : bool       a KeyboardInterrupt reached the run (it may still
                             have finished, e.g. when it came during the final
                             evaluation; then ``stopped`` says how it ended)
    state : RunState         where the run stood when it returned; continue an
                             interrupted run with ``run_em(..., state=r.state)``
    restart : int or None    the restart index within a :func:`solve`
    """

    policy: JointPolicy
    value: float
    likelihood: float
    history: list = field(default_factory=list)
    converged: bool = False
    stopped: str = ""
    seed: object = None
    interrupted: bool = False
    state: RunState | None = field(default=None, repr=False)
    restart: int | None = None

    @property
    def iterations(self) -> int:
        return max(len(self.history) - 1, 0)


@dataclass
class SolveResult:
    """The best of several EM runs.

    Attributes
    ----------
    policy, value, likelihood, history : of the best run
    runs : list of RunResult
        One per restart that has a result, in restart order (all restarts
        unless the solve was interrupted).
    interrupted : bool
        Stopped by Ctrl-C/SIGTERM; ``policy`` is the best so far.
    """

    policy: JointPolicy
    value: float
    likelihood: float
    history: list
    runs: list
    interrupted: bool = False

    @property
    def best(self) -> RunResult:
        return max(self.runs, key=lambda r: r.value)


@dataclass(frozen=True)
class Settings:
    """What determines a solve's result: checked when a checkpoint is resumed.

    Examples
    --------
    >>> Settings.from_dict(Settings(3, 10, 0, 100, 1e-8, 0.0, "auto", 0.9).to_dict()).nodes
    3
    """

    nodes: object
    restarts: int
    seed: int
    max_iter: int
    tol: float
    floor: float
    method: str
    discount: float

    def to_dict(self) -> dict:
        nodes = int(self.nodes) if np.isscalar(self.nodes) else [int(n) for n in self.nodes]
        return {"nodes": nodes, "restarts": int(self.restarts),
                "seed": self.seed, "max_iter": int(self.max_iter), "tol": float(self.tol),
                "floor": float(self.floor), "method": self.method, "discount": float(self.discount)}

    @classmethod
    def from_dict(cls, doc) -> "Settings":
        nodes = doc["nodes"]
        return cls(nodes if np.isscalar(nodes) else tuple(nodes), doc["restarts"], doc["seed"], doc["max_iter"],
                   doc["tol"], doc["floor"], doc["method"], doc["discount"])

    def differences(self, other: "Settings") -> list:
        """``[(name, mine, other's)]`` for every setting that differs."""
        a, b = self.to_dict(), other.to_dict()
        return [(k, a[k], b[k]) for k in a if a[k] != b[k]]


def em_iteration(model, policy: JointPolicy, discount=None, floor: float = 0.0, method: str = "auto",
                 decompose: bool = True, anchor: JointPolicy | None = None):
    """One EM iteration: E-step messages and counts, then the M-step.

    Returns ``(new_policy, estep_of_old_policy)``; the latter carries the old
    policy's ``likelihood`` and ``value``.  ``anchor``: see
    :func:`decpomdp.em.estep.e_step`.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> new, msg = em_iteration(m, pol)
    >>> abs(msg.value - dp.evaluate(m, pol)) < 1e-9
    True
    """
    estep = e_step(model, policy, discount, method=method, decompose=decompose, anchor=anchor)
    return m_step(policy, estep.counts, floor), estep


def _stop_reason(history, tol, last: bool):
    """Why a run ends after its newest record: "tolerance", "max_iter" or None."""
    if len(history) >= 2:
        previous, current = history[-2].likelihood, history[-1].likelihood
        if abs(current - previous) <= tol * abs(previous):
            return "tolerance"
    return "max_iter" if last else None


def run_em(model, policy: JointPolicy, max_iter: int = DEFAULT_MAX_ITER, tol: float = DEFAULT_TOL,
           discount=None, floor: float = 0.0, callback=None, method: str = "auto", seed=None,
           start_time: float | None = None, *, state: RunState | None = None, on_state=None,
           restart: int | None = None) -> RunResult:
    """EM from ``policy`` until the relative likelihood change is below ``tol``.

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
        The starting policy (ignored when ``state`` is given).
    max_iter : int
        Iteration cap; the history has at most ``max_iter + 1`` records.
    tol : float
        Relative likelihood change that ends the run (negative: never).
    callback : callable, optional
        ``callback(record, policy)`` after every iteration; returning ``True``
        stops the run.
    start_time : float, optional
        ``time.perf_counter()`` value that ``Record.seconds`` counts from.
    state : RunState, optional
        Continue a run from where it stood (e.g. ``result.state`` of an
        interrupted run, or a checkpoint).  The continued run follows exactly
        the trajectory the uninterrupted run would have; its clock continues
        from the last record's ``seconds`` unless ``start_time`` is given.
    on_state : callable, optional
        ``on_state(state)`` with the new :class:`RunState` after every
        iteration (before ``callback``); used for checkpoints.
    restart : int, optional
        Stored in the result (the restart index within a solve).

    Returns
    -------
    RunResult
        Ctrl-C (KeyboardInterrupt) ends the run and returns the best policy so
        far with ``stopped == "interrupted"`` and ``interrupted == True``; a
        second interrupt during the final evaluation propagates.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); start = dp.random_policy(m, 2, seed=0)
    >>> r = run_em(m, start, max_iter=20)
    >>> r.value > dp.evaluate(m, start), len(r.history)
    (True, 21)

    Stop after 8 iterations and continue: the same policy as one run.

    >>> cut = run_em(m, start, max_iter=20, callback=lambda rec, pol: rec.iteration == 7)
    >>> more = run_em(m, None, max_iter=20, state=cut.state)
    >>> len(more.history), more.value == r.value
    (21, True)
    """
    if state is not None:
        history = list(state.records)
        policy = state.policy
        committed = RunState(state.iteration, state.policy, history, state.best_policy, state.best_index,
                             state.stopped, state.anchor)
        begin = state.iteration
        if start_time is None:
            start_time = time.perf_counter() - (history[-1].seconds if history else 0.0)
    else:
        history, committed, begin = [], None, 0
    t0 = time.perf_counter() if start_time is None else start_time
    best_policy = committed.best_policy if committed else policy
    best = committed.best if committed and history else None
    best_index = committed.best_index if committed else -1
    stopped = committed.stopped if committed and committed.stopped else "max_iter"
    anchor = committed.anchor if committed else None
    interrupted = False
    try:
        if committed is None or committed.stopped is None:
            for iteration in range(begin, max_iter + 1):
                if anchor is None or iteration % ANCHOR_EVERY == 0:
                    anchor = policy
                if iteration == max_iter:
                    msg = e_step(model, policy, discount, method=method, anchor=anchor)
                    new = None
                else:
                    new, msg = em_iteration(model, policy, discount, floor, method, anchor=anchor)
                record = Record(iteration, msg.likelihood, msg.value, time.perf_counter() - t0)
                history.append(record)
                if best is None or msg.likelihood >= best.likelihood:
                    best_policy, best, best_index = policy, record, iteration
                reason = _stop_reason(history, tol, new is None)
                # One assignment commits the iteration: an interrupt before it
                # leaves the previous state, one after it this state, never a mix.
                committed = RunState(iteration + 1, new, history, best_policy, best_index, reason, anchor)
                if on_state is not None:
                    on_state(committed)
                if callback is not None and callback(record, policy):
                    stopped = "callback"
                    break
                if reason is not None:
                    stopped = reason
                    break
                policy = new
    except KeyboardInterrupt:
        interrupted, stopped = True, "interrupted"
        if committed is None:
            raise
        # A record appended but not committed is dropped: it was never reported.
        del history[committed.iteration:]
        if committed.stopped is not None:
            stopped = committed.stopped
    best_policy = committed.best_policy
    best = committed.best
    try:
        value = evaluate(model, best_policy, discount)
    except KeyboardInterrupt:
        if interrupted:
            raise
        # The first interrupt came during the final evaluation: the run is
        # complete, so finish the evaluation and let the caller see the flag.
        interrupted = True
        value = evaluate(model, best_policy, discount)
    return RunResult(best_policy, value, best.likelihood, history, stopped == "tolerance", stopped, seed,
                     interrupted, committed, restart)


def result_from_state(model, state: RunState, discount=None, seed=None, restart=None) -> RunResult:
    """The :class:`RunResult` a run cut at ``state`` returns (evaluates its best policy).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> r = run_em(m, dp.random_policy(m, 2, seed=0), max_iter=5)
    >>> result_from_state(m, r.state).value == r.value
    True
    """
    history = list(state.records)
    stopped = state.stopped or "interrupted"
    return RunResult(state.best_policy, evaluate(model, state.best_policy, discount), state.best.likelihood,
                     history, stopped == "tolerance", stopped, seed, state.stopped is None, state, restart)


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


def solve(model, nodes=3, restarts: int = 10, seed=0, max_iter: int = DEFAULT_MAX_ITER, tol: float = DEFAULT_TOL,
          discount=None, floor: float = 0.0, callback=None, method: str = "auto", *, workers: int = 1,
          scheduler=None, checkpoint=None, checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY, resume=None,
          on_restart=None) -> SolveResult:
    """Plan finite-state controllers by EM with random restarts; keep the best.

    Parameters
    ----------
    model : DecPOMDP
    nodes : int or sequence of int
        Controller size (per agent if a sequence).
    restarts : int
        Number of random starting policies (restart ``k`` draws from the
        ``k``-th child of ``numpy.random.SeedSequence(seed)``).
    seed : int or None
        Same seed, same result (None: fresh entropy, recorded in checkpoints).
    max_iter, tol : see :func:`run_em`
    discount : float, optional
        Overrides the model's discount.
    floor : float
        Optional lower bound mixing (see :func:`decpomdp.em.mstep.normalize_counts`).
    callback : callable, optional
        ``callback(restart_index, record, policy)``; returning True stops that
        run.  With ``workers > 1`` or a ``scheduler`` it is called in this
        process for every record, in order per restart but a little late
        (records come in batches), with ``policy=None``, and its return
        value is ignored.
    workers : int
        Restarts run on this many local processes (1: sequentially here).
        The result is the same for any number of workers.  The processes
        are spawned (not forked), so a script calling this needs the usual
        ``if __name__ == "__main__":`` guard.
    scheduler : str or distributed.Client, optional
        Run the restarts on a Dask distributed cluster (address such as
        ``"tcp://10.0.0.1:8786"``, or a client); needs ``decpomdp[distributed]``.
    checkpoint : path or Checkpointer, optional
        Save the solve's state there (atomically) every ``checkpoint_every``
        iterations, after each restart, and when interrupted.
    checkpoint_every : int
        Iterations between checkpoints (sequential solves; with workers the
        checkpoint is written as restarts finish).
    resume : path or Checkpoint, optional
        Continue a checkpointed solve: finished restarts are kept, the
        restart in progress continues from its saved policy, and the result
        is exactly that of the uninterrupted solve.  The other arguments must
        equal the checkpoint's settings (see :func:`decpomdp.em.resume`).
    on_restart : callable, optional
        ``on_restart(restart_index, run_result)`` when a restart finishes.

    Returns
    -------
    SolveResult
        Ctrl-C (or SIGTERM turned into KeyboardInterrupt) returns the best so
        far with ``interrupted == True``; it is re-raised only if no policy
        had been evaluated yet.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), nodes=2, restarts=2, seed=0, max_iter=30)
    >>> len(r.runs), r.value == max(run.value for run in r.runs)
    (2, True)
    """
    from .checkpoint import Checkpointer, load_checkpoint

    if restarts < 1:
        raise ValueError(f"restarts must be >= 1, got {restarts}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if discount is not None:
        model = model.with_discount(discount)
    if seed is None:
        seed = int(np.random.SeedSequence().entropy)
    settings = Settings(nodes if np.isscalar(nodes) else tuple(nodes), restarts, seed, max_iter, tol, floor,
                        method, model.discount)
    finished: dict = {}
    partial: dict = {}
    cut: dict = {}
    elapsed = 0.0
    if resume is not None:
        ck = load_checkpoint(resume) if not hasattr(resume, "finished") else resume
        ck.check(model, settings)
        finished, partial, elapsed = dict(ck.finished), dict(ck.partial), ck.elapsed
    writer = None
    if checkpoint is not None:
        writer = checkpoint if isinstance(checkpoint, Checkpointer) else Checkpointer(checkpoint, checkpoint_every)
    t0 = time.perf_counter() - elapsed
    live: dict = {}

    def save():
        if writer is not None:
            writer.write(model, settings, finished, {**partial, **live}, time.perf_counter() - t0)

    interrupted = False

    def accept(k, run):
        """File a run's result; True when the solve must stop."""
        nonlocal interrupted
        live.pop(k, None)
        if run.stopped == "interrupted":
            partial[k], cut[k] = run.state, run
            interrupted = True
            return True
        finished[k] = run
        partial.pop(k, None)
        save()
        if on_restart is not None:
            on_restart(k, run)
        interrupted = interrupted or run.interrupted
        return interrupted

    todo = [k for k in range(restarts) if k not in finished]
    try:
        if workers == 1 and scheduler is None:
            for k in todo:
                st = partial.get(k)
                start = None if st is not None else start_policy(model, settings.nodes, seed, k, restarts)
                cb = None if callback is None else (lambda record, policy, k=k: callback(k, record, policy))

                def on_state(s, k=k):
                    live[k] = s
                    if writer is not None and writer.due(s):
                        save()

                run = run_em(model, start, max_iter, tol, None, floor, cb, method, seed=(seed, k),
                             start_time=t0, state=st, on_state=on_state, restart=k)
                if accept(k, run):
                    break
        else:
            from .parallel import run_restarts

            if run_restarts(model, [(k, partial.get(k)) for k in todo], settings, accept, workers=workers,
                            scheduler=scheduler, start_time=t0, callback=callback):
                interrupted = True
    except KeyboardInterrupt:
        # Cut outside a run's own handler (between restarts, in a callback or
        # a checkpoint write): every committed state is still valid.
        interrupted = True
        partial.update(live)
        live.clear()
    if interrupted:
        partial.update(live)
        live.clear()
        save()
    runs = dict(finished)
    runs.update(cut)
    for k, st in partial.items():
        if k not in runs and st.iteration > 0:
            runs[k] = result_from_state(model, st, seed=(seed, k), restart=k)
    if not runs:
        raise KeyboardInterrupt("interrupted before any policy was evaluated")
    ordered = [runs[k] for k in sorted(runs)]
    best = max(ordered, key=lambda r: r.value)
    if not interrupted:
        save()
    return SolveResult(best.policy, best.value, best.likelihood, best.history, ordered, interrupted)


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
    from .checkpoint import load_checkpoint

    ck = load_checkpoint(checkpoint) if not hasattr(checkpoint, "finished") else checkpoint
    s = ck.settings
    if save_to is None and not hasattr(checkpoint, "finished"):
        save_to = checkpoint
    every = ck.every if checkpoint_every is None else checkpoint_every
    return solve(model, s.nodes, s.restarts, s.seed, s.max_iter, s.tol, s.discount, s.floor, callback, s.method,
                 workers=workers, scheduler=scheduler, checkpoint=save_to, checkpoint_every=every, resume=ck,
                 on_restart=on_restart)
