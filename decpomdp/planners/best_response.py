"""Best responses: one agent's controller improved against the others held fixed, and
alternating best responses (JESP's scheme, Nair et al. 2003, with controllers in place of trees).

With the other agents' controllers fixed, an agent faces a POMDP; its best response among
deterministic Moore FSCs of its size is searched

* by enumeration, where its choices are few (:data:`RESPONSE_BUDGET`): every start node, action
  per node and successor per node and observation, up to the renaming of nodes (the start node
  is node 0), each evaluated by the solve's engine;
* otherwise by local search: greedy node updates against the gains of
  :mod:`decpomdp.inference.gains` (on every engine, the factored one included, where the values
  are its approximation), and where they stall every choice of one node at a time (its action and
  successors, then the start node), until no one node's change raises the value.

:func:`alternate` runs best responses agent after agent until none improves; the
``best-response`` planner runs it after EM's restart.  A change is kept only where the value
rises, so no agent's response lowers the joint value.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from dataclasses import dataclass

import numpy as np

from ..controllers import FSC
from ..inference.plan import EngineChoice
from ..runs import Clock, RunResult, StopReason
from .em_starts import ImprovePlanner, _named, em_run, growth_text
from .improve import GAIN_TOL, Grower, Improver, _counts, _Recorder, continued, growth_rounds, polished
from .registry import builtin

#: The most deterministic controllers :func:`best_response` enumerates for one agent (beyond
#: them it takes greedy node updates).
RESPONSE_BUDGET = 2000


def response_count(size: int, n_actions: int, n_observations: int) -> int:
    """How many deterministic Moore FSCs of ``size`` nodes there are up to the renaming of nodes
    that puts the start at node 0: ``(A * size ** O) ** size``.

    Examples
    --------
    >>> response_count(2, 3, 2)  # Dec-Tiger, two nodes
    144
    """
    return (n_actions * size ** n_observations) ** size


def deterministic_controllers(size: int, n_actions: int, n_observations: int):
    """Every deterministic Moore FSC of ``size`` nodes that starts at node 0 (see :func:`response_count`).

    Examples
    --------
    >>> cs = list(deterministic_controllers(1, 3, 2))
    >>> len(cs), [int(c.pi[0].argmax()) for c in cs]
    (3, [0, 1, 2])
    """
    node_choices = list(itertools.product(range(n_actions), itertools.product(range(size), repeat=n_observations)))
    for choice in itertools.product(node_choices, repeat=size):
        yield FSC.deterministic([a for a, _ in choice], [list(s) for _, s in choice], n_actions=n_actions)


@dataclass(frozen=True)
class Response:
    """A best response: the joint ``policy`` with the agent's new controller, its ``value``, whether
    it was found by enumeration (``exhaustive``) and how many policies were evaluated."""

    policy: object
    value: float
    exhaustive: bool
    evaluated: int


def best_response(model, policy, agent: int, *, discount=None, engines="auto", value=None,
                  budget: int = RESPONSE_BUDGET, clock=None) -> Response:
    """Agent ``agent``'s best deterministic Moore FSC of its size against the others' controllers.

    By enumeration where :func:`response_count` is at most ``budget``, otherwise by local search
    (the gains' greedy updates, then every choice of one node at a time, where a node has at most
    ``budget`` choices) until no one node's change raises the value (see the module notes).  The result is ``policy`` itself
    unless a response raises ``value`` (the policy's value, computed if None).  Where the agent's
    controller is shared by other agents (tied), the response replaces it for all of them.

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
    agent : int
    discount : float, optional
    engines : EngineChoice or str
        The engine of every value (a method name: its default clusters).
    value : float, optional
    budget : int
    clock : Clock, optional
        Past its deadline no further candidate is tried; the best so far is returned.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); listen = dp.FSC.deterministic([0], [[0, 0]], n_actions=3)
    >>> r = best_response(m, dp.JointPolicy([listen, listen]), 0)
    >>> r.exhaustive, r.evaluated, round(r.value, 4), round(dp.evaluate(m, dp.JointPolicy([listen, listen])), 4)
    (True, 4, -20.0, -20.0)
    """
    if not 0 <= agent < model.n_agents:
        raise ValueError(f"agent must be one of 0..{model.n_agents - 1}, got {agent!r}")
    engines = engines if isinstance(engines, EngineChoice) else EngineChoice(engines)
    improver = Improver(model, discount, engines, clock=clock)
    value = improver.value(policy) if value is None else value
    c = policy.controllers[agent]
    if not isinstance(c, FSC):
        return Response(policy, value, False, improver.evaluations)
    a = model.agents[agent]
    count = response_count(c.size, a.action.size, a.observation.size)
    if count > budget:
        while not improver.late():
            policy, value, changed = improver.improve_agent(policy, agent, value)
            if not changed:  # the gains' choices are one step deep: try every choice of each node
                policy, value, changed = _node_search(improver, policy, agent, value, budget)
            if not changed:
                break
        return Response(policy, value, False, improver.evaluations)
    best, best_value = policy, value
    for candidate in deterministic_controllers(c.size, a.action.size, a.observation.size):
        if improver.late():
            break
        joint = policy.replace({id(c): candidate})
        v = improver.value(joint)
        if v > best_value + GAIN_TOL * max(1.0, abs(best_value)):
            best, best_value = joint, v
    return Response(best, best_value, not improver.late(), improver.evaluations)


def _node_search(improver, policy, agent: int, value: float, budget: int) -> tuple:
    """Every deterministic choice of one node at a time (action and successors), then every start
    node, each kept where it raises the value: ``(policy, value, changed)``.  Nodes with more than
    ``budget`` choices are left to the gains."""
    a = improver.model.agents[agent]
    n_actions, size = a.action.size, policy.controllers[agent].size
    choices = n_actions * size ** a.observation.size
    changed = False
    current = policy.controllers[agent]
    actions, successors = current.pi.argmax(axis=1), current.lam.argmax(axis=2)
    start = int(current.nu.argmax())
    deterministic = _is_deterministic(current)

    def trial(acts, succs, first):
        nonlocal policy, value, changed, current
        new = FSC.deterministic(acts, succs, n_actions, first)
        candidate = policy.replace({id(current): new})
        v = improver.value(candidate)
        if v > value + GAIN_TOL * max(1.0, abs(value)):
            policy, value, changed, current = candidate, v, True, new
            return True
        return False

    if choices <= budget:
        for q in range(size):
            for act, succ in itertools.product(range(n_actions), itertools.product(range(size),
                                                                                   repeat=a.observation.size)):
                if improver.late():
                    return policy, value, changed
                if deterministic and act == actions[q] and tuple(successors[q]) == succ:
                    continue
                acts, succs = actions.copy(), successors.copy()
                acts[q], succs[q] = act, succ
                if trial(acts, succs, start):
                    actions, successors, deterministic = acts, succs, True
    for first in range(size):
        if improver.late() or (deterministic and first == start):
            continue
        if trial(actions, successors, first):
            start, deterministic = first, True
    return policy, value, changed


def _is_deterministic(c: FSC) -> bool:
    return all(np.all((t == 0) | (t == 1)) for t in (c.nu, c.pi, c.lam))


def alternate(model, policy, *, discount=None, engines="auto", value=None, budget: int = RESPONSE_BUDGET,
              clock=None, max_rounds: int = 50, callback=None, counter=None) -> tuple:
    """Best responses agent after agent (each class of tied agents once) until a whole round
    improves none: ``(policy, value, rounds)``.  ``callback(policy, value)`` after every improving
    response; returning True stops.  ``counter``: an object whose ``evaluations`` the responses'
    evaluations are added to (an :class:`~decpomdp.planners.Improver`'s, for the run's records).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); listen = dp.FSC.deterministic([0], [[0, 0]], n_actions=3)
    >>> p, v, rounds = alternate(m, dp.JointPolicy([listen, listen]))
    >>> round(v, 4), rounds  # one node: listening is each agent's best response to listening
    (-20.0, 1)
    """
    engines = engines if isinstance(engines, EngineChoice) else EngineChoice(engines)
    value = engines.value(model, policy, discount) if value is None else value
    for rounds in range(1, max_rounds + 1):
        improved, seen = False, set()
        for agent in range(model.n_agents):
            c = policy.controllers[agent]
            if id(c) in seen:
                continue
            seen.add(id(c))
            r = best_response(model, policy, agent, discount=discount, engines=engines, value=value, budget=budget,
                              clock=clock)
            if counter is not None:
                counter.evaluations += r.evaluated
            if r.policy is not policy:
                policy, value, improved = r.policy, r.value, True
                if callback is not None and callback(policy, value):
                    return policy, value, rounds
            if clock is not None and clock.late():
                return policy, value, rounds
        if not improved:
            return policy, value, rounds
    return policy, value, max_rounds


def respond_run(context, run: RunResult, grow: int = 0) -> RunResult:
    """``run`` continued by rounding (phase ``"polish"``) and alternating best responses
    (``"response"``), then, while the value rises, growth (``"grow"``: one more node for an agent,
    :meth:`~decpomdp.planners.Grower.grow`, up to ``grow`` more than it had) and responses again;
    each improvement a record reported through ``context``; never worse than ``run``.

    Examples
    --------
    >>> import numpy as np, decpomdp as dp
    >>> from decpomdp.em import run_em
    >>> from decpomdp.planners import Context
    >>> m = dp.models.dectiger(); ctx = Context(m, dp.Settings(nodes=2, max_iter=30), 0, np.random.SeedSequence(0))
    >>> run = run_em(m, dp.random_policy(m, 2, seed=1), ctx.settings)
    >>> r = respond_run(ctx, run)
    >>> r.value >= run.value, {h.phase for h in r.history} - {"em"} <= {"polish", "response"}
    (True, True)
    """
    grower = Grower(context.model, context.discount, context.engines, clock=context.clock)
    record = _Recorder(context, run.history, *_counts(run), grower)  # its E-steps count every evaluation
    policy, value = polished(run, grower, record)

    def on_response(p, v):
        record(p, v, "response")
        return context.late()

    def respond(p, v):
        return alternate(context.model, p, discount=context.discount, engines=context.engines, value=v,
                         clock=context.clock, callback=on_response, counter=grower)[:2]

    if not context.late():
        policy, value = respond(policy, value)
    if grow:  # growth once the responses stall: one more node where it raises the value, responses again
        policy, value = growth_rounds(grower, policy, value, [c.size + grow for c in policy.controllers], record,
                                      respond)
    return continued(context, run, policy, record, context.late())


@builtin("best-response")
@dataclass(frozen=True)
class BestResponsePlanner(ImprovePlanner):
    """EM's restart (:class:`~decpomdp.planners.EMPlanner`), then alternating best responses
    (:func:`alternate`): each agent's controller replaced by its best deterministic one against
    the others, by enumeration where its choices are few and by local search elsewhere, until no
    agent improves; then growth by up to ``grow`` nodes per agent (:func:`respond_run`).  Under a
    time limit, the restart takes at most ``share`` of the time left (1: all of it; less leaves
    time to the restarts after it), and EM's iterations stop at ``em_share`` of that (1: EM's run
    is plain EM's).

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), algorithm="best-response", nodes=2, restarts=1, max_iter=30)
    >>> r.runs[0].planner, r.value >= r.runs[0].history[0].value
    ('best-response', True)
    """

    em_share: float = 1.0
    share: float = 1.0
    name = "best-response"

    def __post_init__(self):
        super().__post_init__()
        for name in ("em_share", "share"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and 0.0 < value <= 1.0):
                raise ValueError(f"best-response planner: {name} must be a number in (0, 1], got {value!r}")

    def describe(self, model, settings) -> str:
        text = super(ImprovePlanner, self).describe(model, settings) + \
            ", then rounding and alternating best responses of the agents" + growth_text(self.grow)
        if self.share < 1.0:
            text += f" (under a time limit, in at most {self.share:.0%} of the time left)"
        return text

    def __call__(self, context) -> RunResult:
        start = self.start(context)
        # Under a time limit the restart takes its share of the time left, EM its share of that.
        context = _shared(context, self.share)
        em_context = _shared(context, self.em_share)
        run = em_run(em_context, start)
        if not run.interrupted and not context.late():
            run = respond_run(context, run, self.grow)
            if run.stopped == StopReason.TIME_LIMIT and not context.late():  # EM's share ended, not the solve
                run = dataclasses.replace(run, stopped=StopReason.FINISHED)
        return _named(run, self.name)


def _shared(context, share: float):
    """``context`` with a deadline ``share`` of its time left from now (itself without a time limit
    or with all of it)."""
    if context.deadline is None or share >= 1.0:
        return context
    now = time.perf_counter()
    return dataclasses.replace(context, clock=Clock(context.clock.start, now + share * max(context.deadline - now, 0.0)))


def enumeration_size(model, sizes) -> int:
    """The deterministic controllers :func:`best_response` would enumerate per agent, summed
    (the agents' ``sizes`` given): what one round of :func:`alternate` evaluates at most.

    Examples
    --------
    >>> import decpomdp as dp
    >>> enumeration_size(dp.models.dectiger(), [2, 2])
    288
    """
    return sum(response_count(q, a.action.size, a.observation.size) for q, a in zip(sizes, model.agents))


__all__ = ["RESPONSE_BUDGET", "BestResponsePlanner", "Response", "alternate", "best_response",
           "deterministic_controllers", "enumeration_size", "respond_run", "response_count"]
