"""Recycling robots (Amato, Bernstein & Zilberstein, UAI 2007), as in MADP's
``recycling.dpomdp`` (itself extracted from Amato's ``ProblemData3Probs.java``).

Two robots collect cans.  Each robot's battery is *high* or *low*, and each
robot observes its own battery level exactly.  A robot can search for a
small can, search for a big can, or wait and recharge.  A small can earns 2;
a big can earns 5 but only when both robots search for it in the same step
(a robot searching for a big can alone finds nothing).  Searching drains the
battery: from high it stays high with probability 0.7 (small can) or 0.5
(big can); from low the battery runs out with probability 0.2 (small) or 0.3
(big), and then the robot is rescued and put back with a full (high)
battery.  Waiting and recharging always leaves the battery high.  The start
state has both batteries high.

Rewards.  Each rescue costs 10, and in a step in which any robot is rescued
no can counts: with ``k >= 1`` robots rescued the step's reward is ``-10 k``,
otherwise it is the cans' value.  The table is the expectation of that
outcome reward over the battery transition, ``R(s, a) = sum_{s'} T(s'|s,a)
r(s, a, s')``, which reproduces every reward in the file (e.g. both robots
low and searching for the big can: ``0.49 * 5 - 0.42 * 10 - 0.09 * 20 =
-3.55``).

Differences between the published description and the file (this module
follows the file):

* The file's action *labels* are ``searchbig searchlittle waitandrecharge``
  but its numbers give index 0 the behaviour of waiting and recharging and
  index 2 that of searching for the big can (index 1, the small can, agrees).
  The built-in keeps the file's labels and order, so that it equals the file,
  and gives the actions the file's behaviour; :data:`BEHAVIOUR` names what
  each action index really does.
* The file numbers the states ``0..3`` and the observations ``0, 1``: state
  ``2 b1 + b2`` with ``b_i = 0`` for a high and ``1`` for a low battery of
  robot ``i``, and each robot observes its own ``b_i``.
* The reward is given only as the expectation ``R(s, a)`` above; the rescue
  penalty of 10 and the rule that a rescue voids the step's cans are what
  that expectation decomposes into.

The batteries evolve independently (the joint transition table is the product
of one rule per robot) and each robot's observation is its own factor; the
reward couples the robots and is one table over both actions.
"""

from __future__ import annotations

import itertools

import numpy as np

from ...dbn import Variable
from ..model import DecPOMDP
from ..flat import make_agents, single_state_model

#: Action labels and order as in the file (see the module docstring).
ACTIONS = ("searchbig", "searchlittle", "waitandrecharge")
#: What each action index does in the file's dynamics and rewards.
BEHAVIOUR = ("recharge", "search-small", "search-big")
RECHARGE, SMALL, BIG = 0, 1, 2
HIGH, LOW = 0, 1
#: P(battery stays high | high, action) for recharge, small, big.
STAY_HIGH = (1.0, 0.7, 0.5)
#: P(battery runs out, robot rescued | low, action); recharging never fails.
RESCUE = (0.0, 0.2, 0.3)
SMALL_CAN, BIG_CAN, RESCUE_COST = 2.0, 5.0, 10.0


def battery_outcomes(level: int, action: int) -> list:
    """``[(next_level, probability, rescued)]`` for one robot.

    Examples
    --------
    >>> battery_outcomes(LOW, BIG)
    [(0, 0.3, True), (1, 0.7, False)]
    >>> battery_outcomes(LOW, RECHARGE)
    [(0, 1.0, False)]
    """
    if action == RECHARGE:
        return [(HIGH, 1.0, False)]
    if level == HIGH:
        return [(HIGH, STAY_HIGH[action], False), (LOW, 1.0 - STAY_HIGH[action], False)]
    return [(HIGH, RESCUE[action], True), (LOW, 1.0 - RESCUE[action], False)]


def step_reward(actions, rescued) -> float:
    """Reward of one joint outcome: ``-10`` per rescued robot, else the cans found.

    Examples
    --------
    >>> step_reward((BIG, BIG), (False, False)), step_reward((SMALL, BIG), (False, False))
    (5.0, 2.0)
    >>> step_reward((SMALL, SMALL), (False, True))
    -10.0
    """
    if any(rescued):
        return -RESCUE_COST * sum(rescued)
    cans = SMALL_CAN * sum(a == SMALL for a in actions)
    if all(a == BIG for a in actions):
        cans += BIG_CAN
    return cans


def recycling_robots(discount: float = 0.9) -> DecPOMDP:
    """The two-robot recycling problem (4 states, 3 actions, 2 observations).

    Parameters
    ----------
    discount : float

    Examples
    --------
    >>> m = recycling_robots()
    >>> m.agents[0].action.labels
    ('searchbig', 'searchlittle', 'waitandrecharge')
    >>> round(float(m.rewards[0].data[3, BIG, BIG]), 12)  # both low, both search big
    -3.55
    """
    agents = make_agents([ACTIONS] * 2, [("0", "1")] * 2)
    levels = list(itertools.product((HIGH, LOW), repeat=2))  # (b1, b2), robot 1 most significant
    s = Variable("s", [str(i) for i in range(len(levels))])
    n, k = len(levels), len(ACTIONS)
    T = np.zeros((n, k, k, n))
    R = np.zeros((n, k, k))
    for i, state in enumerate(levels):
        for joint in itertools.product(range(k), repeat=2):
            per_robot = [battery_outcomes(state[r], joint[r]) for r in range(2)]
            for outcome in itertools.product(*per_robot):
                nxt = levels.index(tuple(o[0] for o in outcome))
                p = float(np.prod([o[1] for o in outcome]))
                T[(i, *joint, nxt)] += p
                R[(i, *joint)] += p * step_reward(joint, [o[2] for o in outcome])
    # Each robot observes its own battery level in the next state.
    O = np.zeros((2, n, 2))
    for j, state in enumerate(levels):
        for r in range(2):
            O[r, j, state[r]] = 1.0
    b0 = np.zeros(n)
    b0[levels.index((HIGH, HIGH))] = 1.0
    observations = [(O[r], ["s'"]) for r in range(len(agents))]
    return single_state_model("recycling", s, agents, b0, T, R, observations, discount)
