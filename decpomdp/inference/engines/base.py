"""The engine interface: how a (model, policy structure) is evaluated and its E-step computed.

An engine is compiled for one model and one policy structure (node sizes
and table shapes) and then runs for any policy of that structure.  Every
call takes the policy and the :class:`~decpomdp.inference.RewardScale`
(which carries the discount):

* :meth:`Engine.value` -- the value ``V(b0)``;
* :meth:`Engine.e_step` -- the likelihood and every controller table's
  expected counts (per agent; ties are pooled by the M-step);
* :meth:`Engine.value_function` -- ``V(X)`` over the whole interface, from
  the engines that hold one (:attr:`Engine.gives_value_table`).

An engine that keeps state between the E-steps of a run (a preconditioner,
say) returns it in :attr:`EStep.state` and takes it back on the next call;
the state is opaque to the callers, who only carry it along, write its
``to_dict()`` into checkpoints and give that back to :meth:`Engine.restore`.

Which engine computes a (model, policy) is decided in one place,
:func:`decpomdp.inference.plan`, which builds every engine the same way,
``cls.build(model, policy, facts)`` with the plan's :class:`PlanFacts`
(the caller's clusters, how to plan a reward group's sub-model);
engines register here by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np


class EngineError(ValueError):
    """An unknown engine name, or an engine forced where it does not apply."""


@dataclass(frozen=True)
class Assessment:
    """What an engine makes of a (model, policy).

    ``applies``: it can compute it at all; ``preferred``: the automatic
    choice would take it; ``reason``: why (or why not), in a few words.
    """

    applies: bool
    preferred: bool
    reason: str


@dataclass(frozen=True)
class EStep:
    """The E-step of one policy.

    Attributes
    ----------
    counts : tuple of dict
        Per agent, ``{table name: expected counts}`` shaped like the
        controller's tables; a table without counts (its agent influences
        no reward) is absent.
    likelihood : float
        ``L = sum_k w_k L_k``.
    value : float
        Theorem 1's value, ``V = (span L + Rmin) / (1 - gamma)``.
    state : object
        The engine's state to pass to its next E-step of the same run
        (``None`` for stateless engines).
    """

    counts: tuple
    likelihood: float
    value: float
    state: object = None


@dataclass(frozen=True)
class ValueFunction:
    """``V(X)`` over the interface X = (state variables, controller nodes).

    Attributes
    ----------
    table : numpy.ndarray
        One axis per entry of ``inds``.
    inds : tuple of str
        State variable names, then node variable names (``n_<agent>``).
    value : float
        ``V(b0) = sum_X P(X_0) V(X)``.
    """

    table: np.ndarray
    inds: tuple
    value: float


@dataclass(frozen=True)
class GroupPlan:
    """One reward group of a decomposed plan: its rewards, agents and state
    variables (the model's names), whether its sub-network is the whole
    model, and the :class:`~decpomdp.Plan` of its sub-model."""

    rewards: tuple
    agents: tuple
    states: tuple
    whole: bool
    plan: object


@dataclass(frozen=True)
class PlanFacts:
    """What the plan knows when it builds an engine (:meth:`Engine.build`).

    Attributes
    ----------
    clusters : tuple, "joint" or None
        The caller's clusters for the factored engine (already checked).
    plan_group : callable or None
        ``plan_group(sub_model, sub_policy) -> Plan``: the plan of one
        reward group's sub-model (the automatic choice, without decomposing
        the group again).  A callable, so that the engines need not import
        the plan, which imports them.
    """

    clusters: object = None
    plan_group: Callable | None = None


#: Engines by name, in the order the automatic choice tries them.
ENGINES: dict = {}


class Engine:
    """Base class of the engines (see the module notes).

    Subclasses set :attr:`name` and :attr:`summary`, implement
    :meth:`assess`, :meth:`value` and :meth:`e_step`, and register with
    :func:`register`; one that needs more than the model and the policy to
    be built overrides :meth:`build`.
    """

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    #: Whether :meth:`value` and the E-step's likelihood are exact (to the
    #: linear-solve layer's accuracy) or approximations.
    exact: ClassVar[bool] = True
    #: Whether :meth:`value_function` gives ``V(X)`` over the whole interface.
    gives_value_table: ClassVar[bool] = False
    #: What each of :meth:`sizes`' numbers counts, in words (the plan's report prints them).
    size_meanings: ClassVar[dict] = {}

    def __init__(self, model, policy):
        self.model = model

    @classmethod
    def build(cls, model, policy, facts):
        """The engine for ``model`` and ``policy``'s structure, from what the plan knows
        (``facts``, a ``PlanFacts``); by default ``cls(model, policy)``."""
        return cls(model, policy)

    @classmethod
    def assess(cls, model, policy) -> Assessment:
        """Whether this engine applies to ``model`` with ``policy``'s structure, and why."""
        raise NotImplementedError

    def value(self, policy, scale) -> float:
        """``V(b0)`` of ``policy`` at the discount ``scale.gamma``, in the model's reward units
        (exact unless :attr:`exact` is False)."""
        raise NotImplementedError

    def value_function(self, policy, scale) -> ValueFunction:
        """``V(X)`` of ``policy`` over the whole interface and ``V(b0)``, at the discount ``scale.gamma``.

        Raises
        ------
        EngineError
            For engines that hold no table over the whole interface
            (:attr:`gives_value_table` is False).
        """
        raise EngineError(f"the {self.name} engine gives no value table over the whole interface "
                          "(state variables x controller nodes)")

    def e_step(self, policy, scale, state=None) -> EStep:
        """Messages and expected counts of ``policy`` under the reward scale ``scale``.

        ``state``: what the previous E-step of the same run returned, or
        :meth:`start` for the first; ``None`` for a lone E-step.
        """
        raise NotImplementedError

    def node_gains(self, policy, scale, agent: int):
        """:class:`~decpomdp.inference.gains.NodeGains` of agent ``agent`` (a Moore FSC) against ``policy``."""
        raise NotImplementedError(f"the {self.name} engine computes no node gains")

    def start(self):
        """The state of a new run (``None`` for stateless engines)."""
        return None

    def value_work(self) -> int | None:
        """Entries one application of the value's operator touches (a Krylov solve applies it tens
        of times), for engines that apply it without a matrix; None for the others, whose memory
        bound already keeps a value cheap."""
        return None

    def e_step_seconds(self, gamma: float) -> float | None:
        """A lower bound on the seconds of one E-step at discount ``gamma``, from its planned
        contractions (:func:`work_seconds`); None: not estimated, for engines whose E-steps stay
        cheap where the plan takes them."""
        return None

    def restore(self, doc):
        """A state back from its ``to_dict()`` (a state object is returned as is)."""
        return doc

    def sizes(self) -> dict:
        """Engine-specific sizes for the plan's report (nonzeros, blocks, ...)."""
        return {}

    def describe(self) -> list:
        """Extra lines for the plan's report (the factored engine's clusters, ...)."""
        return []

    def group_plans(self) -> tuple:
        """The reward groups this engine runs apart, each a :class:`GroupPlan`
        (the decomposed engine's; empty for the others)."""
        return ()


#: Index-space entries per second of planned contractions, a fast machine's rate: the E-step
#: estimates are lower bounds, so that only a computation that cannot fit is refused.
ENTRIES_PER_SECOND = 1e9
#: Floating-point operations per second of a dense LU factorisation (BLAS), likewise.
FLOPS = 2e10
#: Seconds of one contraction call besides its entries (Python and numpy overhead), likewise.
CALL_SECONDS = 1e-5


def work_seconds(entries=0, calls=0, flops=0) -> float:
    """A lower bound on the seconds of ``calls`` planned contractions over ``entries`` index-space
    entries and ``flops`` operations of dense linear algebra.

    Examples
    --------
    >>> work_seconds(entries=ENTRIES_PER_SECOND, calls=0) == 1.0
    True
    """
    return entries / ENTRIES_PER_SECOND + calls * CALL_SECONDS + flops / FLOPS


def register(cls):
    """Class decorator: make ``cls`` available under ``cls.name``."""
    ENGINES[cls.name] = cls
    return cls


def interface_sizes(model, policy) -> tuple:
    """``(joint states, joint controller nodes)`` as Python ints (no overflow).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> interface_sizes(m, dp.random_policy(m, nodes=[2, 3], seed=0))
    (2, 6)
    """
    states = 1
    for v in model.states:
        states *= v.size
    nodes = 1
    for c in policy.controllers:
        for n in c.nodes.values():
            nodes *= int(n)
    return states, nodes


def agent_counts(model, owners, counts) -> tuple:
    """Per-agent count dictionaries from ``(agent, table name)`` owners and counts."""
    out = tuple({} for _ in range(model.n_agents))
    for (i, name), count in zip(owners, counts):
        out[i][name] = count
    return out
