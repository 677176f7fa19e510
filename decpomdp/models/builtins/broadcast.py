"""The multi-access broadcast channel (Hansen, Bernstein & Zilberstein, AAAI
2004; Bernstein, Hansen & Zilberstein, IJCAI 2005), after Ooi & Wornell (1996).

Two agents share one channel.  Each has a buffer holding at most one message;
the state says which buffers are full.  Each step each agent either *sends*
or *waits*.  A message is delivered, for a reward of 1, when exactly one agent
sends and its buffer is full; when both send the messages collide and nothing
is delivered.  New messages arrive at agent 1 with probability 0.9 and at
agent 2 with probability 0.1 per step.  Each agent gets a noisy observation of
whether there was a collision.

Details that MADP's ``broadcastChannel.dpomdp`` fixes and that the papers'
descriptions leave open or state otherwise (this module follows the file):

* The file's comments flag two of its numbers as the converter's own
  assumptions: the start state (both buffers full, ``S11``; "TODO: check the
  start-state") and the observation noise ("I'm now assuming that
  P(Collision | send send) = 0.9 per agent").  So each agent independently
  observes ``Collision`` with probability 0.9 when both sent and 0.1
  otherwise, whatever the state.
* An agent that sends always empties its buffer, also in a collision (the
  colliding messages are lost), and then, like an agent with an empty buffer,
  receives a new message with its arrival probability.  A waiting agent keeps
  a full buffer.  Sending from an empty buffer is allowed and earns nothing.
* The file declares ``discount: 1``; the built-in defaults to 0.9, the
  discount used by the papers' infinite-horizon experiments.

The buffers evolve independently, so the transition table is built as the
product of one rule per agent, and each agent's observation is its own factor
(conditioned on both actions, not on the state).  States are labelled
``S<b1><b2>`` (``b_i = 1``: agent ``i`` holds a message), enumerated ``S00,
S01, S10, S11`` as in the file.
"""

from __future__ import annotations

import itertools

import numpy as np

from ...dbn import Variable
from ..model import DecPOMDP
from ..flat import make_agents, single_state_model

ACTIONS = ("send", "wait")
SEND, WAIT = 0, 1
OBSERVATIONS = ("Collision", "No-Collision")
COLLISION = 0
#: Probability that a new message arrives at agent 1, agent 2 in one step.
ARRIVAL = (0.9, 0.1)
#: Probability that an agent's collision observation is wrong.
OBSERVATION_NOISE = 0.1


def buffer_step(full: int, action: int, arrival: float) -> np.ndarray:
    """``P(b' | b, a)`` for one agent's buffer, as a length-2 vector (empty, full).

    Examples
    --------
    >>> buffer_step(1, WAIT, 0.9).tolist()
    [0.0, 1.0]
    >>> buffer_step(1, SEND, 0.9).tolist()
    [0.09999999999999998, 0.9]
    """
    if full and action == WAIT:
        return np.array([0.0, 1.0])
    return np.array([1.0 - arrival, arrival])


def broadcast_channel(discount: float = 0.9) -> DecPOMDP:
    """The two-agent broadcast channel problem (4 states, 2 actions, 2 observations).

    Parameters
    ----------
    discount : float
        Discount factor (the file says 1; the papers use 0.9).

    Examples
    --------
    >>> m = broadcast_channel()
    >>> m.states[0].labels, m.agents[0].action.labels
    (('S00', 'S01', 'S10', 'S11'), ('send', 'wait'))
    >>> float(m.rewards[0].data[3, SEND, WAIT])  # S11, agent 1 sends alone
    1.0
    """
    agents = make_agents([ACTIONS] * 2, [OBSERVATIONS] * 2)
    buffers = list(itertools.product((0, 1), repeat=2))  # (b1, b2), b1 most significant
    s = Variable("s", [f"S{b1}{b2}" for b1, b2 in buffers])
    acts = [a.action.name for a in agents]
    n = len(buffers)
    T = np.zeros((n, 2, 2, n))
    R = np.zeros((n, 2, 2))
    for i, state in enumerate(buffers):
        for joint in itertools.product((SEND, WAIT), repeat=2):
            per_agent = [buffer_step(state[k], joint[k], ARRIVAL[k]) for k in range(2)]
            T[(i, *joint)] = np.outer(*per_agent).reshape(n)
            senders = [k for k in range(2) if joint[k] == SEND]
            R[(i, *joint)] = 1.0 if len(senders) == 1 and state[senders[0]] else 0.0
    # P(o_k' | a1, a2): a collision happens exactly when both send.
    O = np.zeros((2, 2, 2))
    for joint in itertools.product((SEND, WAIT), repeat=2):
        collided = all(a == SEND for a in joint)
        p_collision = 1.0 - OBSERVATION_NOISE if collided else OBSERVATION_NOISE
        O[joint] = [p_collision, 1.0 - p_collision]
    b0 = np.zeros(n)
    b0[buffers.index((1, 1))] = 1.0
    return single_state_model("broadcast", s, agents, b0, T, R, [(O, acts)] * len(agents), discount)
