"""A team of recycling robots on a line (or ring) whose batteries interact:
a generalisation of Amato, Bernstein & Zilberstein's two recycling robots
(UAI 2007; :mod:`decpomdp.models.builtins.recycling`) to ``N`` robots.

The story
---------
``N`` robots collect cans along a corridor, robot ``i`` working the stretch
between robots ``i - 1`` and ``i + 1`` (its *neighbours*; on a ring robot
``N`` and robot 1 are neighbours too).  As in the two-robot problem, each
robot's battery is *high* or *low* and each robot observes its own battery
level (exactly, after each step) and nothing else.  A robot can wait and
recharge, search for a small can (worth 2), or search for a big can (worth 5),
which only two neighbours searching for it together in the same step can
carry away.  Searching drains the battery; a robot whose low battery runs out
is rescued by a person, costs 10 and is put back with a full battery.

The robots interact through their transitions and through rescues:

* **Crowding.**  A robot searching next to searching neighbours competes for
  the same cans and searches longer: from a high battery, each searching
  neighbour multiplies the chance that the battery stays high by
  ``1 - crowding``.  (From a low battery the chance of running out is the
  two-robot problem's: a robot low on charge gives up early.)
* **A shared charger.**  Neighbours share the charging sockets between them:
  each neighbour recharging in the same step multiplies the chance that the
  recharge completes (battery high) by ``1 - dock_sharing``; an incomplete
  recharge leaves the battery as it was.
* **Rescues interrupt.**  The person fetching a stranded robot blocks its
  stretch and its neighbours': every can that the rescued robot or a
  neighbour finds in that step is lost.  (In the two-robot problem a rescue
  voids every can: with two robots everyone is a neighbour.)

So every robot's battery depends on its neighbours' actions, and through
their controllers on their batteries, and so on along the corridor: a few
steps back every reward depends on the whole team, and reward-group locality
does not apply (``dp.plan`` passes the decomposed engine over).

Variables and factors
---------------------
* state ``b1 .. bN`` (battery of robot ``i``: ``high``, ``low``); all start
  high;
* agent ``i`` (named ``"i"``): action ``a_i`` in ``recharge``,
  ``search-small``, ``search-big`` (the two-robot problem's behaviours, in the
  order of :data:`decpomdp.models.builtins.recycling.BEHAVIOUR`), observation ``o_i``
  in ``high``, ``low``;
* ``P(b_i' | b_i, a_i, a_j for the neighbours j)``: the rules above with the
  two-robot problem's numbers (:func:`battery_transition`);
* ``P(o_i' | b_i')``: ``o_i' = b_i'``;
* rewards (their expectation over the step's rescues, given the current
  batteries and actions, as the two-robot problem's table is): one factor per
  robot, ``2 [a_i = search-small] P(no rescue among i and its neighbours)
  - 10 P(i is rescued)``, over the batteries and actions of robot ``i`` and
  its neighbours; one factor per pair of neighbours ``(i, j)``, ``5 [a_i =
  a_j = search-big] P(no rescue among i, j and their neighbours)``.  A robot is
  rescued only from a low battery while searching (w.p. 0.2 for a small can,
  0.3 for a big one), so a rescue depends on that robot's battery and action
  alone.

With ``crowding = dock_sharing = 0`` and two robots this is the two-robot
problem exactly (the built-in ``recycling``, with its one state variable
split into two batteries; tested).

Sizes: ``2**N`` joint states, 3 actions and 2 observations per robot; the
largest table is a pair's reward over four robots' batteries and actions
(``2**4 * 3**4 = 1,296`` entries) whatever ``N``, so the declared tables grow
linearly with the number of robots.
"""

from __future__ import annotations

import numbers
import string

import numpy as np

from ...dbn import Factor, Variable
from ..model import Agent, DecPOMDP
from .recycling import BIG, BIG_CAN, HIGH, LOW, RECHARGE, RESCUE, RESCUE_COST, SMALL, SMALL_CAN, STAY_HIGH

#: Action labels, in the order of the two-robot problem's behaviours.
ACTIONS = ("recharge", "search-small", "search-big")
#: Battery levels (state and observation labels).
LEVELS = ("high", "low")


def battery_transition(level: int, action: int, searching_neighbours: int, recharging_neighbours: int,
                       crowding: float = 0.2, dock_sharing: float = 0.5) -> np.ndarray:
    """``P(next level)`` of one robot's battery: ``[P(high), P(low)]``.

    Parameters
    ----------
    level : int                    ``HIGH`` (0) or ``LOW`` (1)
    action : int                   ``RECHARGE`` (0), ``SMALL`` (1) or ``BIG`` (2)
    searching_neighbours : int     neighbours searching (for either can) in this step
    recharging_neighbours : int    neighbours recharging in this step
    crowding, dock_sharing : float see the module notes

    Examples
    --------
    >>> battery_transition(HIGH, SMALL, 0, 0).round(12).tolist()   # the two-robot problem's 0.7
    [0.7, 0.3]
    >>> battery_transition(HIGH, SMALL, 2, 0).round(12).tolist()   # 0.7 * 0.8 * 0.8
    [0.448, 0.552]
    >>> battery_transition(LOW, BIG, 2, 0).tolist()         # rescued (back to high) w.p. 0.3
    [0.3, 0.7]
    >>> battery_transition(LOW, RECHARGE, 0, 1).tolist()    # one neighbour shares the charger
    [0.5, 0.5]
    """
    if action == RECHARGE:
        full = (1.0 - dock_sharing) ** recharging_neighbours
        return np.array([1.0, 0.0]) if level == HIGH else np.array([full, 1.0 - full])
    if level == HIGH:
        stay = STAY_HIGH[action] * (1.0 - crowding) ** searching_neighbours
        return np.array([stay, 1.0 - stay])
    return np.array([RESCUE[action], 1.0 - RESCUE[action]])


def no_rescue() -> np.ndarray:
    """``q[b, a]``: the probability that a robot with battery ``b`` doing ``a`` is not rescued in this step.

    Examples
    --------
    >>> no_rescue().tolist()
    [[1.0, 1.0, 1.0], [1.0, 0.8, 0.7]]
    """
    q = np.ones((len(LEVELS), len(ACTIONS)))
    q[LOW, SMALL], q[LOW, BIG] = 1.0 - RESCUE[SMALL], 1.0 - RESCUE[BIG]
    return q


def neighbours(n_robots: int, ring: bool) -> list:
    """``neighbours(N, ring)[i]``: the sorted 0-based neighbours of robot ``i`` (0-based).

    Examples
    --------
    >>> neighbours(4, False), neighbours(4, True)[0], neighbours(2, True)
    ([[1], [0, 2], [1, 3], [2]], [1, 3], [[1], [0]])
    """
    out = []
    for i in range(n_robots):
        near = {i - 1, i + 1} if not ring else {(i - 1) % n_robots, (i + 1) % n_robots}
        out.append(sorted(j for j in near if 0 <= j < n_robots and j != i))
    return out


def _no_rescue_table(robots) -> np.ndarray:
    """``P(no rescue among robots)`` with axes ``(b_k for k in robots) + (a_k for k in robots)``."""
    q = no_rescue()
    letters = string.ascii_letters
    m = len(robots)
    spec = ",".join(letters[k] + letters[m + k] for k in range(m)) + "->" + letters[: 2 * m]
    return np.einsum(spec, *([q] * m))


def _fraction(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not 0.0 <= float(value) <= 1.0:
        raise ValueError(f"recycling team: {what} must be a number in [0, 1], got {value!r}")
    return float(value)


def recycling_team(n_robots: int = 3, crowding: float = 0.2, dock_sharing: float = 0.5, ring: bool = False,
                   discount: float = 0.9) -> DecPOMDP:
    """``N`` recycling robots on a line (or ring) with crowding, a shared charger and rescues that interrupt.

    Parameters
    ----------
    n_robots : int
        ``N >= 2``.
    crowding : float
        In [0, 1]: each searching neighbour multiplies a searching robot's
        chance of keeping a high battery by ``1 - crowding``.
    dock_sharing : float
        In [0, 1]: each recharging neighbour multiplies the chance that a
        recharge completes by ``1 - dock_sharing``.
    ring : bool
        Robot ``N`` and robot 1 are neighbours too (for ``N >= 3``).
    discount : float

    Returns
    -------
    DecPOMDP
        Agents ``"1" .. "N"``, state variables ``b1 .. bN``, ``N`` robot
        reward factors ``R<i>`` and one ``R<i>-<j>`` per pair of neighbours.

    Raises
    ------
    ValueError
        ``N`` not an integer >= 2, or ``crowding``/``dock_sharing`` outside [0, 1].

    Examples
    --------
    >>> m = recycling_team(3)
    >>> [v.name for v in m.states], m.n_states, m.agents[0].action.labels
    (['b1', 'b2', 'b3'], 8, ('recharge', 'search-small', 'search-big'))
    >>> m.transitions[1].inds
    ('b2', 'a2', 'a1', 'a3', "b2'")
    >>> [f.name for f in m.rewards]
    ['R1', 'R2', 'R3', 'R1-2', 'R2-3']
    >>> round(float(m.rewards[3].data[(1, 1, 1, 2, 2, 0)]), 12)   # 1, 2 low search big; 3 recharges
    2.45
    """
    if isinstance(n_robots, bool) or not isinstance(n_robots, numbers.Integral) or n_robots < 2:
        raise ValueError(f"a recycling team needs an integer number of robots >= 2, got {n_robots!r}")
    n = int(n_robots)
    crowding, dock_sharing = _fraction(crowding, "crowding"), _fraction(dock_sharing, "dock_sharing")
    near = neighbours(n, bool(ring))
    batteries = [Variable(f"b{i + 1}", LEVELS) for i in range(n)]
    agents = [Agent(str(i + 1), Variable(f"a{i + 1}", ACTIONS), Variable(f"o{i + 1}", LEVELS)) for i in range(n)]
    domains = {v.name: v for v in batteries}
    for ag in agents:
        domains[ag.action.name] = ag.action
        domains[ag.observation.name] = ag.observation

    def b(k):
        return batteries[k].name

    def a(k):
        return agents[k].action.name

    initial = [Factor([1.0, 0.0], [v.name], children=[v.name], name=f"b0({v.name})", domains=domains)
               for v in batteries]
    transitions, observations, rewards = [], [], []
    for i in range(n):
        d = len(near[i])
        P = np.zeros((2, 3) + (3,) * d + (2,))
        for pos in np.ndindex(*P.shape[:-1]):
            level, action, others = pos[0], pos[1], pos[2:]
            searching = sum(x != RECHARGE for x in others)
            P[pos] = battery_transition(level, action, searching, d - searching, crowding, dock_sharing)
        transitions.append(Factor(P, [b(i), a(i)] + [a(j) for j in near[i]] + [batteries[i].next],
                                  children=[batteries[i].next], name=f"P({batteries[i].next}|...)", domains=domains))
        observations.append(Factor(np.eye(2), [batteries[i].next, agents[i].observation.next],
                                   children=[agents[i].observation.next], name=f"O{i + 1}", domains=domains))
    q = no_rescue()
    for i in range(n):
        group = sorted({i, *near[i]})
        safe = _no_rescue_table(group)
        m = len(group)
        mine = group.index(i)
        shape = [1] * (2 * m)
        shape[mine], shape[m + mine] = 2, 3
        small = (np.arange(3) == SMALL).astype(float).reshape([3 if k == m + mine else 1 for k in range(2 * m)])
        R = SMALL_CAN * small * safe - RESCUE_COST * (1.0 - q).reshape(shape)
        rewards.append(Factor(R, [b(k) for k in group] + [a(k) for k in group], name=f"R{i + 1}", domains=domains))
    pairs = sorted({tuple(sorted((i, j))) for i in range(n) for j in near[i]})
    for i, j in pairs:
        group = sorted({i, j, *near[i], *near[j]})
        m = len(group)
        both = np.ones([1] * (2 * m))
        for k in (i, j):
            axis = m + group.index(k)
            both = both * (np.arange(3) == BIG).astype(float).reshape([3 if x == axis else 1 for x in range(2 * m)])
        R = BIG_CAN * both * _no_rescue_table(group)
        rewards.append(Factor(R, [b(k) for k in group] + [a(k) for k in group], name=f"R{i + 1}-{j + 1}",
                              domains=domains))
    return DecPOMDP(agents, batteries, initial, transitions, observations, rewards, discount=discount,
                    name=f"recycling-team-{n}{'-ring' if ring and n > 2 else ''}")
