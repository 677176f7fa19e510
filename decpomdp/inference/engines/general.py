"""Engines on the general policy network: any factored model, any controller structure.

:class:`DenseEngine` builds the joint chain over the interface X = (state
variables, controller nodes) as an explicit matrix and solves each system
with one LU factorisation; :class:`SeriesEngine` never forms the matrix and
propagates the compiled message steps instead (the paper's method), for
interfaces too large for a dense matrix.
"""

from __future__ import annotations

import numpy as np

from ...files import check_memory
from ..counts import CountPlans
from ..gains import NetworkGains
from ..linear import VALUE_TOL, DenseSystem, DiscountedSystem
from ..messages import linear_messages, series_messages, series_steps
from ..policy_network import compile_network
from .base import Assessment, Engine, EStep, ValueFunction, agent_counts, interface_sizes, register, work_seconds

#: Interfaces up to this many (state, joint node) entries are solved as dense
#: systems by the automatic choice; larger ones propagate messages.
DENSE_LIMIT = 4096
#: Largest interface a dense matrix is ever built for (8 bytes x this squared:
#: 3.2 GB), even when forced.
DENSE_MAX = 20000


class DenseEngine(Engine):
    """The joint chain as a dense matrix: one LU factorisation per policy for
    the value, alpha^ and beta^; expected counts by reverse-mode gradients.

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.inference.scale import reward_scale
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> engine, scale = DenseEngine(m, pol), reward_scale(m)
    >>> e = engine.e_step(pol, scale)
    >>> abs(e.value - engine.value(pol, scale)) < 1e-9, sorted(e.counts[0])
    (True, ['lam', 'nu', 'pi'])
    >>> engine.value_function(pol, scale).inds
    ('s', 'n_1', 'n_2')
    """

    name = "dense"
    summary = "the joint chain as a dense matrix, one LU factorisation per policy"
    gives_value_table = True

    def __init__(self, model, policy):
        super().__init__(model, policy)
        self.network = compile_network(model, policy)
        self._counts = None
        self._gains: dict = {}
        self.check_memory()

    def _working_entries(self) -> int:
        """Entries held at once by one E-step (matrix, factors, messages, intermediates)."""
        n = self.network.size
        return 3 * n * n + 8 * n + 4 * max(self.network.transition_matrix.largest, self.counts.transition.largest)

    def check_memory(self) -> None:
        """Refuse (:class:`~decpomdp.files.ResourceError`) an engine whose E-steps would not fit."""
        net = self.network
        check_memory(8 * self._working_entries(),
                     f"the {self.name} engine for model {self.model.name} ({net.size:,} interface entries)",
                     "use fewer controller nodes, or an engine that needs less (the plan lists them)")

    @classmethod
    def assess(cls, model, policy) -> Assessment:
        states, nodes = interface_sizes(model, policy)
        size = states * nodes
        if size > DENSE_MAX:
            return Assessment(False, False, f"{size:,} interface entries > {DENSE_MAX:,}: a dense matrix of "
                                            f"{8 * size * size / 2**30:.3g} GiB")
        if size > DENSE_LIMIT:
            return Assessment(True, False, f"{size:,} interface entries > {DENSE_LIMIT:,} (dense limit)")
        return Assessment(True, True, f"{size:,} interface entries <= {DENSE_LIMIT:,}: one LU factorisation")

    @property
    def counts(self) -> CountPlans:
        if self._counts is None:
            self._counts = CountPlans(self.network)
        return self._counts

    def messages(self, policy, scale):
        """The :class:`~decpomdp.inference.messages.Messages` of ``policy``."""
        net = self.network
        return linear_messages(net, net.prior_tables(policy), net.step_tables(policy), scale)

    def _messages(self, priors, tables, scale):
        return linear_messages(self.network, priors, tables, scale)

    def e_step(self, policy, scale, state=None) -> EStep:
        net = self.network
        priors, tables = net.prior_tables(policy), net.step_tables(policy)
        msg = self._messages(priors, tables, scale)
        prior_counts, step_counts = self.counts(priors, tables, msg, scale)
        counts = agent_counts(self.model, net.prior_owners + net.step_owners, prior_counts + step_counts)
        return EStep(counts, msg.likelihood, msg.value, None)

    def node_gains(self, policy, scale, agent: int):
        """:class:`~decpomdp.inference.gains.NodeGains` of a Moore FSC agent against ``policy``."""
        gains = self._gains.get(agent)
        if gains is None:
            gains = self._gains[agent] = NetworkGains(self.network, agent)
        net = self.network
        priors, tables = net.prior_tables(policy), net.step_tables(policy)
        return gains(priors, tables, self._messages(priors, tables, scale), scale)

    def _value_table(self, policy, gamma: float) -> np.ndarray:
        """``V(X)`` over the interface."""
        tables = self.network.step_tables(policy)
        return DenseSystem(self.network, tables, gamma).values(self.network.reward_table(tables), VALUE_TOL)

    def value_function(self, policy, scale) -> ValueFunction:
        net = self.network
        table = self._value_table(policy, scale.gamma)
        value = float(np.sum(net.initial_table(net.prior_tables(policy)) * table))
        return ValueFunction(table, net.state_inds, value)

    def value(self, policy, scale) -> float:
        return self.value_function(policy, scale).value

    def sizes(self) -> dict:
        return {"interface": self.network.size}

    def e_step_seconds(self, gamma: float) -> float:
        """The LU factorisation of the chain's matrix, its assembly and the counts' gradient (about
        three contractions)."""
        n = self.network.size
        return work_seconds(self.network.transition_matrix.cost + 3 * self.counts.transition.cost, 4, 2 * n ** 3 / 3)


class SeriesEngine(DenseEngine):
    """The joint chain never formed: messages propagated step by step with the
    paper's stopping rule, values by a Krylov solve over the compiled step
    (:mod:`decpomdp.inference.linear`).

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.inference.scale import reward_scale
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0); scale = reward_scale(m)
    >>> abs(SeriesEngine(m, pol).value(pol, scale) - DenseEngine(m, pol).value(pol, scale)) < 1e-9
    True
    """

    name = "series"
    summary = "message propagation with the compiled step (no matrix); values by Krylov solves"
    #: The series' truncation (see :func:`~decpomdp.inference.messages.series_messages`).
    tol = 1e-10

    @classmethod
    def assess(cls, model, policy) -> Assessment:
        states, nodes = interface_sizes(model, policy)
        return Assessment(True, True, f"{states * nodes:,} interface entries: propagation, no matrix")

    def value_work(self) -> int:
        """The compiled backup's entries (the Krylov solve's operator)."""
        return self.network.backup.cost

    def _working_entries(self) -> int:
        net = self.network
        largest = max(net.backup.largest, net.forward.largest, self.counts.transition.largest)
        return 16 * net.size + 4 * largest

    def e_step_seconds(self, gamma: float) -> float:
        """The series' steps (one forward and one backward message each, as many as its tail rule
        needs at ``gamma``) and the counts' gradient."""
        steps = series_steps(gamma, self.tol)
        net = self.network
        return work_seconds(steps * (net.forward.cost + net.backup.cost) + 3 * self.counts.transition.cost,
                            2 * steps + 1)

    def messages(self, policy, scale):
        net = self.network
        return series_messages(net, net.prior_tables(policy), net.step_tables(policy), scale, self.tol)

    def _messages(self, priors, tables, scale):
        return series_messages(self.network, priors, tables, scale, self.tol)

    def _value_table(self, policy, gamma: float) -> np.ndarray:
        net = self.network
        tables = net.step_tables(policy)
        def explicit():
            return net.transition_matrix(*tables).reshape(net.size, net.size)

        matrix = explicit if net.size <= DENSE_MAX else None  # the direct fallback
        system = DiscountedSystem(gamma, net.shape, lambda x: net.backup(*tables, x),
                                  lambda x: net.forward(*tables, x), matrix=matrix,
                                  methods=("krylov", "direct", "fixed_point") if matrix else ("krylov", "fixed_point"))
        return system.values(net.reward_table(tables), VALUE_TOL)


register(DenseEngine)
register(SeriesEngine)
