"""Exact evaluation of a joint policy: V = R_pi + gamma P_pi V, by the engine the plan chooses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .engines import DenseEngine, EngineError
from .plan import plan
from .scale import discount_of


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


def value_function(model, policy, discount=None, method: str = "auto") -> ValueFunction:
    """The exact value table ``V(s, n_1..n_N)`` of a joint policy and ``V(b0)``.

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
    discount : float, optional
        Overrides the model's discount.
    method : {"auto", "dense", "series"}
        The engines that work on the whole interface (``"auto"``: ``dense``
        up to the dense limit, else ``series``).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> listen = dp.JointPolicy([dp.FSC.deterministic([0], [[0, 0]], 3)] * 2)
    >>> vf = value_function(m, listen)
    >>> vf.inds, round(vf.value, 9)
    (('s', 'n_1', 'n_2'), -20.0)
    """
    gamma = discount_of(model, discount)
    if method == "auto":
        method = "dense" if DenseEngine.assess(model, policy).preferred else "series"
    if method not in ("dense", "series"):
        raise EngineError(f"value_function needs a table over the whole interface: method 'auto', 'dense' or "
                          f"'series', not {method!r}")
    engine = plan(model, policy, method).engine
    table = engine.value_table(policy, gamma)
    net = engine.network
    value = float(np.sum(net.initial_table(net.prior_tables(policy)) * table))
    return ValueFunction(table, net.state_inds, value)


def evaluate(model, policy, discount=None, method: str = "auto", clusters=None) -> float:
    """Expected discounted reward ``V(b0)`` of a joint policy: exact, except where the plan
    takes the factored engine (models whose exact joint is too large; ``plan(...).exact``
    says which), whose value is an approximation (estimate it with :func:`simulate`).

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
    discount : float, optional
        Overrides the model's discount.
    method : str
        ``"auto"`` (the plan's choice, see :func:`decpomdp.inference.plan`) or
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
    gamma = discount_of(model, discount)
    return plan(model, policy, method, clusters).engine.value(policy, gamma)
