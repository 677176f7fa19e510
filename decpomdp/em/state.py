"""Where an EM run stands between two iterations: the state that continues it exactly."""

from __future__ import annotations

from dataclasses import dataclass

from ..controllers import JointPolicy
from ..runs import Record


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
    stopped : StopReason or None
        How the run ended (:class:`~decpomdp.runs.StopReason`: tolerance,
        iteration cap, time limit), or None while it goes on.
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
    >>> [s.iteration for s in states], str(states[-1].stopped)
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

