"""Planners: what runs one restart of a solve.

A planner is any callable ``planner(context)`` returning a policy, a
sequence of policies or a run (:mod:`.base`); the solver runs every one the
same way.  Built in:

* ``em``, ``improve``, ``tied``, ``mealy`` (:mod:`.em_starts`): EM from a random Moore FSC,
  the same polished by improvement sweeps, the same with one controller shared by each class
  of interchangeable agents, EM from a random Mealy controller;
* ``best-response`` (:mod:`.best_response`): EM, then alternating best responses of the agents
  (each against the others held fixed, by enumeration where its choices are few);
* ``looped-trees`` (:mod:`.looped_trees`): every policy tree of a small horizon, shared by
  interchangeable agents, looped back to its root and evaluated exactly;
* ``periodic`` (:mod:`.periodic`): an MBDP search (:mod:`.mbdp`) into a
  periodic controller, with EM and sweeps from it;
* ``point-periodic`` (:mod:`.point_periodic`): a periodic controller by point-based backups of
  one agent's layer at a time, against belief points over (state, the other agents' nodes), so
  its width is not cut by ``width ** agents`` joint trees;
* ``open-loop`` (:mod:`.open_loop`): the best one-node policy, swept and grown;
* ``transfer`` (:mod:`.transfer`): a smaller member of the model's family solved first, its
  controllers cast onto the agents by position, then best responses;
* ``baseline`` (:mod:`.baselines`): a family's hand-written policy.

:mod:`.improve` holds the deterministic improvements they share (sweeps,
growth).  :func:`register_planner` adds one of your own; packages declare
theirs under the ``decpomdp.planners`` entry points (:mod:`.registry`).
"""

from .base import Context, PlannerError, run_planner
from .best_response import BestResponsePlanner, Response, alternate, best_response, respond_run, response_count
from .baselines import baseline_policy, firefighting_baseline, myopic_policy, recycling_team_baseline
from .em_starts import EMPlanner, ImprovePlanner, MealyPlanner, TiedPlanner
from .looped_trees import LoopedTreesPlanner, looped_tree
from .improve import GAIN_TOL, Grower, Improver, grow_run, grown, improve_run, round_policy
from .mbdp import MbdpResult, TreeLayer, mbdp_search, mbdp_start
from .open_loop import OpenLoopPlanner, best_open_loop, best_open_loop_by_groups, max_sum, one_node_policy
from .periodic import PeriodicPlanner
from .point_periodic import PointPeriodicPlanner, PointPeriodicResult, point_periodic_search
from .transfer import TransferPlanner, agent_maps, transferred
from .registry import ENTRY_POINT_GROUP, get_planner, planner_names, register_planner, unregister_planner

__all__ = [
    "BestResponsePlanner",
    "Context",
    "EMPlanner",
    "ENTRY_POINT_GROUP",
    "GAIN_TOL",
    "Grower",
    "ImprovePlanner",
    "Improver",
    "LoopedTreesPlanner",
    "MbdpResult",
    "MealyPlanner",
    "OpenLoopPlanner",
    "PeriodicPlanner",
    "PointPeriodicPlanner",
    "PointPeriodicResult",
    "PlannerError",
    "Response",
    "TiedPlanner",
    "TransferPlanner",
    "TreeLayer",
    "agent_maps",
    "alternate",
    "baseline_policy",
    "best_response",
    "firefighting_baseline",
    "get_planner",
    "grow_run",
    "grown",
    "improve_run",
    "looped_tree",
    "max_sum",
    "mbdp_search",
    "mbdp_start",
    "myopic_policy",
    "one_node_policy",
    "best_open_loop",
    "best_open_loop_by_groups",
    "planner_names",
    "point_periodic_search",
    "recycling_team_baseline",
    "register_planner",
    "respond_run",
    "response_count",
    "transferred",
    "round_policy",
    "run_planner",
    "unregister_planner",
]
