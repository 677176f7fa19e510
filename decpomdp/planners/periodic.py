"""The periodic start: an MBDP search into a periodic controller, then EM and sweeps from it.

:class:`PeriodicPlanner` runs :func:`~decpomdp.planners.mbdp.mbdp_search`
for ``layers`` layers of ``W + extra`` nodes, ``W`` the largest of
``Settings.nodes`` (less where ``width ** agents`` would pass
:data:`MAX_JOINT_TREES`).  Where EM on the periodic controller is cheap
(:data:`CHEAP` interface entries), EM runs from it, smoothed by
:data:`EPSILON` within its structure, then rounding and sweeps; the better
of the MBDP controller and that run is the result.  A model whose flat joint
tables do not fit (or has too many agents for the search) gets the
``improve`` planner instead.
"""

from __future__ import annotations

import copy

from dataclasses import dataclass

import numpy as np

from ..controllers import FSC, JointPolicy, Mealy, periodic_fsc, periodic_from_choices
from ..inference import reward_scale
from ..runs import Record, RunResult, StopReason
from .em_starts import ImprovePlanner, check_growth, em_run, growth_note, growth_text
from .improve import improve_run
from .mbdp import MAX_AGENTS, mbdp_search
from .registry import builtin

#: EM (and the sweeps) run on a start whose joint interface, |S| x prod_i nodes_i (Moore view), is at
#: most this; above it an E-step of the exact engines takes seconds.
CHEAP = 5000

#: Rounds of periodic point-based improvement of each MBDP start (the search keeps the best
#: controller it meets, so more rounds never lower it).
PERIODIC_ROUNDS = 4

#: The smoothing of an MBDP start for EM (a deterministic controller is a fixed point of EM).
EPSILON = 0.05

#: An MBDP start's width is cut to keep width ** agents at most this (joint trees per layer).
MAX_JOINT_TREES = 100


#: The MBDP search is counted cheap on models whose flat joint tables (|S|^2 |A| + |S| |A| |O| entries,
#: joint actions and observations) have at most this many entries: seconds per search there.
MBDP_ENTRIES = 5 * 10 ** 7


def mbdp_fits(model) -> bool:
    """Whether the periodic start's MBDP search is cheap on ``model`` (:data:`MBDP_ENTRIES`, at most
    :data:`~decpomdp.planners.mbdp.MAX_AGENTS` agents): a size test, the same on every machine.

    Examples
    --------
    >>> import decpomdp as dp
    >>> mbdp_fits(dp.models.get("firefighting:4")), mbdp_fits(dp.models.get("firefighting:10"))
    (True, False)
    """
    states = int(model.n_states)
    actions = int(np.prod([a.action.size for a in model.agents]))
    observations = int(np.prod([a.observation.size for a in model.agents]))
    return model.n_agents <= MAX_AGENTS and states * actions * (states + observations) <= MBDP_ENTRIES


def width_of(nodes) -> int:
    """The base width ``W`` of the periodic starts: the largest of the controller sizes."""
    return int(nodes) if isinstance(nodes, int) else int(max(nodes))


def interface_entries(model, sizes) -> int:
    """``|S| x prod_i sizes_i``: the joint interface of controllers of these (Moore view) sizes."""
    return int(model.n_states) * int(np.prod([int(s) for s in sizes]))


def moore_sizes(policy: JointPolicy) -> list:
    """Each controller's nodes as a Moore controller (a Mealy one's nodes times its observations + 1)."""
    return [c.size * (c.observations + 1) if isinstance(c, Mealy) else c.size for c in policy.controllers]


def smoothed(c: FSC, width: int) -> FSC:
    """A deterministic periodic FSC mixed with the uniform one within its structure (:data:`EPSILON`)."""
    layers = c.size // width
    acts = c.pi.argmax(axis=1).reshape(layers, width)
    succ = (c.lam.argmax(axis=2) % width).reshape(layers, width, -1)
    return periodic_from_choices(acts, succ, c.pi.shape[1], start=int(c.nu.argmax()), epsilon=EPSILON)


@builtin("periodic")
@dataclass(frozen=True)
class PeriodicPlanner:
    """An MBDP periodic start of ``layers`` layers of ``W + extra`` nodes, with EM and sweeps where
    they are cheap (see the module notes).

    With ``start="random"`` the start is instead a random periodic controller of that shape,
    drawn from the restart's generator (:func:`decpomdp.controllers.periodic_fsc`), then EM and
    sweeps: the pipeline's later rounds take it, so that no restart repeats another.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), algorithm="periodic", restarts=1, max_iter=300)
    >>> round(r.value, 2), r.history[0].phase, r.runs[0].planner
    (13.45, 'mbdp', 'periodic')
    >>> abs(r.value - dp.evaluate(dp.models.dectiger(), r.policy)) < 1e-9
    True
    """

    layers: int = 3
    extra: int = 0
    start: str = "mbdp"
    grow: int = 0
    name = "periodic"

    def __post_init__(self):
        check_growth(self.grow, self.name)

    def width(self, context) -> int:
        return self.width_for(context.model, context.settings)

    def width_for(self, model, settings) -> int:
        """The layers' width: the largest of ``Settings.nodes`` plus ``extra``, narrower where
        ``width ** agents`` joint trees would exceed :data:`MAX_JOINT_TREES`."""
        width = width_of(settings.nodes) + self.extra
        while width > 1 and width ** model.n_agents > MAX_JOINT_TREES:
            width -= 1
        return width

    def describe(self, model, settings) -> str:
        """What a restart of this planner starts from and does (the solve's restart lines)."""
        return (f"a periodic controller of {self.layers} layers of {self.width_for(model, settings)} nodes from an "
                "MBDP search, then EM and greedy sweeps" + growth_text(self.grow))

    def sizes_note(self, model, settings) -> str | None:
        """Why its controllers' sizes are not ``Settings.nodes``."""
        width = self.width_for(model, settings)
        text = (f"a periodic controller has layers x width nodes, here {self.layers} x {width} = "
                f"{self.layers * width}" + (f" (the width is the nodes asked{' + ' + str(self.extra) if self.extra else ''}"
                                             + (", narrowed for the number of agents" if
                                                width < width_of(settings.nodes) + self.extra else "") + ")"))
        grown = growth_note(self.grow)
        return text if grown is None else f"{text}; {grown}"

    def __call__(self, context) -> RunResult:
        model = context.model
        width = self.width(context)
        if self.start == "random":
            return self._random_start(context, width)
        try:
            search = mbdp_search(model, self.layers, width, seed=context.rng, discount=context.discount,
                                 rounds=PERIODIC_ROUNDS, clock=context.clock)
        except ValueError:  # the flat joint tables do not fit (ResourceError) or too many agents
            return ImprovePlanner(grow=self.grow)(context.fresh())
        scale = reward_scale(model, context.discount)
        if interface_entries(model, moore_sizes(search.policy)) > CHEAP or context.late():
            return as_found(context, search, scale, self.name, "mbdp")
        first = Record(0, scale.likelihood(search.value), search.value, context.clock.seconds(), 0, 0, "mbdp")
        context.report(first, search.policy)
        start = None
        if context.state is None:
            start = JointPolicy([smoothed(c, width) for c in search.policy.controllers])
        # EM's records are reported at their place in this run's history, after the search's.
        after = copy.copy(context)  # the same generator, unlike Context.fresh
        after.callback = (None if context.callback is None else
                          lambda record, policy: context.callback(record.renumbered(record.iteration + 1), policy))
        run = em_run(after, start)
        if not run.interrupted and run.stopped != StopReason.TIME_LIMIT:
            run = improve_run(after, run, self.grow)
        history = [first] + [r.renumbered(1 + i) for i, r in enumerate(run.history)]
        # The better of the two, also when EM was cut (its best so far may lie below the start it
        # came from); a resume continues EM from its state either way.
        kept = run.value >= search.value
        return RunResult(policy=run.policy if kept else search.policy, value=run.value if kept else search.value,
                         likelihood=run.likelihood if kept else first.likelihood, history=history,
                         converged=run.converged, stopped=run.stopped, interrupted=run.interrupted,
                         seed=context.seed, restart=context.restart, planner=self.name, state=run.state)

    def _random_start(self, context, width: int) -> RunResult:
        """EM from a random periodic controller of this shape, then sweeps (``improve`` where EM on
        it is not cheap)."""
        model = context.model
        nodes = self.layers * width
        if interface_entries(model, [nodes] * model.n_agents) > CHEAP:
            return ImprovePlanner(grow=self.grow)(context.fresh())
        start = None
        if context.state is None:
            start = JointPolicy([periodic_fsc(self.layers, width, a.action.size, a.observation.size, context.rng)
                                 for a in model.agents])
        run = em_run(context, start)
        if not run.interrupted and run.stopped != StopReason.TIME_LIMIT:
            run = improve_run(context, run, self.grow)
        run.planner = self.name
        return run


def as_found(context, search, scale, name: str, phase: str) -> RunResult:
    """A search's controller as a restart's result (one record of ``phase``): its value the search's
    periodic evaluation (iterated to :data:`~decpomdp.planners.mbdp.EVALUATION_TOL`), or evaluate's
    where that is approximate."""
    policy, value = search.policy, search.value
    if not context.engines.reported().plan(context.model, policy).exact:
        value = context.reported_value(policy)
    record = Record(0, scale.likelihood(value), value, context.clock.seconds(), 0, 0, phase)
    context.report(record, policy)
    return RunResult(policy=policy, value=value, likelihood=record.likelihood, history=[record],
                     stopped=StopReason.FINISHED, seed=context.seed, restart=context.restart, planner=name)
