"""What every planner's run is made of: its clock, its anytime records, why it stopped, its result.

A *run* is one restart of a solve, by any planner (EM, a periodic start, a
user's planner): a sequence of :class:`Record` (each a policy it reached,
with its value), a :class:`StopReason` and a :class:`RunResult`.  Its time
is read from one :class:`Clock`, which also holds the solve's deadline.
These live here, below EM, the planners and the solver, because all of
them produce or consume runs.

Long computations (message steps, linear solves, a Monte Carlo estimate) call
:func:`poll` between their steps.  Outside a solve it does nothing; inside
:func:`watching` it raises :class:`TimeUp` once the watched clock's deadline
has passed and ``KeyboardInterrupt`` once a stop was requested (the first
Ctrl-C of the command line, the stop event of a worker), so a single long
E-step honours both.
"""

from __future__ import annotations

import contextlib
import enum
import threading
import time
from dataclasses import dataclass, field

from .controllers import JointPolicy


class StopReason(str, enum.Enum):
    """Why a run ended: the one list, for every planner.

    The values are the strings written to result files and checkpoints.

    Examples
    --------
    >>> StopReason("tolerance") is StopReason.TOLERANCE, f"{StopReason.TIME_LIMIT}"
    (True, 'time_limit')
    >>> StopReason.read("mbdp")  # the label of files from before the planners
    <StopReason.FINISHED: 'finished'>
    """

    #: EM: the relative likelihood change fell to ``Settings.tol``.
    TOLERANCE = "tolerance"
    #: EM: ``Settings.max_iter`` iterations were done.
    MAX_ITER = "max_iter"
    #: A search ended by itself: no candidate improved, a planner returned its
    #: policy or its sequence of policies ran out.
    FINISHED = "finished"
    #: A callback asked the run to stop.
    CALLBACK = "callback"
    #: The solve's time limit was reached; the run's best policy is its result.
    TIME_LIMIT = "time_limit"
    #: Ctrl-C or SIGTERM; the run's best policy so far is its result.
    INTERRUPTED = "interrupted"

    __str__ = str.__str__
    __format__ = str.__format__

    @classmethod
    def read(cls, text) -> "StopReason":
        """A stop reason from a file, including the labels of earlier versions
        (``"mbdp"``, ``"grown"``, ``"open-loop"``: searches that ended by themselves)."""
        return cls(LEGACY.get(text, text))


#: Labels of files written before :class:`StopReason` existed, and what they meant.
LEGACY = {"mbdp": "finished", "grown": "finished", "open-loop": "finished"}


@dataclass(frozen=True)
class Clock:
    """A solve's clock: the ``time.perf_counter()`` value its seconds count from, and its deadline.

    Parameters
    ----------
    start : float
        ``time.perf_counter()`` at the solve's second 0 (a resumed solve's
        start lies in the past by the checkpoint's elapsed time).
    deadline : float or None
        ``time.perf_counter()`` value after which no run goes on (None: no limit).

    Examples
    --------
    >>> c = Clock.started(time_limit=60.0)
    >>> 0 <= c.seconds() < 1, c.late(), Clock.started().late()
    (True, False, False)
    """

    start: float
    deadline: float | None = None

    @classmethod
    def started(cls, time_limit: float | None = None, elapsed: float = 0.0) -> "Clock":
        """A clock reading ``elapsed`` seconds now, with ``time_limit`` seconds left (None: none)."""
        now = time.perf_counter()
        return cls(now - elapsed, None if time_limit is None else now + time_limit)

    def seconds(self) -> float:
        """Seconds since the start."""
        return time.perf_counter() - self.start

    def late(self) -> bool:
        """Whether the deadline has passed."""
        return self.deadline is not None and time.perf_counter() >= self.deadline

    def to_wall(self) -> tuple:
        """``(start, deadline)`` as ``time.time()`` values, to rebuild the clock in another process."""
        shift = time.time() - time.perf_counter()
        return self.start + shift, None if self.deadline is None else self.deadline + shift

    @classmethod
    def from_wall(cls, start: float, deadline: float | None) -> "Clock":
        """The clock of :meth:`to_wall`'s values, in this process."""
        shift = time.perf_counter() - time.time()
        return cls(start + shift, None if deadline is None else deadline + shift)

    @property
    def limit(self) -> float | None:
        """The time limit in seconds from the start (None: none); a checkpoint stores it.

        Examples
        --------
        >>> round(Clock.started(time_limit=2.0, elapsed=6.0).limit, 6)  # 6 s done, 2 s left
        8.0
        """
        return None if self.deadline is None else self.deadline - self.start


#: Seconds a stop request leaves the iteration in progress to end by itself before :func:`poll`
#: cuts the computation (one long E-step, a Monte Carlo estimate).
STOP_GRACE = 1.0


def graced(requested, grace: float = STOP_GRACE, interval: float = 0.0):
    """``requested`` (a callable: is a stop asked for?) as :func:`watching` takes it: true once,
    ``grace`` seconds after ``requested`` was first seen true (asked at most every ``interval``
    seconds: a Dask event is a round trip).

    Examples
    --------
    >>> check = graced(lambda: True, grace=0.0)
    >>> check(), check(), check()  # seen, then honoured once
    (False, True, False)
    """
    state = {"since": None, "asked": -float("inf"), "fired": False}

    def check() -> bool:
        if state["fired"]:
            return False
        now = time.monotonic()
        if state["since"] is None:
            if now - state["asked"] >= interval:
                state["asked"] = now
                if requested():
                    state["since"] = now
            return False
        if now - state["since"] >= grace:
            state["fired"] = True
            return True
        return False

    return check


class TimeUp(BaseException):
    """Raised by :func:`poll` inside :func:`watching` a clock whose deadline has passed.

    A ``BaseException``, like ``KeyboardInterrupt``: no ``except Exception`` of a planner
    turns it into a failure.  Whoever watches the clock catches it and keeps what it
    had committed (EM its last iteration, a Monte Carlo estimate nothing).
    """


_LOCAL = threading.local()


def _watches() -> list:
    watches = getattr(_LOCAL, "watches", None)
    if watches is None:
        watches = _LOCAL.watches = []
    return watches


@contextlib.contextmanager
def watching(clock: "Clock | None" = None, stop=None):
    """Make :func:`poll` raise :class:`TimeUp` past ``clock``'s deadline and ``KeyboardInterrupt``
    when ``stop()`` is true, within the block (in this thread; blocks nest).

    Examples
    --------
    >>> with watching(Clock(time.perf_counter(), deadline=0.0)):
    ...     try:
    ...         poll()
    ...     except TimeUp:
    ...         print("time is up")
    time is up
    >>> poll()  # outside: nothing to watch
    """
    entry = (None if clock is None or clock.deadline is None else clock, stop)
    watches = _watches()
    watches.append(entry)
    try:
        yield
    finally:
        watches.remove(entry)


def poll() -> None:
    """For long computations, between two steps: see the module notes and :func:`watching`."""
    watches = getattr(_LOCAL, "watches", None)
    if not watches:
        return
    for clock, stop in watches:
        if stop is not None and stop():
            raise KeyboardInterrupt
        if clock is not None and time.perf_counter() >= clock.deadline:
            raise TimeUp


@dataclass
class Record:
    """One policy of a run's anytime trajectory: its likelihood and value.

    ``iteration`` is the record's index; ``seconds`` the time since the solve
    began (for a lone :func:`~decpomdp.em.run_em`, since the run began; a
    resumed solve continues the clock from its checkpoint); ``e_steps`` and
    ``m_steps`` count the E-steps (likelihood evaluations) and M-steps done
    up to and including this record's evaluation, so accelerated and plain
    runs compare fairly (for plain EM, ``e_steps == iteration + 1``);
    ``phase`` says what produced the policy: ``"em"``; ``"polish"``,
    ``"sweep"``, ``"grow"`` for the deterministic improvements of
    :mod:`decpomdp.planners.improve`; ``"mbdp"`` and ``"open-loop"`` for the
    starts of :mod:`decpomdp.planners`; a user planner's name for the policies
    it returns or yields.  A record's likelihood is Theorem 1's of its value.
    """

    iteration: int
    likelihood: float
    value: float
    seconds: float
    e_steps: int = -1
    m_steps: int = -1
    phase: str = "em"

    def __post_init__(self):
        if self.e_steps < 0:  # plain EM's counts (older files had none)
            self.e_steps, self.m_steps = self.iteration + 1, self.iteration

    def to_dict(self) -> dict:
        return {"iteration": self.iteration, "likelihood": self.likelihood, "value": self.value,
                "seconds": self.seconds, "e_steps": self.e_steps, "m_steps": self.m_steps, "phase": self.phase}

    def renumbered(self, iteration: int) -> "Record":
        """The same record at another index (a phase appended to an earlier history)."""
        return Record(iteration, self.likelihood, self.value, self.seconds, self.e_steps, self.m_steps, self.phase)


@dataclass(kw_only=True)
class RunResult:
    """The outcome of one run (one restart, by any planner).

    Attributes
    ----------
    policy : JointPolicy
        The best policy found.
    value : float
        Its value as :func:`decpomdp.evaluate` gives it (original reward units).
    likelihood : float
        Its likelihood (Theorem 1's of the value, for planners that are not EM).
    history : list of Record
    stopped : StopReason
    converged : bool
        Stopped by EM's tolerance.
    interrupted : bool
        A KeyboardInterrupt reached the run (it may still have finished, e.g.
        when it came during the final evaluation; ``stopped`` says how it ended).
    seed : object
        What the start was drawn from (``(seed, restart)`` in a solve).
    restart : int or None
        The restart index within a solve.
    planner : str or None
        The planner that produced it (:func:`decpomdp.planners.planner_names`).
    state : object
        What continues an interrupted run exactly (EM's
        :class:`~decpomdp.em.RunState`); None for a run that cannot be
        continued, which a resumed solve reruns.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); p = dp.random_policy(m, 1, seed=0)
    >>> r = RunResult(policy=p, value=dp.evaluate(m, p), likelihood=0.5, stopped=StopReason.FINISHED)
    >>> r.stopped, r.e_steps
    (<StopReason.FINISHED: 'finished'>, 0)
    """

    policy: JointPolicy
    value: float
    likelihood: float
    history: list = field(default_factory=list)
    stopped: StopReason = StopReason.FINISHED
    converged: bool = False
    interrupted: bool = False
    seed: object = None
    restart: int | None = None
    planner: str | None = None
    state: object = field(default=None, repr=False)

    def __post_init__(self):
        self.stopped = StopReason.read(self.stopped)

    @property
    def iterations(self) -> int:
        """Records after the first (plain EM's iterations)."""
        return max(len(self.history) - 1, 0)

    @property
    def e_steps(self) -> int:
        """E-steps (likelihood evaluations) the run did."""
        counted = getattr(self.state, "e_steps", None)
        if counted is not None:
            return counted
        return self.history[-1].e_steps if self.history else 0
