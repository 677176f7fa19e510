"""Meeting on a grid (Bernstein, Hansen & Zilberstein, IJCAI 2005), in the
two-observation version of Amato, Bernstein & Zilberstein (MSDM 2006) that
MADP distributes as ``GridSmall.dpomdp`` (the 2 x 2 grid).

Two robots move on an ``n x n`` grid without obstacles and try to be on the
same square as often as possible; they cannot see each other.  Actions are
``up down left right stay``.  A move goes in the intended direction with
probability 0.6 and in each of the other three directions or nowhere with
probability 0.1 each; a move into the boundary leaves the robot where it is.
``stay`` always stays.  The robots move independently.  Each robot senses,
without noise, whether the squares to its left and right are open, which on
the 2 x 2 grid tells it only which column it is in.

Conventions, all taken from the file: square ``c = row * n + col`` with row 0
at the top and column 0 on the left; state ``s = c1 * n**2 + c2`` (robot 1
most significant), labelled ``"0" .. "n**4 - 1"``; the start state has
robot 1 in the top-right corner and robot 2 in the bottom-left corner
(state 6 on the 2 x 2 grid).  The observation labels are the file's 3 x 3
neighbourhood strings (row-major, robot in the centre) with ``y`` at the left
(index 3) and right (index 5) positions that are open squares:
``nnnnnynnn`` in the left column, ``nnnynnnnn`` in the right column.

Differences between the published description and the file (this module
follows the file):

* The papers give a reward of 1 whenever the robots share a square.  The file
  attaches the reward to the *end* state of a step (``R: * : * : s' : *``),
  so the reward table is the probability of meeting after the step,
  ``R(s, a) = sum_{s'} T(s'|s, a) [c1' = c2']``.  A policy's value differs
  from the "reward on the current state" reading by a shift of one step.
* The published problem is defined for the 2 x 2 grid only.  For ``n >= 3``
  this module applies the same rules; interior columns then have both
  neighbours open, a third observation ``nnnynynnn``, so the labels are
  ``(left column, interior, right column)``.

Each robot's observation is its own factor over the next state.
"""

from __future__ import annotations

import numpy as np

from ...dbn import Variable
from ..model import DecPOMDP
from ..flat import make_agents, single_state_model

ACTIONS = ("up", "down", "left", "right", "stay")
STAY = 4
#: (row, col) displacement of each action.
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))
#: Probability that a move goes where intended; each other outcome (three
#: other directions and not moving) has ``(1 - SUCCESS) / 4``.
SUCCESS = 0.6


def cell_transitions(n: int) -> np.ndarray:
    """``M[c, a, c'] = P(c' | c, a)`` for one robot on the ``n x n`` grid.

    Examples
    --------
    >>> M = cell_transitions(2)
    >>> M[0, 1].round(12).tolist()  # down from the top-left square
    [0.3, 0.1, 0.6, 0.0]
    """
    slip = (1.0 - SUCCESS) / 4
    M = np.zeros((n * n, len(ACTIONS), n * n))
    for c in range(n * n):
        row, col = divmod(c, n)
        for a in range(len(ACTIONS)):
            outcomes = [(STAY, 1.0)] if a == STAY else [(d, SUCCESS if d == a else slip) for d in range(len(MOVES))]
            for d, p in outcomes:
                r2, c2 = row + MOVES[d][0], col + MOVES[d][1]
                target = r2 * n + c2 if 0 <= r2 < n and 0 <= c2 < n else c
                M[c, a, target] += p
    return M


def observation_labels(n: int) -> tuple:
    """Labels of the wall-sensing observations: left column, [interior,] right column.

    Examples
    --------
    >>> observation_labels(2)
    ('nnnnnynnn', 'nnnynnnnn')
    >>> observation_labels(3)[1]
    'nnnynynnn'
    """

    def label(left_open: bool, right_open: bool) -> str:
        mask = ["n"] * 9
        mask[3] = "y" if left_open else "n"
        mask[5] = "y" if right_open else "n"
        return "".join(mask)

    interior = () if n == 2 else (label(True, True),)
    return (label(False, True),) + interior + (label(True, False),)


def column_observation(col: int, n: int) -> int:
    """Index (into :func:`observation_labels`) of what a robot in column ``col`` senses.

    Examples
    --------
    >>> [column_observation(c, 2) for c in range(2)], [column_observation(c, 4) for c in range(4)]
    ([0, 1], [0, 1, 1, 2])
    """
    if col == 0:
        return 0
    if col == n - 1:
        return 1 if n == 2 else 2
    return 1


def meeting_grid(n: int = 2, discount: float = 0.9) -> DecPOMDP:
    """Two robots meeting on an ``n x n`` grid (2 x 2 is the published problem).

    Parameters
    ----------
    n : int
        Grid side, at least 2.
    discount : float

    Examples
    --------
    >>> m = meeting_grid()
    >>> m.n_states, m.agents[0].action.labels[:2], m.agents[0].observation.size
    (16, ('up', 'down'), 2)
    >>> meeting_grid(3).n_states, meeting_grid(3).agents[1].observation.size
    (81, 3)
    """
    n = int(n)
    if n < 2:
        raise ValueError(f"meeting_grid: the grid side must be at least 2, got {n}")
    cells = n * n
    obs = observation_labels(n)
    agents = make_agents([ACTIONS] * 2, [obs] * 2)
    s = Variable("s", [str(i) for i in range(cells * cells)])
    M = cell_transitions(n)
    k = len(ACTIONS)
    # T[(c1, c2), a1, a2, (c1', c2')] = M[c1, a1, c1'] M[c2, a2, c2'].
    T = np.einsum("iak,jbl->ijabkl", M, M).reshape(cells * cells, k, k, cells * cells)
    # Reward: probability that the robots share a square after the step.
    R = np.einsum("iak,jbk->ijab", M, M).reshape(cells * cells, k, k)
    O = np.zeros((2, cells * cells, len(obs)))
    for state in range(cells * cells):
        for r, c in enumerate(divmod(state, cells)):
            O[r, state, column_observation(c % n, n)] = 1.0
    b0 = np.zeros(cells * cells)
    b0[(n - 1) * cells + (n - 1) * n] = 1.0  # robot 1 top-right, robot 2 bottom-left
    observations = [(O[r], ["s'"]) for r in range(len(agents))]
    return single_state_model("meeting" if n == 2 else f"meeting-{n}", s, agents, b0, T, R, observations, discount)
