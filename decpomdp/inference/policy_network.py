"""A model and a policy's structure compiled into reusable contractions.

The Markov chain the algorithms work on has the *interface* X = (state
variables, controller node variables).  One step of it is the product of the
model's transition and observation factors and the policy's step factors, with
actions and observations summed out.  :class:`PolicyNetwork` plans every
contraction over that step once (per model and policy structure), so
evaluation, messages and EM iterations only execute plans.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ..dbn import Contraction, Slot, align, is_next, next_name
from ..models.cache import per_model


@per_model(key=lambda policy: policy.structure)
def compile_network(model, policy) -> "PolicyNetwork":
    """The :class:`PolicyNetwork` of ``model`` for ``policy``'s structure (built once).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> a, b = dp.random_policy(m, nodes=2, seed=0), dp.random_policy(m, nodes=2, seed=1)
    >>> compile_network(m, a) is compile_network(m, b)
    True
    """
    return PolicyNetwork(model, policy)


class PolicyNetwork:
    """Compiled contractions for one model and one policy structure.

    Attributes
    ----------
    state_inds : tuple of str
        The interface X: model state variables, then controller nodes.
    next_inds : tuple of str
        X in the next slice.
    shape : tuple of int
        Sizes of X.
    prior_owners, step_owners : tuple of (int, str)
        For each prior / step slot: the agent and the name of the
        controller table that fills it (:meth:`prior_tables`, :meth:`step_tables`).
    """

    def __init__(self, model, policy):
        bound = policy.bind(model)
        self.model = model
        self.prior_slots = [Slot(f.inds, f.shape, "prior") for f in bound.prior]
        self.step_slots = [Slot(f.inds, f.shape, "step") for f in bound.step]
        self.prior_owners = tuple((i, name) for i, name, part in bound.owners if part == "prior")
        self.step_owners = tuple((i, name) for i, name, part in bound.owners if part == "step")
        nodes = [v.name for v in bound.nodes]
        self.state_inds = tuple(v.name for v in model.states) + tuple(nodes)
        self.next_inds = tuple(next_name(i) for i in self.state_inds)
        sizes = {v.name: v.size for v in model.states}
        sizes.update({v.name: v.size for v in bound.nodes})
        self.shape = tuple(sizes[i] for i in self.state_inds)
        self.size = int(np.prod(self.shape))
        # Current-slice policy factors (those choosing actions): the only ones
        # the reward at a slice depends on.
        self.step_children = [f.children for f in bound.step]
        self.current_step = [k for k, f in enumerate(bound.step) if not any(is_next(i) for i in f.inds)]
        for f in bound.step:
            for ind in f.inds:
                if not is_next(ind) and ind not in self.state_inds and all(
                    ind not in g.children for g in bound.step
                ):
                    raise ValueError(f"policy factor {f.name}: parent {ind!r} is defined nowhere in the step")

    # -- the policy's tables, in slot order ----------------------------------------------
    def prior_tables(self, policy) -> list:
        """The arrays filling the prior slots, taken from ``policy``'s controllers."""
        cs = policy.controllers
        return [cs[i].prior[name].data for i, name in self.prior_owners]

    def step_tables(self, policy) -> list:
        """The arrays filling the step slots, taken from ``policy``'s controllers."""
        cs = policy.controllers
        return [cs[i].step[name].data for i, name in self.step_owners]

    # -- building blocks ----------------------------------------------------------
    def _model_step(self):
        return list(self.model.transitions) + list(self.model.observations)

    def reward_factors_for(self, reward) -> list:
        """Indices (into the step factors) of the current-slice policy factors
        needed to marginalise the actions in ``reward``'s scope."""
        needed = {i for i in reward.inds if i not in self.state_inds}
        chosen: list = []
        changed = True
        while changed:
            changed = False
            for k in self.current_step:
                slot = self.step_slots[k]
                children = set(self.step_children[k])
                if k not in chosen and children & needed:
                    chosen.append(k)
                    needed |= {i for i in slot.inds if i not in self.state_inds and i not in children}
                    changed = True
        return sorted(chosen)

    # -- contractions ---------------------------------------------------------------
    @cached_property
    def backup(self) -> Contraction:
        """``(P V)(X) = sum_{X'} P(X'|X) V(X')``; call with step tables, then V."""
        return Contraction(
            self._model_step() + self.step_slots + [Slot(self.next_inds, self.shape, "V'")], self.state_inds
        )

    @cached_property
    def forward(self) -> Contraction:
        """``alpha'(X') = sum_X alpha(X) P(X'|X)``; call with step tables, then alpha."""
        return Contraction(
            self._model_step() + self.step_slots + [Slot(self.state_inds, self.shape, "alpha")], self.next_inds
        )

    @cached_property
    def transition_matrix(self) -> Contraction:
        """``P(X'|X)`` as a table over ``X + X'``; call with step tables."""
        return Contraction(self._model_step() + self.step_slots, self.state_inds + self.next_inds)

    @cached_property
    def initial(self) -> Contraction:
        """``P(X_0)``: the model's b0 times the controllers' initial node tables."""
        return Contraction(list(self.model.initial) + self.prior_slots, self.state_inds)

    @cached_property
    def rewards(self) -> list:
        """Per reward factor: ``(contraction, step-factor indices, output indices)``.

        The contraction gives ``sum_a pi(a|X) R_k`` over the interface
        variables it depends on (in interface order).
        """
        out = []
        for r in self.model.rewards:
            ks = self.reward_factors_for(r)
            inds = set(r.inds)
            for k in ks:
                inds |= set(self.step_slots[k].inds)
            output = tuple(i for i in self.state_inds if i in inds)
            out.append((Contraction([r] + [self.step_slots[k] for k in ks], output), ks, output))
        return out

    @cached_property
    def _reward_views(self) -> list:
        """Per reward factor: its contraction, step-factor indices and the
        broadcastable shape of its output on the interface."""
        return [(c, ks, tuple(n if i in output else 1 for i, n in zip(self.state_inds, self.shape)))
                for c, ks, output in self.rewards]

    # -- evaluations -------------------------------------------------------------------
    def reward_components(self, tables) -> list:
        """``[(table, inds)]``: each reward factor with actions marginalised by
        the policy (``tables`` in step-slot order)."""
        return [(c(*[tables[k] for k in ks]), output) for c, ks, output in self.rewards]

    def reward_table(self, tables) -> np.ndarray:
        """``R_pi(X) = sum_k sum_a pi(a|X) R_k`` over the whole interface (``tables`` in step-slot order)."""
        total = np.zeros(self.shape)
        for c, ks, view in self._reward_views:
            total += c(*[tables[k] for k in ks]).reshape(view)
        return total

    def reward_table_by_components(self, tables) -> np.ndarray:
        """:meth:`reward_table` summed from :meth:`reward_components` (the reference)."""
        total = np.zeros(self.shape)
        for table, inds in self.reward_components(tables):
            total = total + align(table, inds, self.state_inds)
        return total

    def initial_table(self, priors) -> np.ndarray:
        """``P(X_0)`` (``priors`` in prior-slot order)."""
        return self.initial(*priors)
