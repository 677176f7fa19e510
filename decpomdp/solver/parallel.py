"""Restarts in parallel: local processes or a Dask distributed cluster.

Every restart is an independent task: restart ``k``'s planner draws from
restart ``k``'s seed (or continues a saved state) and is deterministic given
its draws, so the results are those of the sequential solve whatever the
number of workers and the order in which they finish.  The schedule (and
with it the planners) is sent to the workers, so a planner registered in
this process runs there too.

Workers report their records in batches through a queue (a
:mod:`multiprocessing` queue, or a :class:`distributed.Queue`) so the
calling process can show progress, and watch a stop event (a
:mod:`multiprocessing` event, or a :class:`distributed.Event`): on Ctrl-C
the calling process sets it and every running restart returns its best
policy so far, which is as good as the sequential anytime behaviour.
Workers ignore SIGINT and SIGTERM themselves; only the caller decides.
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import multiprocessing as mp
import pickle
import queue as queue_module
import sys
import time
import uuid

from ..planners import PlannerError
from ..runs import Clock, Record, graced, watching
from .restarts import run_restart
from .schedules import schedule_for

#: Seconds between two progress batches (and stop checks) of a local worker.
LOCAL_INTERVAL = 0.05
#: The same for a Dask worker: each batch and check is a round trip to the scheduler.
DASK_INTERVAL = 0.25
#: Seconds to wait, after a stop, for running restarts to return their best policy.
STOP_TIMEOUT = 60.0
#: Seconds to wait for a finished restart's last progress batch before filing it anyway.
FINAL_BATCH_TIMEOUT = 5.0

_LOCAL: dict = {}


def _init_local(progress, stop) -> None:
    import signal

    # The caller handles Ctrl-C/SIGTERM and tells the workers through the
    # event, so a restart in flight returns its best policy instead of dying.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _LOCAL["progress"], _LOCAL["stop"] = progress, stop


class _LocalRelay:
    interval = LOCAL_INTERVAL

    def send(self, k, rows, final) -> None:
        _LOCAL["progress"].put((k, rows, final))

    def stop_requested(self) -> bool:
        return _LOCAL["stop"].is_set()


class _DaskRelay:
    interval = DASK_INTERVAL

    def __init__(self, queue_name: str, event_name: str):
        self.queue_name, self.event_name = queue_name, event_name
        self._queue = self._event = None

    def __getstate__(self):
        return {"queue_name": self.queue_name, "event_name": self.event_name}

    def __setstate__(self, state):
        self.__init__(state["queue_name"], state["event_name"])

    def send(self, k, rows, final) -> None:
        if self._queue is None:
            from distributed import Queue

            self._queue = Queue(self.queue_name)
        self._queue.put([k, [list(r) for r in rows], final])

    def stop_requested(self) -> bool:
        if self._event is None:
            from distributed import Event

            self._event = Event(self.event_name)
        return self._event.is_set()


def _task(model, k: int, state, settings, wall: tuple, schedule, relay, may_skip: bool = False):
    """Restart ``k`` as a task (:func:`~decpomdp.solver.restarts.run_restart`), reporting
    its records through ``relay``; None if stopped before it began (or, with
    ``may_skip``, begun after the deadline), the
    :class:`~decpomdp.planners.PlannerError` if its planner failed.

    ``wall`` is the solve's clock as wall-clock times (:meth:`Clock.to_wall`),
    so records' ``seconds`` and the deadline agree across processes.
    """
    if relay.stop_requested():
        return None
    clock = Clock.from_wall(*wall)
    if may_skip and clock.late():
        return None
    rows: list = []
    last = [time.perf_counter()]

    def report(record, policy):
        rows.append((record.iteration, record.likelihood, record.value, record.seconds))
        now = time.perf_counter()
        if now - last[0] >= relay.interval:
            last[0] = now
            relay.send(k, list(rows), False)
            rows.clear()
            if relay.stop_requested():
                # After the commit: run_em returns this state and its best policy.
                raise KeyboardInterrupt
        return False

    try:
        # A stop reaches into a long E-step too (after the grace the iteration in progress gets).
        with watching(stop=graced(relay.stop_requested, interval=relay.interval)):
            run = run_restart(model, k, state, settings, clock, callback=report, schedule=schedule)
    except PlannerError as exc:
        run = exc
    relay.send(k, rows, True)
    return run


class _LocalBackend:
    def __init__(self, workers: int):
        ctx = mp.get_context("spawn")  # no fork: the caller may run threads (progress bars, Dask)
        self.workers = workers
        self.progress, self.stop_event = ctx.Queue(), ctx.Event()
        self.pool = cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_local,
                                           initargs=(self.progress, self.stop_event))
        self.relay = _LocalRelay()
        self.futures: list = []

    def submit(self, *args, may_skip=False):
        f = self.pool.submit(_task, *args, self.relay, may_skip)
        self.futures.append(f)
        return f

    def wait(self, pending, timeout: float) -> set:
        done, _ = cf.wait(pending, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return set(done)

    def forget(self, done) -> None:
        """Stop tracking finished futures (a long solve submits many)."""
        if done:
            self.futures = [f for f in self.futures if f not in done]

    def result(self, f):
        return None if f.cancelled() else f.result()

    def drain(self) -> list:
        out = []
        while True:
            try:
                out.append(self.progress.get_nowait())
            except queue_module.Empty:
                return out

    @property
    def slots(self) -> int:
        """Restarts kept in flight: enough to keep every worker busy."""
        return 2 * self.workers

    def stop(self) -> None:
        self.stop_event.set()
        for f in self.futures:
            f.cancel()

    def close(self) -> None:
        self.stop_event.set()
        self.pool.shutdown(wait=True, cancel_futures=True)
        self.drain()
        self.progress.close()
        self.progress.join_thread()


class _DaskBackend:
    def __init__(self, scheduler):
        try:
            import distributed
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("running restarts on a Dask cluster needs dask.distributed: "
                              "pip install 'decpomdp[distributed]'") from None
        self.own = isinstance(scheduler, str)
        self.client = distributed.Client(scheduler, set_as_default=False) if self.own else scheduler
        self.token = uuid.uuid4().hex
        self.queue = distributed.Queue(f"decpomdp-progress-{self.token}", client=self.client)
        self.event = distributed.Event(f"decpomdp-stop-{self.token}", client=self.client)
        self.relay = _DaskRelay(self.queue.name, self.event.name)
        self.futures: list = []

    def submit(self, model, k, *args, may_skip=False):
        # A distinct key per restart and solve: Dask must not merge two
        # restarts (or two solves) as one "pure" task.
        f = self.client.submit(_task, model, k, *args, self.relay, may_skip,
                               key=f"decpomdp-restart-{k}-{self.token}", pure=False)
        self.futures.append(f)
        return f

    def forget(self, done) -> None:
        """Stop tracking finished futures (a long solve submits many)."""
        if done:
            self.futures = [f for f in self.futures if f not in done]

    def wait(self, pending, timeout: float) -> set:
        deadline = time.monotonic() + timeout
        while True:
            done = {f for f in pending if f.done()}
            if done or time.monotonic() >= deadline:
                return done
            time.sleep(0.01)

    def result(self, f):
        return None if f.cancelled() else f.result()

    def drain(self) -> list:
        return list(self.queue.get(batch=True))

    @property
    def slots(self) -> int:
        """Restarts kept in flight: twice the cluster's threads (at least 8)."""
        try:
            threads = sum(self.client.nthreads().values())
        except Exception:  # a client that cannot say: a fixed window
            threads = 4
        return max(8, 2 * threads)

    def stop(self) -> None:
        # Tasks not yet started see the event first thing and return None.
        self.event.set()

    def close(self) -> None:
        try:
            self.event.set()
            self.client.cancel(self.futures)
            self.queue.close()
            self.event.clear()
        finally:
            if self.own:
                self.client.close()


def _cloudpickle():
    """cloudpickle, where installed (it comes with dask), else None."""
    try:
        import cloudpickle
    except ImportError:
        return None
    return cloudpickle


def _loads(payload: bytes):
    return _cloudpickle().loads(payload)


class _ByValue:
    """A schedule pickled by value with cloudpickle: it arrives in the worker as the schedule itself."""

    def __init__(self, payload: bytes):
        self.payload = payload

    def __reduce__(self):
        return (_loads, (self.payload,))


def _sendable(schedule):
    """``schedule`` as it can reach a spawned worker process: by reference where pickle can send it
    that way (planners defined at the top level of a module or script), else by value with
    cloudpickle (a lambda, a notebook's or a gallery page's function); else, before any work, a
    :class:`~decpomdp.planners.PlannerError` saying what to do."""
    parts = (schedule, getattr(schedule, "planner", None))
    in_main = any(getattr(p, "__module__", None) == "__main__" or type(p).__module__ == "__main__" for p in parts)
    interactive = getattr(sys.modules.get("__main__"), "__file__", None) is None  # a notebook, a REPL
    try:
        pickle.dumps(schedule)
        if not (in_main and interactive):
            return schedule
        problem = "it is defined in an interactive session, which worker processes cannot import"
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        problem = f"{type(exc).__name__}: {exc}"
    by_value = _cloudpickle()
    if by_value is not None:
        return _ByValue(by_value.dumps(schedule))
    name = getattr(schedule, "name", "?")
    raise PlannerError(f"planner {name!r} cannot be sent to worker processes ({problem}); define it at the top "
                       "level of a module or script, install cloudpickle (it sends functions by value), or run "
                       "with workers=1")


def run_restarts(model, jobs, settings, accept, *, workers: int = 1, scheduler=None, clock: Clock, callback=None,
                 schedule=None, have_result=None) -> bool:
    """Run restarts as parallel tasks; ``accept(k, run_result)`` files each result here.

    Restarts are submitted as workers free up (a few ahead), never all at once,
    and none is submitted after the deadline but the first: a time limit
    without a number of restarts ends the solve at the limit.

    Parameters
    ----------
    model : DecPOMDP
    jobs : iterable of (int, RunState or None)
        Restart indices, each with the state to continue from (None: start
        from the restart's seed); taken as they are submitted.
    settings : decpomdp.solver.Settings
    accept : callable
        ``accept(k, outcome)`` in this process for every restart's outcome, in
        completion order: its :class:`~decpomdp.runs.RunResult`, or the
        :class:`~decpomdp.planners.PlannerError` of a planner that failed.
    workers : int
        Local processes (ignored with ``scheduler``).
    scheduler : str or distributed.Client, optional
    clock : Clock
        The solve's clock; at its deadline every restart stops where it stands.
    callback : callable, optional
        ``callback(k, record, None)`` for every record, in order per restart.
    schedule : optional
        The schedule of planners (default: the one ``settings.algorithm`` names).
    have_result : callable, optional
        Whether the solve has some result already (a resumed solve's finished
        restarts): then even the first restart is skipped past the deadline.

    Returns
    -------
    bool
        True when interrupted (Ctrl-C here); the running restarts were told
        to stop and their best policies filed.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> r = dp.solve(m, nodes=2, restarts=2, max_iter=10, workers=2)
    >>> r.value == dp.solve(m, nodes=2, restarts=2, max_iter=10).value
    True
    """
    jobs = iter(jobs)
    head = list(itertools.islice(jobs, workers))
    if not head:
        return False
    if clock.late() and have_result is not None and have_result():
        return False  # the time is up and there is a result: no restart begins
    if schedule is None:
        schedule = schedule_for(settings.algorithm)
    if scheduler is None:
        schedule = _sendable(schedule)
    wall = clock.to_wall()
    backend = _DaskBackend(scheduler) if scheduler is not None else _LocalBackend(min(workers, len(head)))
    queue = itertools.chain(head, jobs)
    finals: set = set()
    held: dict = {}  # restart -> (result, deadline): waits for its last progress batch

    def deliver():
        for message in backend.drain():
            k, rows, final = message
            if callback is not None:
                for i, l, v, s in rows:
                    callback(k, Record(int(i), float(l), float(v), float(s)), None)
            if final:
                finals.add(k)

    def file_held(force: bool) -> None:
        now = time.monotonic()
        for k in sorted(held):
            run, deadline = held[k]
            if force or k in finals or now >= deadline:
                del held[k]
                accept(k, run)

    def collect(done, futures, stopping: bool = False) -> None:
        for f in done:
            try:
                run = backend.result(f)
            except (Exception, KeyboardInterrupt):
                # While stopping, a worker that died (e.g. hit by the terminal's
                # Ctrl-C before it could ignore it) loses only its own restart; so
                # does one stopped outside EM (the pipeline's MBDP record, its sweeps),
                # whose KeyboardInterrupt comes back as the task's exception.
                if not stopping:
                    raise
                continue
            if run is not None:
                held[futures[f]] = (run, time.monotonic() + FINAL_BATCH_TIMEOUT)

    interrupted = False
    futures: dict = {}
    pending: set = set()
    submitted = [0, False]  # how many, and whether the jobs ran out (or the time did)

    def top_up() -> None:
        while not submitted[1] and len(pending) < backend.slots:
            if submitted[0] and clock.late():
                submitted[1] = True  # the first restart always runs, to have a result; none after the deadline
                return
            job = next(queue, None)
            if job is None:
                submitted[1] = True
                return
            k, state = job
            f = backend.submit(model, k, state, settings, wall, schedule, may_skip=submitted[0] > 0)
            futures[f] = k
            pending.add(f)
            submitted[0] += 1

    try:
        top_up()
        try:
            while pending or held:
                done = backend.wait(pending, 0.1) if pending else set()
                pending.difference_update(done)
                collect(done, futures)
                for f in done:
                    del futures[f]
                backend.forget(done)
                deliver()
                file_held(force=False)
                top_up()
                if not pending and held:
                    time.sleep(0.01)
        except KeyboardInterrupt:
            interrupted = True
            backend.stop()
            deadline = time.monotonic() + STOP_TIMEOUT
            while pending and time.monotonic() < deadline:
                done = backend.wait(pending, 0.1)
                pending.difference_update(done)
                collect(done, futures, stopping=True)
            # Progress of the stopped runs is best effort; their results are not.
            deliver()
            file_held(force=True)
        except BaseException:
            backend.stop()
            raise
    finally:
        backend.close()
    return interrupted
