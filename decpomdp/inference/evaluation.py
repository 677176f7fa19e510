"""Exact evaluation of a joint policy: V = R_pi + gamma P_pi V, by the engine the plan chooses."""

from __future__ import annotations

from ..controllers import check_policy
from ..models import check_model
from .engines import ValueFunction
from .plan import table_plan, value_plan
from .scale import reward_scale

__all__ = ["ValueFunction", "evaluate", "value_function"]


def value_function(model, policy, discount=None, method: str = "auto") -> ValueFunction:
    """The exact value table ``V(s, n_1..n_N)`` of a joint policy and ``V(b0)``.

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
    discount : float, optional
        Overrides the model's discount.
    method : {"auto", "dense", "series"}
        The engines that give a table over the whole interface (``"auto"``:
        ``dense`` up to the dense limit, else ``series``).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> listen = dp.JointPolicy([dp.FSC.deterministic([0], [[0, 0]], 3)] * 2)
    >>> vf = value_function(m, listen)
    >>> vf.inds, round(vf.value, 9)
    (('s', 'n_1', 'n_2'), -20.0)
    """
    engine = table_plan(model, policy, method).engine
    return engine.value_function(policy, reward_scale(model, discount))


def evaluate(model, policy, discount=None, method: str = "auto", clusters=None) -> float:
    """Expected discounted reward ``V(b0)`` of a joint policy: exact, except where the joint is
    too large for every exact engine (more than
    :data:`~decpomdp.inference.EXACT_VALUE_LIMIT` interface entries, or more than the
    memory holds) and the factored engine's approximation is taken instead
    (:func:`~decpomdp.inference.value_plan`'s ``exact`` says which; estimate it with
    :func:`simulate`).

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
    discount : float, optional
        Overrides the model's discount.
    method : str
        ``"auto"`` (the value's plan, see :func:`~decpomdp.inference.value_plan`) or
        an engine name: ``"sparse"``, ``"decomposed"``, ``"dense"``, ``"series"``,
        ``"factored"``.
    clusters : optional
        The factored engine's clusters (see :func:`decpomdp.inference.plan`).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> listen = dp.JointPolicy([dp.FSC.deterministic([0], [[0, 0]], 3)] * 2)
    >>> round(dp.evaluate(m, listen), 9)
    -20.0
    >>> dp.evaluate(m, listen, method="typo")
    Traceback (most recent call last):
    ...
    decpomdp.inference.engines.base.EngineError: unknown method 'typo'; valid: 'auto', 'decomposed', 'factored', 'sparse', 'dense', 'series'
    """
    check_model(model, "evaluate")
    check_policy(policy, "evaluate")
    return value_plan(model, policy, method, clusters).engine.value(policy, reward_scale(model, discount))
