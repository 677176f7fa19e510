"""What EM runs produce: records of iterations, a run's state, a run's and a solve's results."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..controllers import JointPolicy


@dataclass
class Record:
    """One policy of a run's monotone trajectory: its likelihood and value.

    ``iteration`` is the record's index; ``seconds`` the time since the solve
    began (for a lone :func:`~decpomdp.em.run_em`, since the run began; a
    resumed solve continues the clock from its checkpoint); ``e_steps`` and
    ``m_steps`` count the E-steps (likelihood evaluations) and M-steps done
    up to and including this record's evaluation, so accelerated and plain
    runs compare fairly (for plain EM, ``e_steps == iteration + 1``);
    ``phase`` says what produced the policy: ``"em"``, or ``"polish"``,
    ``"sweep"``, ``"grow"`` for the deterministic improvements of
    :mod:`decpomdp.em.improve` (whose likelihood is Theorem 1's of the exact value).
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
    engine_state : object
        What the engine keeps between the run's E-steps (opaque here; see
        :class:`decpomdp.inference.Engine`); None before the first iteration
        and for stateless engines.
    accel_state : dict or None
        The accelerator's state between its steps (JSON-able; see
        :mod:`decpomdp.em.accelerate`).
    e_steps, m_steps : int
        E- and M-steps done (with an accelerator, more than the records).
    added : int
        Records this commit added (an accelerator's step may add several).

    Examples
    --------
    >>> import decpomdp as dp
    >>> states = []
    >>> m = dp.models.dectiger()
    >>> r = dp.em.run_em(m, dp.random_policy(m, 2, seed=0), max_iter=5, on_state=states.append, accelerate="none")
    >>> [s.iteration for s in states], states[-1].stopped
    ([1, 2, 3, 4, 5, 6], 'max_iter')
    """

    iteration: int
    policy: JointPolicy | None
    history: list
    best_policy: JointPolicy
    best_index: int
    stopped: str | None = None
    engine_state: object = None
    accel_state: object = None
    e_steps: int = 0
    m_steps: int = 0
    added: int = 1

    @property
    def records(self) -> list:
        """The records of the iterations done."""
        return self.history[: self.iteration]

    @property
    def best(self) -> Record:
        """The record of ``best_policy``."""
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
    stopped : str            "tolerance", "max_iter", "callback", "time_limit" or "interrupted"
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
        """Records after the first (plain EM's iterations)."""
        return max(len(self.history) - 1, 0)

    @property
    def e_steps(self) -> int:
        """E-steps (likelihood evaluations) the run did."""
        if self.state is not None:
            return self.state.e_steps
        return self.history[-1].e_steps if self.history else 0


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
    exact : bool
        Whether ``value`` (and every run's) is exact, or the factored
        engine's approximation (the model is too large for the exact engines).
    estimate : SimulationResult or None
        Where ``value`` is approximate: the Monte Carlo estimate of the
        policy's value (``Settings.episodes`` episodes, seeded by the solve's
        seed; ``decpomdp simulate --episodes N --seed S`` repeats it).
    """

    policy: JointPolicy
    value: float
    likelihood: float
    history: list
    runs: list
    interrupted: bool = False
    exact: bool = True
    estimate: object = None

    @property
    def best(self) -> RunResult:
        return max(self.runs, key=lambda r: r.value)
