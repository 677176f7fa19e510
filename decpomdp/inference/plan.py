"""The one place that chooses how a (model, policy) is computed: evaluation, E-step and value alike.

:func:`plan` returns a :class:`Plan`: the engine (compiled for the model and
the policy's structure, ready to run), why it was chosen, the sizes that
decided it, and the engines passed over with their reasons.  ``method``
names an engine from :data:`METHODS`; ``"auto"`` tries them in the order
``decomposed``, ``factored``, ``sparse``, ``dense``, ``series`` and takes the
first that applies and is preferred (``factored``, the only approximate
one, is preferred only where the exact joint exceeds its bound).  Forcing an engine that cannot compute the
(model, policy) raises :class:`EngineError` saying why.

Examples
--------
>>> import decpomdp as dp
>>> m = dp.models.dectiger()
>>> print(plan(m, dp.random_policy(m, nodes=2, seed=0)))
engine dense (auto): 8 interface entries <= 4,096: one LU factorisation
  dectiger: 2 joint states x 4 joint nodes = 8 interface entries (a message has one per joint state and joint controller node)
  passed over: decomposed (one reward factor), sparse (kernel density 0.944 > 0.05)
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..controllers import check_policy
from ..files import ResourceError
from ..models import check_model
from ..models.cache import per_model
from .clusters import check_clusters
from .engines import ENGINES, EngineError, PlanFacts, interface_sizes
from .scale import reward_scale

class CostWarning(UserWarning):
    """A computation is estimated to take long (one E-step, say; see :meth:`Plan.e_step_seconds`)."""


#: The automatic choice's order.
AUTO_ORDER = ("decomposed", "factored", "sparse", "dense", "series")
#: Valid ``method`` names.
METHODS = ("auto",) + AUTO_ORDER
#: The automatic choice's order for a reward group's sub-model: a group is not decomposed again.
GROUP_ORDER = tuple(name for name in AUTO_ORDER if name != "decomposed")
#: The order in which :func:`value_plan` looks for an exact engine where the automatic choice is approximate.
EXACT_ORDER = tuple(name for name in GROUP_ORDER if name != "factored")
#: :func:`value_plan` computes a value exactly, where the automatic choice takes the approximate
#: engine, up to this many interface entries (joint states x joint nodes); with
#: :data:`EXACT_VALUE_WORK`, a size limit, not one on seconds, so that which values are exact
#: does not depend on the machine.
EXACT_VALUE_LIMIT = 2 ** 19
#: :func:`value_plan`'s limit on the entries one application of the exact engine's operator touches
#: (:meth:`~decpomdp.inference.Engine.value_work`; a Krylov solve applies it tens of times): one
#: value then takes seconds, where the approximate engine is chosen for E-steps that would take minutes.
EXACT_VALUE_WORK = 7 * 10 ** 7
#: The automatic choice's order for :func:`~decpomdp.value_function`:
#: the engines that give a value table over the whole interface.
TABLE_ORDER = tuple(name for name in AUTO_ORDER if ENGINES[name].gives_value_table)


def check_method(method: str) -> str:
    """``method`` if it names an engine (or ``"auto"``), else a :class:`EngineError` listing the valid ones.

    Examples
    --------
    >>> check_method("typo")
    Traceback (most recent call last):
    ...
    decpomdp.inference.engines.base.EngineError: unknown method 'typo'; valid: 'auto', 'decomposed', 'factored', 'sparse', 'dense', 'series'
    """
    if method not in METHODS:
        raise EngineError(f"unknown method {method!r}; valid: {', '.join(repr(m) for m in METHODS)}")
    return method


@dataclass(frozen=True)
class Plan:
    """How a (model, policy structure) is computed.

    Attributes
    ----------
    engine : Engine
        Compiled and ready: ``plan.engine.value(policy, scale)``,
        ``plan.engine.e_step(policy, scale, state)`` (``scale`` the
        :class:`~decpomdp.inference.RewardScale`, which carries the discount).
    method : str
        What was asked for (``"auto"`` or an engine name).
    reason : str
        Why this engine.
    model_name : str
    joint_states, joint_nodes : int
        The whole model's joint states and the policy's joint controller nodes.
    groups : tuple of GroupPlan
        For the decomposed engine: each reward group and its own plan
        (the engine's :meth:`~decpomdp.inference.Engine.group_plans`).
    passed_over : tuple of (str, str)
        Engines the automatic choice tried first, with why each was not taken.
    sizes : dict
        Engine-specific sizes (kernel nonzeros, reachable state pairs, ...).
    """

    engine: object
    method: str
    reason: str
    model_name: str
    joint_states: int
    joint_nodes: int
    groups: tuple = ()
    passed_over: tuple = ()
    sizes: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The engine's name."""
        return self.engine.name

    @property
    def exact(self) -> bool:
        """Whether the engine's values are exact (False for the factored engine's approximations)."""
        return self.engine.exact and all(g.plan.exact for g in self.groups)

    @property
    def interface(self) -> int:
        """Joint (state, joint node) entries of the whole model."""
        return self.joint_states * self.joint_nodes

    def e_step_seconds(self, gamma: float) -> float | None:
        """A lower bound on the seconds of one E-step at discount ``gamma`` (the engine's, or its
        reward groups' together; see :meth:`~decpomdp.inference.Engine.e_step_seconds`), None
        where the engine does not estimate it.

        Examples
        --------
        >>> import decpomdp as dp
        >>> m = dp.models.dectiger()
        >>> plan(m, dp.random_policy(m, 2, seed=0)).e_step_seconds(0.9) < 0.01
        True
        """
        if self.groups:
            known = [s for s in (g.plan.e_step_seconds(gamma) for g in self.groups) if s is not None]
            return sum(known) if known else None
        return self.engine.e_step_seconds(gamma)

    def lines(self, max_groups: int = 8) -> list:
        """The report, line by line (see :meth:`__str__`)."""
        how = "auto" if self.method == "auto" else "forced"
        out = [f"engine {self.name} ({how}): {self.reason}"]
        out.append(f"  {self.model_name}: {self.joint_states:,} joint states x {self.joint_nodes:,} joint nodes = "
                   f"{self.interface:,} interface entries (a message has one per joint state and joint "
                   "controller node)")
        meanings = self.engine.size_meanings
        out += [f"  {k}: {v:,}" + (f" ({meanings[k]})" if k in meanings else "")
                for k, v in self.sizes.items() if k != "interface"]
        out += self.engine.describe()
        if not self.exact:
            out.append("  its values are approximate; the values a solve reports are decpomdp evaluate's, and "
                       "where those are approximate too the solve adds a Monte Carlo estimate of the best policy")
        if self.groups:
            big = max(self.groups, key=lambda g: (g.plan.interface, g.plan.joint_states)).plan
            out.append(f"  largest group: {big.joint_states:,} joint states x {big.joint_nodes:,} joint nodes "
                       f"= {big.interface:,} interface entries (the largest sub-network a reward factor needs)")
            if len(self.groups) <= max_groups:
                for g in self.groups:
                    p = g.plan
                    out.append(f"  group {','.join(g.rewards)}: agents {','.join(g.agents)}, {p.joint_states:,} joint "
                               f"states ({' x '.join(g.states) or 'no state'}) x {p.joint_nodes:,} joint nodes, "
                               f"engine {p.name}" + (" [whole model]" if g.whole else ""))
            else:
                hist: dict = {}
                for g in self.groups:
                    p = g.plan
                    key = (len(g.agents), p.joint_states, p.joint_nodes, p.name)
                    hist[key] = hist.get(key, 0) + 1
                out.append(f"  {len(self.groups)} groups by (agents, joint states, joint nodes, engine): " + ", ".join(
                    f"{n} x ({a}, {s:,}, {j:,}, {e})" for (a, s, j, e), n in sorted(hist.items())))
        if self.passed_over:
            out.append("  passed over: " + ", ".join(f"{name} ({why})" for name, why in self.passed_over))
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


def _build(name, model, policy, clusters):
    return ENGINES[name].build(model, policy, PlanFacts(clusters, _plan_group))


def _plan_group(model, policy) -> "Plan":
    """The plan of a reward group's sub-model: the automatic choice in :data:`GROUP_ORDER`."""
    return _plan(model, policy, "auto", None, GROUP_ORDER)


def _planned(engine, method, reason, model, states, nodes, passed=()) -> "Plan":
    return Plan(engine, method, reason, model.name, states, nodes, engine.group_plans(), tuple(passed),
                engine.sizes())


@per_model(key=lambda policy, method, clusters=None, order=AUTO_ORDER: (policy.structure, method, clusters, order))
def _plan(model, policy, method, clusters=None, order=AUTO_ORDER) -> Plan:
    """The plan of ``method``: an engine name, or ``"auto"`` for the first engine of ``order``
    that applies, is preferred and can be built."""
    policy.bind(model)  # a policy that does not fit the model fails here, with a PolicyError
    states, nodes = interface_sizes(model, policy)
    if method == "auto":
        passed = []
        for name in order:
            verdict = ENGINES[name].assess(model, policy)
            if verdict.applies and verdict.preferred:
                try:
                    engine = _build(name, model, policy, clusters)
                except (ResourceError, EngineError) as exc:  # it would not fit: the next engine
                    if name == "factored" and clusters is not None:
                        # Clusters given are for the factored engine: never another one instead, silently.
                        raise EngineError(f"the factored engine over the clusters given cannot be built for model "
                                          f"{model.name}: {exc}") from None
                    passed.append((name, str(exc)))
                    continue
                return _planned(engine, "auto", verdict.reason, model, states, nodes, passed)
            if name != "factored":  # the approximate engine is a candidate only past the exact bound
                passed.append((name, verdict.reason))
        raise EngineError(f"no engine applies to model {model.name}: " + "; ".join(f"{n}: {w}" for n, w in passed))
    verdict = ENGINES[method].assess(model, policy)
    if not verdict.applies:
        raise EngineError(f"engine {method!r} does not apply to model {model.name} with this policy: {verdict.reason}")
    try:
        engine = _build(method, model, policy, clusters)
    except ResourceError as exc:
        raise EngineError(f"engine {method!r} does not apply to model {model.name} with this policy: {exc}") from None
    return _planned(engine, method, verdict.reason, model, states, nodes)


def _hashable(clusters):
    if clusters is None or isinstance(clusters, str):
        return clusters
    try:
        return tuple(tuple(c) if not isinstance(c, str) else c for c in clusters)
    except TypeError:
        return clusters


def plan(model, policy, method: str = "auto", clusters=None) -> Plan:
    """How ``model`` with ``policy``'s structure is computed (decided once per structure and method).

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
        Only its structure matters: every policy of the same node sizes and
        table shapes gets the same plan.
    method : str
        ``"auto"`` or an engine name from :data:`METHODS`.
    clusters : sequence of sequence of str, "joint" or None
        The factored engine's clusters, where it is chosen
        (:func:`~decpomdp.inference.clusters.check_clusters`); default one per
        state variable with the nodes of the agents acting on it.

    Raises
    ------
    EngineError
        An unknown method, or a forced engine that does not apply (the
        message says why).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> p = plan(m, dp.random_policy(m, nodes=2, seed=0), method="series")
    >>> p.name, p.interface
    ('series', 8)
    """
    check_model(model, "plan")
    check_policy(policy, "plan")
    check_method(method)
    if clusters is not None:  # wrong names fail here, whichever engine is chosen
        check_clusters(model, policy, clusters)
    return _plan(model, policy, method, _hashable(clusters))


def value_plan(model, policy, method: str = "auto", clusters=None) -> Plan:
    """The plan of one value of ``policy`` (:func:`~decpomdp.evaluate`'s and the values a solve
    reports): :func:`plan`'s, except that where the automatic choice takes the approximate
    (factored) engine and the interface has at most :data:`EXACT_VALUE_LIMIT` entries, the first
    exact engine (sparse, dense, series, in that order) that applies and fits (within :data:`EXACT_VALUE_WORK`)
    computes it instead.  E-steps keep
    :func:`plan`'s engine: they run every iteration, a value once.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.get("firefighting:3")
    >>> pol = dp.random_policy(m, 10, seed=0)  # 81 states x 10 ** 3 joint nodes
    >>> plan(m, pol).name, value_plan(m, pol).name, value_plan(m, pol).exact
    ('factored', 'series', True)
    """
    chosen = plan(model, policy, method, clusters)
    if method != "auto" or chosen.exact or chosen.interface > EXACT_VALUE_LIMIT:
        return chosen
    try:
        exact = _plan(model, policy, "auto", None, EXACT_ORDER)
    except EngineError:  # none fits the memory: the approximate value it is
        return chosen
    work = exact.engine.value_work()
    return exact if exact.exact and (work is None or work <= EXACT_VALUE_WORK) else chosen


def table_plan(model, policy, method: str = "auto") -> Plan:
    """The plan of an engine that gives a value table over the whole interface
    (``"auto"``: the first of :data:`TABLE_ORDER` that applies and is preferred).

    Raises
    ------
    EngineError
        A method that names no such engine.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> table_plan(m, dp.random_policy(m, nodes=2, seed=0)).name
    'dense'
    """
    check_model(model, "value_function")
    check_policy(policy, "value_function")
    if method != "auto" and method not in TABLE_ORDER:
        valid = [repr(m) for m in ("auto",) + TABLE_ORDER]
        raise EngineError(f"value_function needs a table over the whole interface: method "
                          f"{', '.join(valid[:-1])} or {valid[-1]}, not {method!r}")
    if method != "auto":
        return plan(model, policy, method)
    return _plan(model, policy, "auto", None, TABLE_ORDER)


@dataclass(frozen=True)
class EngineChoice:
    """The engine a caller asked for: ``method`` and the factored engine's ``clusters``.

    A solve carries one to every evaluation it makes (EM, sweeps, growth,
    the periodic and open-loop starts, the final value), so the user's
    clusters are never replaced by the defaults on the way.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> choice = EngineChoice("series")
    >>> choice.plan(m, pol).name, abs(choice.value(m, pol) - dp.evaluate(m, pol)) < 1e-9
    ('series', True)
    >>> choice.reported().method
    'auto'
    """

    method: str = "auto"
    clusters: object = None
    #: Whether this choice is for reported values (:func:`value_plan`) rather than E-steps.
    values: bool = False

    def __post_init__(self):
        check_method(self.method)
        object.__setattr__(self, "clusters", _hashable(self.clusters))

    def plan(self, model, policy) -> Plan:
        """:func:`plan` of ``policy`` with this choice (:func:`value_plan` for reported values)."""
        return (value_plan if self.values else plan)(model, policy, self.method, self.clusters)

    def value(self, model, policy, discount=None) -> float:
        """``V(b0)`` of ``policy`` by this choice's engine (exact unless it is the factored one)."""
        return self.plan(model, policy).engine.value(policy, reward_scale(model, discount))

    def reported(self) -> "EngineChoice":
        """The choice of the values a solve reports: :func:`decpomdp.evaluate`'s (:func:`value_plan`:
        exact wherever an exact engine fits), with these clusters where it takes the factored one
        (``decpomdp evaluate --clusters`` repeats them)."""
        return EngineChoice("auto", self.clusters, values=True)
