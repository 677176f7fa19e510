"""The planners built on EM alone: from a random Moore FSC (the paper's), the same polished by
improvement sweeps, the same with one controller shared by each class of interchangeable agents,
and from a random Mealy controller.

Each draws its start from the restart's generator only when it starts
afresh; on resume it continues the saved EM state, so a restart's result is
that of the uninterrupted run.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..controllers import FSC, JointPolicy, check_sizes, random_policy
from ..em import run_em
from ..models import interchangeable_agents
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


def check_growth(grow, planner: str) -> int:
    """``grow`` if it is an integer >= 0 (the nodes a planner may add per controller), else a ValueError."""
    if isinstance(grow, bool) or not isinstance(grow, int) or grow < 0:
        raise ValueError(f"{planner} planner: grow must be an integer >= 0, got {grow!r}")
    return grow


def growth_text(grow: int) -> str:
    """The words a planner's description ends with where it grows its controllers by ``grow`` nodes."""
    if not grow:
        return ""
    return f", growing each controller by up to {grow} node{'s' if grow != 1 else ''} where that helps"


def growth_note(grow: int) -> str | None:
    """Why a planner's controllers may be larger than the nodes asked (None where it does not grow them)."""
    if not grow:
        return None
    return f"this start grows each controller by up to {grow} nodes beyond the nodes asked where that raises the value"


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
    (:func:`~decpomdp.planners.improve.improve_run`), never to a lower value; with ``grow > 0``,
    then growth of each controller by up to ``grow`` nodes where that raises the value, with sweeps
    after each growth.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), algorithm="improve", nodes=2, restarts=1, max_iter=50)
    >>> r.runs[0].planner, r.value >= r.runs[0].history[0].value
    ('improve', True)
    """

    grow: int = 0
    name = "improve"

    def __post_init__(self):
        check_growth(self.grow, self.name)

    def describe(self, model, settings) -> str:
        return super().describe(model, settings) + ", then rounding and greedy sweeps" + growth_text(self.grow)

    def sizes_note(self, model, settings) -> str | None:
        """Why its controllers may be larger than ``Settings.nodes``."""
        return growth_note(self.grow)

    def __call__(self, context) -> RunResult:
        run = em_run(context, self.start(context))
        if not run.interrupted and run.stopped != StopReason.TIME_LIMIT:
            run = improve_run(context, run, self.grow)
        return _named(run, self.name)


def tie(policy: JointPolicy, classes) -> JointPolicy:
    """``policy`` with every agent of each class given its class's first agent's controller.

    Examples
    --------
    >>> import decpomdp as dp
    >>> tie(dp.random_policy(dp.models.dectiger(3), 2, seed=0), [(0, 2), (1,)]).ties
    [(0, 2), (1,)]
    """
    controllers = list(policy.controllers)
    for members in classes:
        for i in members[1:]:
            controllers[i] = controllers[members[0]]
    return JointPolicy(controllers)


def shared_classes(model, nodes) -> list:
    """The classes of interchangeable agents (:func:`decpomdp.models.interchangeable_agents`) split
    where the sizes asked differ, so that each class can share one controller."""
    sizes = check_sizes(nodes, model.n_agents)
    out = []
    for members in interchangeable_agents(model):
        by_size: dict = {}
        for i in members:
            by_size.setdefault(sizes[i], []).append(i)
        out += [tuple(v) for v in by_size.values()]
    return sorted(out)


def _agents(model, members) -> str:
    """``agents 1, 2, 3``: the agents at ``members`` by their names."""
    return f"agent{'s' if len(members) > 1 else ''} {', '.join(model.agents[i].name for i in members)}"


@builtin("tied")
@dataclass(frozen=True)
class TiedPlanner(ImprovePlanner):
    """:class:`ImprovePlanner` with one random Moore FSC shared by each class of interchangeable
    agents (:func:`decpomdp.models.interchangeable_agents`): EM pools the class's counts into its
    one controller and the sweeps change it for all of them at once, so the search runs in one
    agent's controller space.  On a model without interchangeable agents it is ``improve``.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(3), algorithm="tied", nodes=2, restarts=1, max_iter=30)
    >>> r.runs[0].planner, r.policy.ties
    ('tied', [(0, 1, 2)])
    """

    name = "tied"

    def describe(self, model, settings) -> str:
        shared = [c for c in shared_classes(model, settings.nodes) if len(c) > 1]
        if not shared:
            return super().describe(model, settings) + " (no interchangeable agents: nothing tied)"
        nodes = check_sizes(settings.nodes, model.n_agents)
        what = "; ".join(f"{_agents(model, c)} share one of {nodes[c[0]]} node{'s' if nodes[c[0]] != 1 else ''}"
                         for c in shared)
        return f"EM from random Moore controllers tied across interchangeable agents ({what}), then rounding and " \
               "greedy sweeps"

    def start(self, context):
        classes = shared_classes(context.model, context.settings.nodes)
        state = context.state
        if state is not None:  # a checkpoint keeps each agent's tables: tie them again
            if state.policy is not None:
                state.policy = tie(state.policy, classes)
            state.best_policy = tie(state.best_policy, classes)
            return None
        sizes = check_sizes(context.settings.nodes, context.model.n_agents)
        controllers = [None] * context.model.n_agents
        for members in classes:
            agent = context.model.agents[members[0]]
            shared = FSC.random(sizes[members[0]], agent.action.size, agent.observation.size, context.rng)
            for i in members:
                controllers[i] = shared
        return JointPolicy(controllers)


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
