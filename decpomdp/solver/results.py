"""What a solve returns: the best of its restarts' runs."""

from __future__ import annotations

from dataclasses import dataclass

from ..controllers import JointPolicy
from ..inference import Bounds
from ..runs import RunResult


@dataclass(kw_only=True)
class SolveResult:
    """The best of a solve's restarts.

    Attributes
    ----------
    policy, value, likelihood, history : of the best run
    runs : list of RunResult
        One per restart that has a result, in restart order (all restarts
        unless the solve was interrupted or a planner failed).
    interrupted : bool
        Stopped by Ctrl-C/SIGTERM; ``policy`` is the best so far.
    exact : bool
        Whether ``value`` (and every run's) is exact, or the factored
        engine's approximation (the model is too large for the exact engines).
    estimate : SimulationResult or None
        Where ``value`` is approximate: the Monte Carlo estimate of the
        policy's value (``Settings.episodes`` episodes, seeded by the solve's
        seed; ``decpomdp simulate --episodes N --seed S`` repeats it).
    estimate_note : str or None
        Why there is no estimate where the values are approximate (the time
        limit passed, an interrupt).
    bounds : Bounds or None
        Upper bounds on the optimum (:class:`~decpomdp.inference.Bounds`:
        ``values`` of ``"mdp"``, ``"qmdp"`` and ``"fib"``, ``best``,
        ``gap(value)``), computed once after the restarts at the solve's
        discount; for each bound not computed (flat tables too large, too
        much work, the time limit passed, an interrupt), ``missing`` says
        why.  None where ``Settings.bounds`` is False.  The optimum lies in
        ``[value, bounds.best]`` (where ``exact``).

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), nodes=2, restarts=2, max_iter=30)
    >>> r.value <= r.bounds.best == r.bounds.values["fib"], r.bounds.gap(r.value) > 0
    (True, True)
    """

    policy: JointPolicy
    value: float
    likelihood: float
    history: list
    runs: list
    interrupted: bool = False
    exact: bool = True
    estimate: object = None
    estimate_note: str | None = None
    bounds: Bounds | None = None

    @property
    def best(self) -> RunResult:
        """The run of ``policy``."""
        return max(self.runs, key=lambda r: r.value)
