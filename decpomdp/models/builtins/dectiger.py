"""Dec-Tiger (Nair, Tambe, Yokoo, Pynadath & Marsella, IJCAI 2003) and an
N-agent generalisation.

Two doors, a tiger behind one and treasure behind the other.  Each agent
listens or opens a door.  While every agent listens the tiger stays put and
each agent independently hears it on the correct side with probability 0.85;
if anyone opens a door the problem resets (tiger placed uniformly) and every
observation is uninformative (0.5).

Rewards follow the published 2-agent table (and MADP's ``dectiger.dpomdp``):
both listen -2; one opens the tiger door while the other listens -101; both
open the tiger door -50; both open the treasure door +20; one opens the
treasure door while the other listens +9; the two open different doors -100.
This project's N-agent generalisation reduces to that table for N = 2: with
``t`` agents opening the tiger door, ``g`` the treasure door and ``l``
listening, the reward is ``-100 / t - l`` when ``t > 0`` and ``10 g - l``
otherwise.
"""

from __future__ import annotations

import itertools

import numpy as np

from ...dbn import Variable
from ..model import DecPOMDP
from ..flat import make_agents, single_state_model

STATES = ("tiger-left", "tiger-right")
ACTIONS = ("listen", "open-left", "open-right")
OBSERVATIONS = ("hear-left", "hear-right")
HEAR_CORRECTLY = 0.85


def tiger_reward(state: int, actions) -> float:
    """The (generalised) Dec-Tiger reward for joint ``actions`` in ``state``."""
    tiger_door = 1 + state  # tiger-left -> open-left is the tiger door
    treasure_door = 2 - state
    t = sum(a == tiger_door for a in actions)
    g = sum(a == treasure_door for a in actions)
    listening = sum(a == 0 for a in actions)
    return -100.0 / t - listening if t > 0 else 10.0 * g - listening


def dectiger(n_agents: int = 2, discount: float = 0.9) -> DecPOMDP:
    """The Dec-Tiger problem with ``n_agents`` agents (2 is the published one).

    Examples
    --------
    >>> m = dectiger()
    >>> m.n_agents, m.n_states, m.agents[0].action.labels
    (2, 2, ('listen', 'open-left', 'open-right'))
    >>> dectiger(3).rewards[0].shape
    (2, 3, 3, 3)
    """
    if n_agents < 1:
        raise ValueError("Dec-Tiger needs at least one agent")
    agents = make_agents([ACTIONS] * n_agents, [OBSERVATIONS] * n_agents)
    s = Variable("s", STATES)
    acts = [a.action.name for a in agents]
    shape = (2,) + (3,) * n_agents
    T = np.zeros(shape + (2,))
    R = np.zeros(shape)
    obs_if_all_listen = np.array([[HEAR_CORRECTLY, 1 - HEAR_CORRECTLY], [1 - HEAR_CORRECTLY, HEAR_CORRECTLY]])
    O = np.zeros((3,) * n_agents + (2, 2))  # P(o_i' | a.., s')
    for joint in itertools.product(range(3), repeat=n_agents):
        all_listen = all(a == 0 for a in joint)
        O[joint] = obs_if_all_listen if all_listen else 0.5
        for state in range(2):
            T[(state,) + joint] = np.eye(2)[state] if all_listen else 0.5
            R[(state,) + joint] = tiger_reward(state, joint)
    return single_state_model("dectiger" if n_agents == 2 else f"dectiger-{n_agents}", s, agents,
                              np.full(2, 0.5), T, R, [(O, [*acts, "s'"])] * n_agents, discount)
