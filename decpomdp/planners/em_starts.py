"""The planners built on EM alone: from a random Moore FSC (the paper's), the same polished by
improvement sweeps, and from a random Mealy controller.

Each draws its start from the restart's generator only when it starts
afresh; on resume it continues the saved EM state, so a restart's result is
that of the uninterrupted run.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..controllers import random_policy
from ..em import run_em
from ..runs import RunResult, StopReason
from .improve import improve_run
from .registry import builtin


def em_run(context, start) -> RunResult:
    """EM from ``start`` (or on from ``context.state``) with the solve's settings, clock and reports."""
    return run_em(context.model, start, context.settings, callback=context.report, state=context.state,
                  on_state=context.on_state, clock=context.clock, seed=context.seed, restart=context.restart)


def _nodes(nodes) -> str:
    """``2 nodes`` (every agent) or ``2, 3 nodes`` (per agent)."""
    if isinstance(nodes, int):
        return f"{nodes} node{'s' if nodes != 1 else ''}"
    return f"{', '.join(map(str, nodes))} nodes"


def _named(run: RunResult, name: str) -> RunResult:
    run.planner = name
    return run


@builtin("em")
@dataclass(frozen=True)
class EMPlanner:
    """EM (Kumar & Zilberstein 2010, accelerated as ``Settings.accelerate`` says) from a random
    Moore FSC of ``Settings.nodes`` nodes per agent.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), algorithm="em", nodes=2, restarts=1, max_iter=20)
    >>> r.runs[0].planner, r.runs[0].history[0].phase
    ('em', 'em')
    """

    name = "em"

    def describe(self, model, settings) -> str:
        """What a restart of this planner starts from and does (the solve's restart lines)."""
        return f"EM from a random Moore controller of {_nodes(settings.nodes)}"

    def start(self, context):
        return None if context.state is not None else random_policy(context.model, context.settings.nodes,
                                                                    seed=context.rng)

    def __call__(self, context) -> RunResult:
        return _named(em_run(context, self.start(context)), self.name)


@builtin("improve")
@dataclass(frozen=True)
class ImprovePlanner(EMPlanner):
    """:class:`EMPlanner`'s run, then rounding and improvement sweeps
    (:func:`~decpomdp.planners.improve.improve_run`), never to a lower value.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), algorithm="improve", nodes=2, restarts=1, max_iter=50)
    >>> r.runs[0].planner, r.value >= r.runs[0].history[0].value
    ('improve', True)
    """

    name = "improve"

    def describe(self, model, settings) -> str:
        return super().describe(model, settings) + ", then rounding and greedy sweeps"

    def __call__(self, context) -> RunResult:
        run = em_run(context, self.start(context))
        if not run.interrupted and run.stopped != StopReason.TIME_LIMIT:
            run = improve_run(context, run)
        return _named(run, self.name)


@builtin("mealy")
@dataclass(frozen=True)
class MealyPlanner:
    """EM from a random Mealy controller (action from node and last observation) of ``nodes``
    nodes per agent (None: ``Settings.nodes``).

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.get("recycling"), algorithm="mealy", nodes=1, restarts=2, max_iter=300)
    >>> type(r.policy.controllers[0]).__name__, [round(run.value, 3) for run in r.runs]  # best known 31.929
    ('Mealy', [31.496, 31.929])
    """

    nodes: int | None = None
    name = "mealy"

    def describe(self, model, settings) -> str:
        return f"EM from a random Mealy controller of {_nodes(settings.nodes if self.nodes is None else self.nodes)}"

    def sizes_note(self, model, settings) -> str | None:
        """Why its controllers' sizes are not ``Settings.nodes``, where they are not."""
        if self.nodes is None:
            return None
        return (f"this Mealy start has {_nodes(self.nodes)} whatever the nodes asked (a Mealy node also "
                "acts on the last observation, so it needs fewer nodes)")

    def __call__(self, context) -> RunResult:
        start = None
        if context.state is None:
            nodes = context.settings.nodes if self.nodes is None else self.nodes
            start = random_policy(context.model, nodes, seed=context.rng, kind="mealy")
        return _named(em_run(context, start), self.name)
