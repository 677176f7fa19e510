"""The planner protocol: what a planner is given for one restart, what it may return, and the one
function that turns any planner's output into a run.

A planner is any callable ``planner(context)``.  :class:`Context` gives it
the model, the settings, the restart index, a random generator drawn from
that restart's seed (so a restart's result does not depend on where it
runs), the solve's clock and deadline, and ``evaluate(policy)``, the value
by the solve's engine choice.  It may return

* a :class:`~decpomdp.JointPolicy`: its result;
* an iterable of them (a generator, say): each one is evaluated and recorded
  in the run's anytime history; the solver stops pulling at the deadline, on
  Ctrl-C or when a callback asks, and keeps the best so far;
* a :class:`~decpomdp.runs.RunResult`: a planner that keeps its own history
  (EM and the starts built on it report every record through
  :meth:`Context.report` and continue from :attr:`Context.state` on resume).

:func:`run_planner` is the solver's single entry: it checks what came back,
names the planner and the restart in every error (:class:`PlannerError`),
and, on Ctrl-C, returns the best policy reported so far.
"""

from __future__ import annotations

import dataclasses
import traceback
from dataclasses import dataclass, field

import numpy as np

from ..controllers import JointPolicy, PolicyError
from ..inference import reward_scale
from ..inference.plan import EngineChoice
from ..runs import Clock, Record, RunResult, StopReason


class PlannerError(ValueError):
    """A planner failed, returned nothing, or returned what is not a policy of the model.

    The message names the planner and the restart.  Raised by a solve after
    its other restarts ran: ``result`` is then the
    :class:`~decpomdp.solver.SolveResult` of the restarts that have results
    (None if none has), and ``failures`` maps each failed restart to its
    message.
    """

    def __init__(self, message: str, result=None, failures=None):
        super().__init__(message)
        self.result = result
        self.failures = dict(failures or {})

    def __reduce__(self):  # across processes: the message is what matters
        return (PlannerError, (str(self),))


@dataclass
class Context:
    """What a planner is given for one restart of a solve.

    Attributes
    ----------
    model : DecPOMDP
        The model, at the solve's discount.
    settings : Settings
        The solve's settings (``nodes``, ``max_iter``, ...; see
        :class:`~decpomdp.solver.Settings`).
    restart : int
        The restart index ``k``.
    seed_sequence : numpy.random.SeedSequence
        Restart ``k``'s child of ``SeedSequence(settings.seed)``.
    rng : numpy.random.Generator
        A generator drawn from ``seed_sequence`` (fresh for every context).
    clock : Clock
        The solve's clock; ``clock.deadline`` is the time limit.
    name : str
        The name the planner runs under (its records' phase by default).
    state : object
        What this restart saved when it was cut (EM's state), on resume; else None.
    callback : callable or None
        ``callback(record, policy)`` for every record; True asks to stop.
    on_state : callable or None
        ``on_state(state)`` after every resumable step (checkpoints).
    solve_other : callable or None
        ``solve_other(model, settings, time_limit)``: the best run of a short solve of another
        model (the solver's :func:`~decpomdp.solver.run_round`), for a planner that
        solves a related model first; None outside a solve.
    evaluations : int
        Evaluations made through :meth:`evaluate` so far.

    Examples
    --------
    >>> import numpy as np, decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> ctx = Context(m, dp.Settings(nodes=2), 0, np.random.SeedSequence(0))
    >>> pol = dp.random_policy(m, 2, seed=ctx.rng)
    >>> ctx.evaluate(pol) == dp.evaluate(m, pol), ctx.seed, ctx.deadline
    (True, (0, 0), None)
    """

    model: object
    settings: object
    restart: int
    seed_sequence: np.random.SeedSequence
    clock: Clock = field(default_factory=Clock.started)
    name: str = ""
    state: object = None
    callback: object = None
    on_state: object = None
    solve_other: object = None
    evaluations: int = field(default=0, init=False)
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self):
        self.rng = np.random.default_rng(self.seed_sequence)
        self._recent: dict = {}

    @property
    def deadline(self) -> float | None:
        """The solve's deadline, a ``time.perf_counter()`` value (None: no time limit)."""
        return self.clock.deadline

    @property
    def seed(self) -> tuple:
        """``(settings.seed, restart)``: what the restart's draws come from."""
        return (self.settings.seed, self.restart)

    @property
    def discount(self) -> float:
        return self.model.discount if self.settings.discount is None else self.settings.discount

    @property
    def engines(self) -> EngineChoice:
        """The solve's engine choice (``method``, ``clusters``), for every evaluation."""
        return EngineChoice(self.settings.method, self.settings.clusters)

    def late(self) -> bool:
        """Whether the solve's deadline has passed."""
        return self.clock.late()

    def evaluate(self, policy) -> float:
        """``V(b0)`` of ``policy`` by the solve's engine choice (the factored engine's approximation
        where the plan takes it)."""
        cached = self._recent.get(id(policy))
        if cached is not None and cached[0] is policy:
            return cached[1]
        value = self.engines.value(self.model, policy, self.discount)
        self.evaluations += 1
        if len(self._recent) >= 4:
            self._recent.pop(next(iter(self._recent)))
        self._recent[id(policy)] = (policy, value)
        return value

    def reported_value(self, policy) -> float:
        """The value a solve reports for ``policy``: :func:`decpomdp.evaluate`'s, with the
        solve's clusters where the automatic engine is the factored one."""
        return self.engines.reported().value(self.model, policy, self.discount)

    def report(self, record: Record, policy) -> bool:
        """Pass ``record`` (of ``policy``) to the callback; True when it asks the run to stop."""
        return bool(self.callback(record, policy)) if self.callback is not None else False

    def fresh(self, **changes) -> "Context":
        """This context with ``changes`` and a new generator drawn from the same seed."""
        return dataclasses.replace(self, **changes)


def describe_planner(planner, name: str, model, settings) -> str:
    """What a restart of ``planner`` starts from and does, in words: the planner's own
    ``describe(model, settings)`` where it has one, else ``planner 'name'``.

    Examples
    --------
    >>> import decpomdp as dp
    >>> describe_planner(lambda context: None, "mine", dp.models.dectiger(), dp.Settings())
    "planner 'mine'"
    """
    describe = getattr(planner, "describe", None)
    return describe(model, settings) if callable(describe) else f"planner {name!r}"


def sizes_note(planner, model, settings) -> str | None:
    """Why ``planner``'s controllers may not have ``Settings.nodes`` nodes (its own
    ``sizes_note(model, settings)``), or None where it says nothing."""
    note = getattr(planner, "sizes_note", None)
    return note(model, settings) if callable(note) else None


def _where(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    if not frames:
        return ""
    last = frames[-1]
    return f" (at {last.filename}:{last.lineno} in {last.name})"


def _checked(policy, context: Context, what: str) -> JointPolicy:
    """``policy`` if it is a joint policy that fits the model, else a :class:`PlannerError`."""
    who = f"planner {context.name!r} at restart {context.restart}"
    if not isinstance(policy, JointPolicy):
        raise PlannerError(f"{who} {what} a {type(policy).__name__}, not a JointPolicy (a planner returns a "
                           "JointPolicy, yields JointPolicies or returns a RunResult)")
    try:
        policy.bind(context.model)
    except PolicyError as exc:
        raise PlannerError(f"{who} {what} a policy that does not fit model {context.model.name}: {exc}") from None
    return policy


class _Run:
    """The records of one run and its best policy (by value), built from what a planner reports."""

    def __init__(self, context: Context):
        self.context = context
        self.records: list = []
        self.best = None  # (value, policy)
        self.scale = reward_scale(context.model, context.discount)

    def tracked(self, record: Record, policy) -> bool:
        self.records.append(record)
        if policy is not None and (self.best is None or record.value > self.best[0]):
            self.best = (record.value, policy)
        return self.context.report(record, policy)

    def add(self, policy, value: float, context: Context) -> bool:
        """Record a policy the planner returned or yielded; True when the callback asks to stop."""
        record = Record(len(self.records), self.scale.likelihood(value), value, context.clock.seconds(),
                        context.evaluations, 0, context.name)
        return self.tracked(record, policy)

    def result(self, stopped: StopReason, interrupted: bool = False) -> RunResult:
        """The best policy so far as the run's result, its value as a solve reports it."""
        policy = self.best[1]
        value = self.context.reported_value(policy)
        return RunResult(policy=policy, value=value, likelihood=self.scale.likelihood(value),
                         history=self.records, stopped=stopped, interrupted=interrupted, seed=self.context.seed,
                         restart=self.context.restart, planner=self.context.name)


def run_planner(planner, context: Context) -> RunResult:
    """Run ``planner`` for ``context``'s restart and return its :class:`~decpomdp.runs.RunResult`
    (see the module notes for what a planner may return).

    Raises
    ------
    PlannerError
        The planner raised, returned nothing, or returned something that is
        not a policy of the model; the message names planner and restart.
    KeyboardInterrupt
        Ctrl-C before the run reported any policy.

    Examples
    --------
    >>> import numpy as np, decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> def search(context):  # a few random policies; the best is kept
    ...     for _ in range(3):
    ...         yield dp.random_policy(context.model, 1, seed=context.rng)
    >>> run = run_planner(search, Context(m, dp.Settings(), 0, np.random.SeedSequence(0), name="search"))
    >>> len(run.history), run.stopped, run.value == max(r.value for r in run.history)
    (3, <StopReason.FINISHED: 'finished'>, True)
    >>> run_planner(lambda c: None, Context(m, dp.Settings(), 2, np.random.SeedSequence(0), name="lazy"))
    Traceback (most recent call last):
    ...
    decpomdp.planners.base.PlannerError: planner 'lazy' at restart 2 returned nothing (None): a planner returns a JointPolicy, yields JointPolicies or returns a RunResult
    """
    run = _Run(context)
    context = context.fresh(callback=run.tracked)
    who = f"planner {context.name!r} at restart {context.restart}"
    try:
        out = planner(context)
        if isinstance(out, RunResult):
            _checked(out.policy, context, "returned")
            if out.planner is None:
                out.planner = context.name
            return out
        if out is None:
            raise PlannerError(f"{who} returned nothing (None): a planner returns a JointPolicy, yields "
                               "JointPolicies or returns a RunResult")
        if isinstance(out, JointPolicy):
            policy = _checked(out, context, "returned")
            run.add(policy, context.evaluate(policy), context)
            return run.result(StopReason.FINISHED)
        try:
            policies = iter(out)
        except TypeError:
            _checked(out, context, "returned")  # raises: names what came back
            raise
        stopped = StopReason.FINISHED
        try:
            for policy in policies:
                policy = _checked(policy, context, "yielded")
                if run.add(policy, context.evaluate(policy), context):
                    stopped = StopReason.CALLBACK
                    break
                if context.late():
                    stopped = StopReason.TIME_LIMIT
                    break
        finally:
            if hasattr(policies, "close"):
                policies.close()  # a generator's own clean-up runs now, not at garbage collection
        if run.best is None:
            raise PlannerError(f"{who} yielded no policy")
        return run.result(stopped)
    except KeyboardInterrupt:
        if run.best is None:
            raise
        # Re-evaluated so the value is decpomdp evaluate's; no state: a resume reruns the restart.
        return run.result(StopReason.INTERRUPTED, interrupted=True)
    except PlannerError:
        raise
    except Exception as exc:
        raise PlannerError(f"{who} failed: {type(exc).__name__}: {exc}{_where(exc)}") from exc
