"""Transfer planning: a policy for many agents from a solved smaller member of the model's family.

Where agents stand in a row and play the same roles whatever their number (fire fighting's
agents between houses, a corridor of recycling robots, a chain of sensors: the built-in families,
:func:`decpomdp.models.family_of`), a small member of the family is solved by the pipeline, its
agents' controllers are cast onto the large model's agents by position (:func:`agent_maps`: the
ends onto the ends, the middle stretched over the middle), the best cast is kept and alternating
best responses and growth improve it on the large model.  It is Oliehoek, Whiteson & Spaan's
transfer planning ("Approximate solutions for factored Dec-POMDPs with many agents", AAMAS 2013)
with controllers in place of their source problems' value functions.

The source's agents must have the large model's alphabets (the same action and observation
labels) wherever one is cast onto the other; a cast that would break that is not tried.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

from ..controllers import JointPolicy
from ..inference import reward_scale
from ..models import DecPOMDP, family_member, get
from ..runs import Record, RunResult, StopReason
from .base import PlannerError
from .best_response import respond_run
from .em_starts import growth_text
from .periodic import interface_entries, mbdp_fits, width_of
from .registry import builtin


def agent_maps(n_agents: int, source_agents: int) -> list:
    """The casts tried: tuples ``m`` with ``m[i]`` the source agent whose controller agent ``i``
    takes, each a non-decreasing map that sends the first agent to the first and the last to
    the last (every one distinct):

    * the middle stretched: the source's inner agents in equal blocks over the inner agents;
    * the whole row stretched: every source agent in equal blocks;
    * each inner source agent for all the inner agents.

    Examples
    --------
    >>> agent_maps(10, 4)
    [(0, 1, 1, 1, 1, 2, 2, 2, 2, 3), (0, 0, 0, 1, 1, 2, 2, 2, 3, 3), (0, 1, 1, 1, 1, 1, 1, 1, 1, 3), (0, 2, 2, 2, 2, 2, 2, 2, 2, 3)]
    >>> agent_maps(3, 2)
    [(0, 0, 1), (0, 1, 1)]
    """
    n, k = int(n_agents), int(source_agents)
    if not 1 <= k <= n:
        raise ValueError(f"agent_maps: the source's agents must be in 1..{n}, got {k}")
    if k == 1:
        return [(0,) * n]
    maps = []
    if k > 2 and n > 2:
        maps.append((0, *(1 + (j * (k - 2)) // (n - 2) for j in range(n - 2)), k - 1))
    maps.append(tuple(min((j * k) // n, k - 1) for j in range(n - 1)) + (k - 1,))
    for s in range(1, k - 1):
        maps.append((0,) + (s,) * (n - 2) + (k - 1,))
    if k == 2 and n > 2:
        maps.append((0,) + (1,) * (n - 1))
    out = []
    for m in maps:
        if m not in out:
            out.append(m)
    return out


def fits(model, source, mapping) -> bool:
    """Whether every agent ``i`` of ``model`` has the alphabets of ``source``'s agent ``mapping[i]``
    (the same action and observation labels), so that its controller can be cast onto it.

    Examples
    --------
    >>> import decpomdp as dp
    >>> fits(dp.models.get("firefighting:5"), dp.models.get("firefighting:3"), (0, 1, 1, 1, 2))
    True
    >>> fits(dp.models.get("firefighting:3"), dp.models.dectiger(), (0, 1, 1))
    False
    """
    def alphabet(agent):
        return tuple(agent.action.labels), tuple(agent.observation.labels)

    return len(mapping) == model.n_agents and all(
        alphabet(model.agents[i]) == alphabet(source.agents[s]) for i, s in enumerate(mapping))


def transferred(policy, mapping) -> JointPolicy:
    """The joint policy whose agent ``i`` runs a copy of ``policy``'s controller of agent
    ``mapping[i]``: a copy each, so the agents' controllers are not tied (each improves on its own).

    Examples
    --------
    >>> import decpomdp as dp
    >>> p = transferred(dp.random_policy(dp.models.dectiger(), 2, seed=0), (0, 1, 1))
    >>> len(p.controllers), p.ties, p.controllers[1] is p.controllers[2]
    (3, [(0,), (1, 2)], False)
    """
    return JointPolicy([policy.controllers[s].with_tables({}) for s in mapping])


def best_cast(model, source, policy, value) -> tuple:
    """The best of ``source``'s ``policy`` cast onto ``model``'s agents by every map of
    :func:`agent_maps` that :func:`~decpomdp.planners.transfer.fits`, by ``value(joint policy)``:
    ``(policy, value, map)`` (the first best in the maps' order); None where no map fits.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m, src = dp.models.get("firefighting:4"), dp.models.get("firefighting:3")
    >>> p, v, cast = best_cast(m, src, dp.random_policy(src, 1, seed=0), lambda q: dp.evaluate(m, q))
    >>> cast in agent_maps(4, 3), round(v - dp.evaluate(m, p), 12)
    (True, 0.0)
    """
    best = None
    for m in agent_maps(model.n_agents, source.n_agents):
        if not fits(model, source, m):
            continue
        joint = transferred(policy, m)
        v = value(joint)
        if best is None or v > best[1]:
            best = (joint, v, m)
    return best


#: The source's solve runs at most this many restarts (one round of the pipeline's N-agent
#: schedule), so that on small models it ends in seconds, whatever the time limit.
SOURCE_RESTARTS = 8

#: The source's joint interface (joint states x joint controller nodes at the solve's width) is at
#: most this many entries: its exact engines are then fast enough for its solve to take a share of a
#: restart (``firefighting:4`` at width 3 has 19,683, ``firefighting:5`` 177,147).
SOURCE_ENTRIES = 50_000


def source_agents(model, member, width: int = 3) -> int | None:
    """The source's number of agents for ``model`` (``member(k)`` its family's ``k``-agent model, or
    None where there is none): the largest ``k`` below ``model.n_agents`` whose MBDP search is
    cheap (:func:`~decpomdp.planners.periodic.mbdp_fits`) and whose joint interface at ``width``
    nodes per agent is at most :data:`~decpomdp.planners.transfer.SOURCE_ENTRIES`, else the
    smallest there is; None where there is no smaller member.

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.models import family_member
    >>> m = dp.models.get("firefighting:10")
    >>> source_agents(m, lambda k: family_member(m, k))
    4
    """
    smallest = None
    best = None
    for k in range(1, model.n_agents):
        source = member(k)
        if source is None:
            continue
        if smallest is None:
            smallest = k
        if not mbdp_fits(source) or interface_entries(source, [width] * k) > SOURCE_ENTRIES:
            break
        best = k
    return best if best is not None else smallest


@builtin("transfer")
@dataclass(frozen=True)
class TransferPlanner:
    """A smaller member of the model's family solved by the pipeline, its controllers cast onto
    the model's agents by position (:func:`agent_maps`; the best cast by the solve's engine), then
    alternating best responses and growth by up to ``grow`` nodes per agent.

    Parameters
    ----------
    source : str, DecPOMDP or None
        The smaller model (a spec such as ``"firefighting:4"``, or a model); None: the member of
        the model's built-in family (:func:`decpomdp.models.family_member`) with ``agents``
        agents.
    agents : int or None
        The source's agents where ``source`` is None; None: :func:`source_agents`.
    share : float in (0, 1)
        Under a time limit, the share of the restart's time left that the source's solve may take
        at most; it runs ``Settings.restarts`` restarts, :data:`SOURCE_RESTARTS` at most.
    grow : int
        Nodes each controller may gain once the responses stall.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(3), algorithm="transfer", nodes=2, restarts=1, max_iter=20)
    >>> r.runs[0].planner, r.runs[0].history[0].phase, r.value >= r.runs[0].history[0].value
    ('transfer', 'transfer', True)
    """

    source: object = None
    agents: int | None = None
    share: float = 1.0 / 3.0
    grow: int = 0
    name = "transfer"

    def __post_init__(self):
        if not (isinstance(self.share, (int, float)) and not isinstance(self.share, bool) and 0.0 < self.share < 1.0):
            raise ValueError(f"transfer planner: share must be a number in (0, 1), got {self.share!r}")
        if self.agents is not None and (not isinstance(self.agents, int) or isinstance(self.agents, bool)
                                        or self.agents < 1):
            raise ValueError(f"transfer planner: agents must be a positive integer or None, got {self.agents!r}")
        if not (isinstance(self.grow, int) and not isinstance(self.grow, bool) and self.grow >= 0):
            raise ValueError(f"transfer planner: grow must be a non-negative integer, got {self.grow!r}")
        if self.source is not None and self.agents is not None:
            raise ValueError("transfer planner: give the source model or its number of agents, not both")

    def source_model(self, model, nodes=3):
        """The model solved first (for controllers of ``nodes`` nodes), at ``model``'s discount; a
        :class:`PlannerError` where there is none."""
        if self.source is not None:
            source = get(self.source) if isinstance(self.source, str) else self.source
            if not isinstance(source, DecPOMDP):
                raise PlannerError(f"transfer planner: source must be a model spec or a DecPOMDP, got "
                                   f"{type(source).__name__}")
            return source if source.discount == model.discount else source.with_discount(model.discount)
        k = self.agents if self.agents is not None else source_agents(model, lambda j: family_member(model, j),
                                                                      width_of(nodes))
        source = None if k is None or k >= model.n_agents else family_member(model, k)
        if source is None:
            what = f"with {k} agents " if self.agents is not None else "with fewer agents "
            raise PlannerError(f"transfer planner: model {model.name} has no smaller member of a built-in family "
                               f"{what}to solve first (decpomdp.models.family_of); give the source model "
                               "(TransferPlanner(source=...))")
        return source

    def describe(self, model, settings) -> str:
        try:
            source = self.source_model(model, settings.nodes)
        except PlannerError:
            return "transfer from a smaller model of the family (none here)"
        return (f"the pipeline on {source.name} ({source.n_agents} agents), its controllers cast onto the agents "
                "by position, then alternating best responses" + growth_text(self.grow))

    def sizes_note(self, model, settings) -> str | None:
        return "its controllers are the smaller model's solution's" + (
            ", grown where that raises the value" if self.grow else "")

    def __call__(self, context) -> RunResult:
        if context.solve_other is None:
            raise PlannerError("transfer planner: it solves a smaller model first, so it runs inside a solve "
                               "(dp.solve(model, algorithm='transfer')), whose context gives solve_other")
        model = context.model
        source = self.source_model(model, context.settings.nodes)
        if not any(fits(model, source, m) for m in agent_maps(model.n_agents, source.n_agents)):
            raise PlannerError(f"transfer planner: no agent of {source.name} has the actions and observations of "
                               f"{model.name}'s agents at the ends and in the middle")
        settings = context.settings
        limit = None
        if context.deadline is not None:  # at least a second, for the source's first restart
            limit = max(self.share * (context.deadline - time.perf_counter()), 1.0)
        seed = int(context.seed_sequence.generate_state(1)[0])
        inner = dataclasses.replace(settings, nodes=width_of(settings.nodes), algorithm="pipeline", bounds=False,
                                    restarts=min(settings.restarts, SOURCE_RESTARTS),
                                    episodes=0, seed=seed, discount=context.discount, method="auto",
                                    clusters=type(settings)().clusters)
        solved = context.solve_other(source, inner, limit)  # KeyboardInterrupt where interrupted
        policy, value, _ = best_cast(model, source, solved.policy, context.evaluate)
        scale = reward_scale(model, context.discount)
        first = Record(0, scale.likelihood(value), value, context.clock.seconds(), context.evaluations, 0, "transfer")
        context.report(first, policy)
        run = RunResult(policy=policy, value=value, likelihood=first.likelihood, history=[first],
                        stopped=StopReason.FINISHED, seed=context.seed, restart=context.restart, planner=self.name)
        if not context.late():
            run = respond_run(context, run, self.grow)
        if run.policy is policy:  # never improved: its reported value (the solve's evaluate's)
            exact = context.reported_value(policy)
            run = dataclasses.replace(run, value=exact, likelihood=scale.likelihood(exact))
        return dataclasses.replace(run, planner=self.name,
                                   stopped=StopReason.TIME_LIMIT if context.late() else run.stopped)

    def __repr__(self) -> str:
        return (f"TransferPlanner(source={self.source!r}, agents={self.agents!r}, share={self.share!r}, "
                f"grow={self.grow!r})")


__all__ = ["SOURCE_ENTRIES", "SOURCE_RESTARTS", "TransferPlanner", "agent_maps", "best_cast", "fits", "source_agents",
           "transferred"]
