"""Schedules: which planner runs restart ``k`` of a solve, for each algorithm.

``Settings.algorithm`` names either a schedule of :data:`SCHEDULES` or a
planner (:func:`decpomdp.planners.planner_names`), which then runs every
restart (:class:`~decpomdp.solver.schedules.Every`).  The one built-in schedule, ``pipeline`` (the
default), gives restart ``k`` the planner ``SCHEDULE[k % len(SCHEDULE)]``
(:data:`SCHEDULE_MANY` above two agents); each planner draws from restart
``k``'s seed, so a restart's result depends only on the settings and ``k``,
wherever it runs.  The schedule's first round runs the starts below; later
rounds (``k >= 8``) replace those that would repeat the first round's
result (the MBDP search and the open-loop start do not depend on the seed
on every model) by starts drawn from restart ``k``'s own seed
(:func:`redrawn`):

* ``improve``: EM's restart ``k`` (the same random Moore FSC as
  ``algorithm="em"``) with rounding, sweeps and growth; restart 0 is always this
  one (above two agents ``best-response``, the same EM run followed by
  alternating best responses and growth), so a solve never ends below plain
  EM's first restart (under a time limit, on models where the MBDP search
  is cheap, restart 0 takes at most half the time left, so that the
  periodic start after it runs);
* ``periodic`` (layers x width): MBDP periodic starts, EM, sweeps and growth from them; with two
  agents, where EM on the periodic controller is not cheap (it would be kept as the search found
  it), ``point-periodic`` from the same MBDP controller instead (:func:`point_based`), in every
  round (its MBDP start drawn from the restart's own seed: on a model where the search does
  not depend on the seed, such a restart repeats the first round's);
* ``point-periodic`` (above two agents, restarts 3 and 7): a periodic controller of period 2
  (restart 3), or of 3 layers one node wider than asked (restart 7), by point-based backups of
  one agent's layer at a time (not narrowed by ``width ** agents`` joint trees as MBDP's);
* ``tied`` (above two agents, where some agents are interchangeable): the
  same with one controller shared by each class of interchangeable agents;
* ``looped-trees`` (the same models): every policy tree of the largest
  horizon within its budget, shared by each class, looped back to its root,
  evaluated exactly, the best swept;
* ``transfer`` (above two agents, where the model is a member of a built-in family with a
  smaller member: restart 6, or restart 1 where the MBDP search is not cheap, the periodic start
  then taking restart 6): the smaller member solved by one round of the pipeline, in a third of
  the time left at most,
  its controllers cast onto the agents by position, then best responses and growth (restart 0
  then takes at most half the time left);
* ``mealy``: EM from a random 1-node Mealy controller, or, where its EM is
  not cheap, the periodic start :data:`FALLBACK`;
* ``open-loop`` (two agents): the best one-node policy, swept and grown.

Growth (:data:`GROWTH` nodes at most per controller, each kept only where the
value rises, sweeps or best responses after each) follows wherever the
controllers are untied Moore FSCs: every restart but the Mealy, tied and
looped-tree ones.

A schedule is any object with ``planner_for(model, settings, k) -> (name,
planner)``; the solver asks it once per restart and runs what it names the
same way for every planner.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..em.options import SettingsError
from ..models import interchangeable_agents
from ..planners import (BestResponsePlanner, ImprovePlanner, LoopedTreesPlanner, MealyPlanner, OpenLoopPlanner, PeriodicPlanner,
                        PointPeriodicPlanner,
                        PlannerError, TiedPlanner, TransferPlanner, agent_maps, get_planner, planner_names)
from ..planners.base import describe_planner, sizes_note
from ..planners.periodic import CHEAP, PERIODIC_ROUNDS, interface_entries, mbdp_fits
from ..planners.registry import reserve
from ..planners.transfer import fits

#: Nodes every restart of the pipeline may add to each controller once its sweeps or best responses
#: stall (where the controllers are untied Moore FSCs: the Mealy, tied and looped-tree starts keep their sizes).
GROWTH = 2
_IMPROVE = ImprovePlanner(grow=GROWTH)
_TIED = TiedPlanner()
_TREES = LoopedTreesPlanner()
#: Under a time limit, the share of the time left that their EM may take before the responses.
EM_SHARE = 0.5
_RESPOND = BestResponsePlanner(grow=GROWTH, em_share=EM_SHARE)
#: Under a time limit, the share of the time left that restart 0 of the N-agent schedule may take
#: where the MBDP search is cheap (:func:`~decpomdp.planners.periodic.mbdp_fits`): the periodic
#: start after it, seconds there and often far better, must not wait for the deadline.
FIRST_SHARE = 0.5
_RESPOND_FIRST = BestResponsePlanner(grow=GROWTH, em_share=EM_SHARE, share=FIRST_SHARE)

#: Two agents: restart k's planner.  Each start is there because it reaches a benchmark's best
#: known value that the others miss (``python benchmarks/quality.py``, ``benchmarks/results/quality.md``);
#: restart 0 is EM's restart 0 with its sweeps, so that one restart is never below plain EM.
SCHEDULE = (_IMPROVE, PeriodicPlanner(3, 0, grow=GROWTH), MealyPlanner(1), PeriodicPlanner(5, 0, grow=GROWTH),
            PeriodicPlanner(3, 2, grow=GROWTH), OpenLoopPlanner(), PeriodicPlanner(4, 0, grow=GROWTH),
            PeriodicPlanner(3, 1, grow=GROWTH))

#: More than two agents: restarts 0 and 6 are EM's followed by alternating best responses and
#: growth (``best-response``): the sweeps' one-step gains stall there where trying every choice
#: of one node does not.  MBDP's joint trees (width ** agents) force narrow layers there.
#: Where some agents are interchangeable, restart 2 ties their controllers (``tied``) and restart 4
#: searches every looped tree they can share (``looped-trees``); elsewhere both are ``best-response``.
#: Where the MBDP search is cheap, restart 0 takes at most :data:`FIRST_SHARE` of a time limit.
#: Restarts 3 and 7 are ``point-periodic``, by one agent's backups at a time: restart 3 of period 2
#: (restart 1's is 3) from restart 1's MBDP rounds (on the recycling team of 3 the one start above
#: EM, ``benchmarks/results/quality-many-600-recycle3.md``), restart 7 with layers one node wider
#: than asked, where MBDP's joint trees would narrow them.
SCHEDULE_MANY = (_RESPOND, PeriodicPlanner(3, 0, grow=GROWTH), _TIED,
                 PointPeriodicPlanner(2, 0, grow=GROWTH, start_rounds=PERIODIC_ROUNDS), _TREES, MealyPlanner(1),
                 _RESPOND, PointPeriodicPlanner(3, 1, grow=GROWTH))

#: Where the model is a member of a built-in family with a smaller member to solve first
#: (:func:`transfer_applies`), restart 6 is ``transfer``; where the MBDP search is not cheap
#: (above four or five agents), restart 1 instead, which then gets restart 6's place.
_TRANSFER = TransferPlanner(grow=GROWTH)


def transfer_applies(model, settings) -> bool:
    """Whether the ``transfer`` planner has a source for ``model``: a smaller member of its
    built-in family whose agents' alphabets fit (:class:`~decpomdp.planners.TransferPlanner`).

    Examples
    --------
    >>> import decpomdp as dp
    >>> s = dp.Settings()
    >>> transfer_applies(dp.models.get("firefighting:10"), s), transfer_applies(dp.models.get("sensors-5P"), s)
    (True, False)
    """
    if model.n_agents <= 2:
        return False
    try:
        source = _TRANSFER.source_model(model, settings.nodes)
    except PlannerError:
        return False
    return any(fits(model, source, m) for m in agent_maps(model.n_agents, source.n_agents))


#: A Mealy start whose EM is not cheap is replaced by this periodic start.
FALLBACK = PeriodicPlanner(4, 1, grow=GROWTH)


def point_based(planner: PeriodicPlanner, model, settings):
    """Two agents: ``planner``'s MBDP start improved by point-based backups of one agent's layer at
    a time (``point-periodic`` from the same MBDP controller, so never below it) where EM on the
    periodic controller is not cheap (it would be kept as found); else ``planner`` itself.

    Examples
    --------
    >>> import decpomdp as dp
    >>> s = dp.Settings()
    >>> point_based(PeriodicPlanner(5, 0), dp.models.dectiger(), s).name  # EM is cheap there
    'periodic'
    >>> point_based(PeriodicPlanner(5, 0), dp.models.get("meeting:3"), s)
    PointPeriodicPlanner(layers=5, extra=0, grow=0, start_rounds=4)
    """
    if model.n_agents > 2 or planner.start != "mbdp":
        return planner
    width = planner.width_for(model, settings)
    if interface_entries(model, [planner.layers * width] * model.n_agents) <= CHEAP:
        return planner
    return PointPeriodicPlanner(planner.layers, planner.extra, grow=planner.grow, start_rounds=PERIODIC_ROUNDS)


@dataclass(frozen=True)
class Every:
    """One planner for every restart (``algorithm`` naming a planner)."""

    name: str
    planner: object

    def planner_for(self, model, settings, k: int) -> tuple:
        return self.name, self.planner


def redrawn(planner):
    """The planner of a later round of the pipeline in place of ``planner``: a periodic start from a
    random periodic controller instead of the MBDP search, EM with sweeps from a random Moore FSC
    instead of the open-loop start (and of the point-based periodic search, whose MBDP start may not
    depend on the seed), tied EM instead of the (exhaustive, seedless) looped trees;
    the others (random starts already) as they are.

    Examples
    --------
    >>> redrawn(PeriodicPlanner(3, 1)), redrawn(OpenLoopPlanner()).name, redrawn(LoopedTreesPlanner()).name
    (PeriodicPlanner(layers=3, extra=1, start='random', grow=0), 'improve', 'tied')
    """
    if isinstance(planner, PeriodicPlanner):
        return dataclasses.replace(planner, start="random")
    if isinstance(planner, PointPeriodicPlanner):
        return PeriodicPlanner(planner.layers, planner.extra, start="random", grow=planner.grow)
    if isinstance(planner, OpenLoopPlanner):
        return _IMPROVE
    if isinstance(planner, LoopedTreesPlanner):
        return _TIED
    return planner


class Pipeline:
    """The default schedule (see the module notes).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m, s = dp.models.dectiger(), dp.Settings()
    >>> [Pipeline().planner_for(m, s, k)[0] for k in range(4)]
    ['improve', 'periodic', 'mealy', 'periodic']
    >>> Pipeline().planner_for(m, s, 9)[1]  # restart 1's start, drawn from restart 9's seed
    PeriodicPlanner(layers=3, extra=0, start='random', grow=2)
    """

    name = "pipeline"

    def planner_for(self, model, settings, k: int) -> tuple:
        schedule = SCHEDULE if model.n_agents <= 2 else SCHEDULE_MANY
        planner = schedule[k % len(schedule)]
        if schedule is SCHEDULE_MANY and k % len(schedule) in (1, 6) and transfer_applies(model, settings):
            # Restart 1's MBDP search or, where it is cheap, restart 6's second best-response.
            cheap = mbdp_fits(model)
            if k % len(schedule) == (6 if cheap else 1):
                planner = _TRANSFER
            elif not cheap:
                planner = schedule[1]
        if k == 0 and planner is _RESPOND and (mbdp_fits(model) or transfer_applies(model, settings)):
            planner = _RESPOND_FIRST
        if isinstance(planner, (TiedPlanner, LoopedTreesPlanner)) and all(
                len(c) == 1 for c in interchangeable_agents(model)):
            planner = _RESPOND  # nothing to tie
        if isinstance(planner, MealyPlanner):
            sizes = [planner.nodes * (a.observation.size + 1) for a in model.agents]
            if interface_entries(model, sizes) > CHEAP:
                planner = FALLBACK
        based = point_based(planner, model, settings) if isinstance(planner, PeriodicPlanner) else planner
        if based is not planner:
            # Every round: its MBDP start samples belief points from the restart's own seed (on box
            # pushing and Mars rovers the value varies by seed), where a random start would be far worse.
            planner = based
        elif k >= len(schedule):  # a later round: no start that would repeat the first round's
            planner = redrawn(planner)
        return planner.name, planner

    def __reduce__(self):
        return (Pipeline, ())


#: The built-in schedules by name.
SCHEDULES = {"pipeline": Pipeline()}
for _name in SCHEDULES:
    reserve(_name)


def schedule_for(algorithm: str):
    """The schedule ``algorithm`` names: a built-in schedule, or :class:`~decpomdp.solver.schedules.Every` with the planner of
    that name (a :class:`~decpomdp.planners.PlannerError` listing the names if there is none)."""
    if algorithm in SCHEDULES:
        return SCHEDULES[algorithm]
    return Every(algorithm, get_planner(algorithm))


@dataclass(frozen=True)
class RestartStart:
    """What restart ``k`` of a solve runs, in words: the planner's ``name``, what it starts from
    and does (``text``), and why its controllers' sizes may differ from ``Settings.nodes``
    (``sizes``; None where the planner says nothing)."""

    name: str
    text: str
    sizes: str | None = None


def describe_restart(model, settings, k: int, ran: str | None = None) -> RestartStart:
    """Restart ``k``'s planner and start in words, by the schedule of ``settings.algorithm``
    (``ran``: the name the restart's run gives, where the planner handed it to another).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m, s = dp.models.dectiger(), dp.Settings(nodes=2)
    >>> [describe_restart(m, s, k).text for k in (0, 2)]
    ['EM from a random Moore controller of 2 nodes, then rounding and greedy sweeps, growing each controller by up to 2 nodes where that helps', 'EM from a random Mealy controller of 1 node']
    """
    name, planner = schedule_for(settings.algorithm).planner_for(model, settings, k)
    if ran is not None and ran != name:
        try:
            name, planner = ran, get_planner(ran)
        except PlannerError:
            name, planner = ran, None
    return RestartStart(name, describe_planner(planner, name, model, settings), sizes_note(planner, model, settings))


def algorithm_names() -> list:
    """Every valid ``Settings.algorithm``: the schedules, then the planners.

    Examples
    --------
    >>> algorithm_names()[:4]
    ['pipeline', 'em', 'improve', 'mealy']
    """
    return sorted(SCHEDULES) + [n for n in planner_names() if n not in SCHEDULES]


def check_algorithm(name) -> str:
    """``name`` if it is a schedule or a planner, else a :class:`~decpomdp.em.SettingsError` listing them."""
    if not isinstance(name, str):
        raise SettingsError(f"algorithm must be a name, got {name!r}")
    if name in SCHEDULES:
        return name
    try:
        get_planner(name)
    except PlannerError as exc:
        raise SettingsError(f"algorithm: {exc}") from None
    return name
