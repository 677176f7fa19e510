"""The open-loop start: the best one-node policy, improved by sweeps, then grown node by node.

Each agent repeating one action is a one-node controller; the best such
joint policy is found by enumerating joint actions (up to
``OPEN_LOOP_ENUMERATION``; beyond, by coordinate ascent), then sweeps
improve it and growth adds nodes up to ``Settings.nodes`` while the value
rises (:func:`~decpomdp.planners.improve.grow_run`).
"""

from __future__ import annotations

import itertools

import numpy as np

from ..controllers import FSC, JointPolicy
from ..inference import reward_scale
from ..inference.plan import EngineChoice
from ..runs import Record, RunResult, StopReason
from .improve import Improver, grow_run, improve_run
from .registry import builtin

#: The open-loop start enumerates every joint action up to this many.
OPEN_LOOP_ENUMERATION = 256


def best_open_loop(model, discount=None, engines="auto") -> tuple:
    """The best one-node (open-loop, each agent repeating one action) policy: ``(policy, value)``;
    every joint action up to ``OPEN_LOOP_ENUMERATION``, beyond that coordinate ascent.

    ``engines`` is the :class:`~decpomdp.inference.plan.EngineChoice` (or a method name) of
    the values compared.

    Examples
    --------
    >>> import decpomdp as dp
    >>> p, v = best_open_loop(dp.models.dectiger())
    >>> round(v, 6), [int(c.pi.argmax()) for c in p.controllers]  # always listen
    (-20.0, [0, 0])
    """
    engines = engines if isinstance(engines, EngineChoice) else EngineChoice(engines)
    actions = [a.action.size for a in model.agents]
    observations = [a.observation.size for a in model.agents]

    def policy_of(joint):
        return JointPolicy([FSC.deterministic([a], [[0] * o], n) for a, o, n in zip(joint, observations, actions)])

    if int(np.prod(actions)) <= OPEN_LOOP_ENUMERATION:
        best = None
        for joint in itertools.product(*(range(n) for n in actions)):
            p = policy_of(joint)
            v = engines.value(model, p, discount)
            if best is None or v > best[1]:
                best = (p, v)
        return best
    p = policy_of([0] * len(actions))
    policy, value, _ = Improver(model, discount, engines).sweep(p)
    return policy, value


@builtin("open-loop")
class OpenLoopPlanner:
    """The best one-node policy, then sweeps, then growth up to ``Settings.nodes`` nodes per agent,
    every change kept only where the value rises.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.get("meeting"), algorithm="open-loop", nodes=3, restarts=1)
    >>> [h.phase for h in r.history][:2], [c.size for c in r.policy.controllers], round(r.value, 2)
    (['open-loop', 'grow'], [3, 3], 6.36)
    """

    name = "open-loop"

    def describe(self, model, settings) -> str:
        """What a restart of this planner starts from and does (the solve's restart lines)."""
        return "the best one-node (open-loop) policy, then greedy sweeps and growth"

    def sizes_note(self, model, settings) -> str | None:
        """Why its controllers' sizes are not ``Settings.nodes``."""
        return "it starts from one node and adds nodes only while the value rises, up to the nodes asked"

    def __call__(self, context) -> RunResult:
        policy, value = best_open_loop(context.model, context.discount, context.engines)
        scale = reward_scale(context.model, context.discount)
        first = Record(0, scale.likelihood(value), value, context.clock.seconds(), 0, 0, "open-loop")
        context.report(first, policy)
        run = RunResult(policy=policy, value=value, likelihood=first.likelihood, history=[first],
                        stopped=StopReason.FINISHED, seed=context.seed, restart=context.restart, planner=self.name)
        if context.late():
            return run
        run = improve_run(context, run)
        if context.late():
            return run
        return grow_run(context, run)

    def __repr__(self) -> str:
        return "OpenLoopPlanner()"
