"""The E-step: messages and expected counts of every controller table, by the plan's engine.

Everything an E-step needs besides the policy's numbers (the engine, its
compiled contractions, sub-networks or sparse chain) depends only on the
model and the policy's structure, so :func:`decpomdp.inference.plan` works
it out once and an iteration only runs it.  Nothing computed from one
policy's numbers is kept for the next, except the engine's own state, which
the caller carries along.
"""

from __future__ import annotations

from ..controllers import check_policy
from ..inference import EStep, reward_scale
from ..inference.plan import EngineChoice
from ..models import check_model


def e_step(model, policy, discount=None, method: str = "auto", state=None, clusters=None) -> EStep:
    """Messages and expected counts of every controller table.

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
    discount : float, optional
        Overrides the model's discount.
    method : str
        ``"auto"`` or an engine name (see :func:`decpomdp.inference.plan`).
    clusters : optional
        The factored engine's clusters, where the plan takes it.
    state : optional
        The engine's state from the previous E-step of a run (see
        :class:`decpomdp.inference.Engine`); ``None`` for a lone E-step.

    Returns
    -------
    EStep
        ``counts[i][table]`` per agent, the likelihood, Theorem 1's value and
        the engine's new state.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> e = e_step(m, pol)
    >>> abs(e.value - dp.evaluate(m, pol)) < 1e-9, sorted(e.counts[0])
    (True, ['lam', 'nu', 'pi'])
    """
    check_model(model, "e_step")
    check_policy(policy, "e_step")
    engine = EngineChoice(method, clusters).plan(model, policy).engine
    return engine.e_step(policy, reward_scale(model, discount), state)
