"""Hand-written baseline policies, one per scalable family, for large-N values to beat.

Each is a deterministic controller per agent (:meth:`FSC.deterministic`),
written from the family's rules, not planned:

* fire fighting (:func:`firefighting_baseline`): *fight where you see flames*;
* the recycling team (:func:`recycling_team_baseline`): *search while the
  battery is high, recharge when it is low*;
* random factored models (:func:`myopic_policy`): *always take the action
  that pays most at the start*.

:func:`baseline_policy` picks the family's baseline for a model or a model
spec (``"firefighting:10"``).
"""

from __future__ import annotations

import numpy as np

from ..models import DecPOMDP, get
from ..models.builtins.firefighting import ACTIONS as FIRE_ACTIONS
from ..models.builtins.firefighting import OBSERVATIONS as FIRE_OBSERVATIONS
from ..models.builtins.recycling_team import ACTIONS as TEAM_ACTIONS
from ..models.builtins.recycling_team import LEVELS
from ..controllers import FSC, JointPolicy, PolicyError
from .registry import builtin


def _check_labels(model, actions, observations, family: str) -> None:
    for ag in model.agents:
        if ag.action.labels != tuple(actions) or ag.observation.labels != tuple(observations):
            raise PolicyError(f"model {model.name} is not a {family} model: agent {ag.name} has actions "
                              f"{ag.action.labels} and observations {ag.observation.labels}, the {family} "
                              f"baseline needs {tuple(actions)} and {tuple(observations)}")


def firefighting_baseline(model) -> JointPolicy:
    """Fire fighting: *fight at a house where you see flames*.

    Agent ``i`` can go to house ``i`` (``left``) or house ``i + 1``
    (``right``) and then sees whether the house it went to burns.  Its
    controller has a node per house: it starts at its left house, stays at
    the house while it sees flames there and moves to its other house when it
    sees none.

    Parameters
    ----------
    model : DecPOMDP
        A :func:`~decpomdp.models.firefighting` model.

    Examples
    --------
    >>> import decpomdp as dp
    >>> c = firefighting_baseline(dp.models.firefighting(3)).controllers[0]
    >>> c.pi.tolist(), c.lam.argmax(axis=2).tolist()    # node 0: left, node 1: right; [flames, no flames]
    ([[1.0, 0.0], [0.0, 1.0]], [[0, 1], [1, 0]])
    """
    _check_labels(model, FIRE_ACTIONS, FIRE_OBSERVATIONS, "fire fighting")
    left, right = FIRE_ACTIONS.index("left"), FIRE_ACTIONS.index("right")
    flames, none = FIRE_OBSERVATIONS.index("flames"), FIRE_OBSERVATIONS.index("no-flames")
    nxt = np.zeros((2, 2), dtype=int)
    nxt[0, flames], nxt[0, none] = 0, 1   # at the left house: stay while it burns
    nxt[1, flames], nxt[1, none] = 1, 0   # at the right house: likewise
    return JointPolicy([FSC.deterministic([left, right], nxt, len(FIRE_ACTIONS)) for _ in model.agents])


def recycling_team_baseline(model, search: str = "search-small") -> JointPolicy:
    """The recycling team: *search while the battery is high, recharge when it is low*.

    Each robot observes its own battery after every step.  Its controller
    has two nodes: ``search`` (the robot searches, for a small can by
    default) and ``recharge``; it goes to ``search`` after observing a high
    battery and to ``recharge`` after a low one, and starts searching (the
    batteries start high).  No robot looks at the others, so neighbours
    crowd each other and queue at the charger.

    Parameters
    ----------
    model : DecPOMDP
        A :func:`~decpomdp.models.recycling_team` model.
    search : {"search-small", "search-big"}
        What a robot searches for.

    Examples
    --------
    >>> import decpomdp as dp
    >>> c = recycling_team_baseline(dp.models.recycling_team(3)).controllers[0]
    >>> c.pi.argmax(axis=1).tolist(), c.lam.argmax(axis=2).tolist()   # [search-small, recharge]; [high, low]
    ([1, 0], [[0, 1], [0, 1]])
    """
    _check_labels(model, TEAM_ACTIONS, LEVELS, "recycling team")
    if search not in ("search-small", "search-big"):
        raise PolicyError(f"search must be 'search-small' or 'search-big', got {search!r}")
    act = [TEAM_ACTIONS.index(search), TEAM_ACTIONS.index("recharge")]
    high, low = LEVELS.index("high"), LEVELS.index("low")
    nxt = np.zeros((2, 2), dtype=int)
    nxt[:, high], nxt[:, low] = 0, 1
    return JointPolicy([FSC.deterministic(act, nxt, len(TEAM_ACTIONS)) for _ in model.agents])


def initial_marginals(model) -> dict:
    """Each state variable's initial distribution, from a model whose ``b0`` is a product of one factor per variable.

    Raises
    ------
    PolicyError
        An initial factor with parents or over several variables.

    Examples
    --------
    >>> import decpomdp as dp
    >>> initial_marginals(dp.models.recycling_team(2))["b1"].tolist()
    [1.0, 0.0]
    """
    out = {}
    for f in model.initial:
        if len(f.inds) != 1 or tuple(f.children or ()) != f.inds:
            raise PolicyError(f"model {model.name}: initial factor {f.name} over {f.inds} is not one variable's "
                              "marginal distribution")
        out[f.inds[0]] = np.asarray(f.data, dtype=float)
    return out


def myopic_policy(model) -> JointPolicy:
    """Random factored models: *always take the action that pays most at the start*.

    Agent ``i`` always takes the action ``a`` maximising the expected
    immediate reward of the reward factors that involve it, with every state
    variable at its initial distribution and every other agent choosing its
    action uniformly at random:
    ``sum_{R_l over a_i} E_{s ~ b0, a_-i uniform}[R_l | a_i = a]`` (ties: the
    first such action).  A one-node open-loop controller, computed factor by
    factor (cost linear in the number of reward factors; no joint table).

    Parameters
    ----------
    model : DecPOMDP
        Any model whose initial distribution is one factor per state
        variable (:func:`~decpomdp.models.random_coupled`,
        :func:`~decpomdp.models.random_ndpomdp`, ...).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.random_coupled([(0, 1)], seed=0)
    >>> [int(c.pi.argmax()) for c in myopic_policy(m).controllers]
    [1, 1]
    """
    b0 = initial_marginals(model)
    index = {ag.action.name: i for i, ag in enumerate(model.agents)}
    gain = [np.zeros(ag.action.size) for ag in model.agents]
    for f in model.rewards:
        table = np.asarray(f.data, dtype=float)
        for axis in reversed(range(len(f.inds))):  # states: weight by b0; then actions stay
            name = f.inds[axis]
            if name not in index:
                table = np.tensordot(table, b0[name], axes=([axis], [0]))
        actions = [name for name in f.inds if name in index]
        for k, name in enumerate(actions):
            others = tuple(j for j in range(len(actions)) if j != k)
            gain[index[name]] += table.mean(axis=others) if others else table
    return JointPolicy([FSC.deterministic([int(np.argmax(g))], [[0] * ag.observation.size], ag.action.size)
                        for g, ag in zip(gain, model.agents)])


#: Model-name prefixes and the baselines :func:`baseline_policy` gives them.
FAMILIES = (
    ("firefighting-", firefighting_baseline),
    ("recycling-team-", recycling_team_baseline),
    ("random-coupled-", myopic_policy),
    ("random-ndpomdp-", myopic_policy),
)


def baseline_policy(model_or_spec) -> JointPolicy:
    """The hand-written baseline policy of a model's family.

    Parameters
    ----------
    model_or_spec : DecPOMDP or str
        A model built by :func:`~decpomdp.models.firefighting`,
        :func:`~decpomdp.models.recycling_team`,
        :func:`~decpomdp.models.random_coupled` or
        :func:`~decpomdp.models.random_ndpomdp` (recognised by its name), or
        a built-in spec such as ``"firefighting:10"``.

    Returns
    -------
    JointPolicy
        :func:`firefighting_baseline`, :func:`recycling_team_baseline` or
        :func:`myopic_policy`.

    Raises
    ------
    PolicyError
        A model of another family.

    Examples
    --------
    >>> [c.size for c in baseline_policy("recycling-team:4").controllers]
    [2, 2, 2, 2]
    >>> baseline_policy("dectiger")
    Traceback (most recent call last):
    ...
    decpomdp.controllers.controller.PolicyError: no baseline policy for model dectiger; baselines exist for models named firefighting-*, recycling-team-*, random-coupled-*, random-ndpomdp-*
    """
    model = model_or_spec if isinstance(model_or_spec, DecPOMDP) else get(model_or_spec)
    for prefix, build in FAMILIES:
        if model.name.startswith(prefix):
            return build(model)
    raise PolicyError(f"no baseline policy for model {model.name}; baselines exist for models named "
                      + ", ".join(f"{prefix}*" for prefix, _ in FAMILIES))


@builtin("baseline")
def baseline_planner(context) -> JointPolicy:
    """The family's hand-written policy (:func:`baseline_policy`) as a planner: every restart
    returns it, so a solve reports its value beside the planners'.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.get("recycling-team:2"), algorithm="baseline", restarts=1)
    >>> r.runs[0].planner, r.value == dp.evaluate(dp.models.get("recycling-team:2"), r.policy)
    ('baseline', True)
    """
    return baseline_policy(context.model)


baseline_planner.describe = lambda model, settings: "the model family's hand-written policy"
baseline_planner.sizes_note = lambda model, settings: "a hand-written policy has the sizes it is written with"
