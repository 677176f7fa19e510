"""Locality: each reward group on its own sub-network (:mod:`decpomdp.inference.locality`).

The likelihood is the mixture ``L = sum_k w_k L_k`` over reward groups; each
group's messages, counts and value are computed by the engine the plan
chose for its sub-model, and each agent's counts are the sum of its groups'.
"""

from __future__ import annotations

import numpy as np

from ...controllers import JointPolicy
from ..gains import NodeGains
from ..locality import components
from ..scale import reward_ranges, reward_scale
from .base import Assessment, Engine, EStep, GroupPlan, register


class GroupStates:
    """The states of the groups' engines in a run (see :class:`Engine`)."""

    __slots__ = ("states",)

    def __init__(self, states):
        self.states = tuple(states)

    def to_dict(self) -> dict:
        return {"engine": "decomposed",
                "groups": [None if s is None else s.to_dict() for s in self.states]}


@register
class DecomposedEngine(Engine):
    """One engine per reward group, each on the group's sub-network.

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
    group_plans : sequence of Plan
        One per group of :func:`~decpomdp.inference.locality.components`,
        in that order (:meth:`build` has the plan choose them; see
        :func:`decpomdp.inference.plan`).
    """

    name = "decomposed"
    summary = "each reward group on the sub-network that can influence it (ND-POMDP locality)"

    def __init__(self, model, policy, group_plans=()):
        super().__init__(model, policy)
        self.groups = components(model, policy)
        self.plans = tuple(group_plans)
        if len(self.plans) != len(self.groups):
            raise ValueError(f"{len(self.plans)} group plans for {len(self.groups)} reward groups")
        ranges = reward_ranges(model)
        self.rmins = tuple(sum(ranges[k][0] for k in g.rewards) for g in self.groups)

    @classmethod
    def build(cls, model, policy, facts):
        """The engine with each reward group's sub-model planned by ``facts.plan_group``."""
        plans = [facts.plan_group(c.model, c.policy(policy)) for c in components(model, policy)]
        return cls(model, policy, plans)

    @classmethod
    def assess(cls, model, policy) -> Assessment:
        groups = components(model, policy)
        local = [g for g in groups if not g.whole]
        if not local:
            why = ("one reward factor" if len(model.rewards) == 1 else
                   f"each of the {len(model.rewards)} reward factors can be influenced by the whole model")
            return Assessment(True, False, why)
        agents = sorted(len(g.agents) for g in groups)
        span = f"{agents[0]}" if agents[0] == agents[-1] else f"{agents[0]}-{agents[-1]}"
        return Assessment(True, True, f"{len(local)} of {len(groups)} reward groups act on sub-networks of "
                                      f"{span} agents, smaller than the model")

    def _sub_policies(self, policy) -> list:
        cs = policy.controllers
        return [JointPolicy([cs[i] for i in g.agents]) for g in self.groups]

    def e_step(self, policy, scale, state=None) -> EStep:
        counts = tuple({} for _ in range(self.model.n_agents))
        likelihood = 0.0
        states = None if state is None else state.states
        new_states = []
        for k, (g, p, sub) in enumerate(zip(self.groups, self.plans, self._sub_policies(policy))):
            e = p.engine.e_step(sub, scale.part(self.rmins[k]), None if states is None else states[k])
            new_states.append(e.state)
            likelihood += e.likelihood
            for j, per_table in enumerate(e.counts):
                mine = counts[g.agents[j]]
                for name, c in per_table.items():
                    mine[name] = mine[name] + c if name in mine else c
        new_state = None if state is None else GroupStates(new_states)
        return EStep(counts, likelihood, scale.value(likelihood), new_state)

    def node_gains(self, policy, scale, agent: int):
        """The sum over the reward groups that hold ``agent`` of their gains (the likelihood is their mixture)."""
        total = None
        for k, (g, p, sub) in enumerate(zip(self.groups, self.plans, self._sub_policies(policy))):
            if agent not in g.agents:
                continue
            part = p.engine.node_gains(sub, scale.part(self.rmins[k]), g.agents.index(agent))
            total = part if total is None else NodeGains(total.reward + part.reward, total.future + part.future,
                                                         total.start + part.start)
        if total is None:  # the agent influences no reward: every choice is worth nothing
            c = policy.controllers[agent]
            q, a, o = c.pi.shape[0], c.pi.shape[1], c.lam.shape[1]
            total = NodeGains(np.zeros((q, a)), np.zeros((q, a, o, q)), np.zeros(q))
        return total

    def value(self, policy, scale) -> float:
        """The sum of the groups' values, each its sub-model's under the sub-model's own reward
        scale: a value in reward units does not depend on the rescaling, and a group's
        approximate value (the factored engine's) is then the one its sub-model has alone."""
        return sum(p.engine.value(sub, reward_scale(g.model, scale.gamma))
                   for g, p, sub in zip(self.groups, self.plans, self._sub_policies(policy)))

    def group_plans(self) -> tuple:
        model = self.model
        return tuple(GroupPlan(tuple(model.rewards[k].name for k in g.rewards),
                               tuple(model.agents[i].name for i in g.agents), g.states, g.whole, p)
                     for g, p in zip(self.groups, self.plans))

    def start(self):
        states = [p.engine.start() for p in self.plans]
        return None if all(s is None for s in states) else GroupStates(states)

    def restore(self, doc):
        if doc is None or isinstance(doc, GroupStates):
            return doc
        if doc.get("engine") != "decomposed" or len(doc.get("groups", ())) != len(self.plans):
            raise ValueError("not a state of this decomposed engine")
        return GroupStates(p.engine.restore(s) for p, s in zip(self.plans, doc["groups"]))
