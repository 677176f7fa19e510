"""Builders shared by several test modules."""

import os
from pathlib import Path

import numpy as np
import pytest

import decpomdp as dp

from decpomdp.controllers import Controller
from decpomdp.dbn import Factor
from decpomdp.models.flat import from_joint_tables, make_agents


def factored_node_controller(rng, actions, observations):
    """A node made of two variables x, y with lam_x(x'|x,o') and lam_y(y'|x,y,o')."""
    return Controller(
        {"x": 2, "y": 2},
        prior={"nu": Factor(rng.dirichlet(np.ones(4)).reshape(2, 2), ["x", "y"], children=["x", "y"])},
        step={
            "pi": Factor(rng.dirichlet(np.ones(actions), size=(2, 2)), ["x", "y", "a"], children=["a"]),
            "lx": Factor(rng.dirichlet(np.ones(2), size=(2, observations)), ["x", "o'", "x'"], children=["x'"]),
            "ly": Factor(rng.dirichlet(np.ones(2), size=(2, 2, observations)), ["x", "y", "o'", "y'"],
                         children=["y'"]),
        },
    )


def assert_counts_close(actual, expected, atol=1e-10):
    """Per-agent count dictionaries equal to ``atol`` (same agents, same tables)."""
    assert len(actual) == len(expected)
    for i, (a, b) in enumerate(zip(actual, expected)):
        assert set(a) == set(b), (i, sorted(a), sorted(b))
        for name in b:
            np.testing.assert_allclose(a[name], b[name], rtol=0, atol=atol, err_msg=f"agent {i} table {name}")


def random_flat_model(rng, n_agents=3, states=3, actions=2, observations=2):
    """A random flat model: Dirichlet transitions, joint observations and start, normal rewards, gamma 0.9."""
    agents = make_agents([actions] * n_agents, [observations] * n_agents)
    A = (actions,) * n_agents
    T = rng.dirichlet(np.ones(states), size=(states,) + A)
    O = rng.dirichlet(np.ones(observations ** n_agents), size=A + (states,)).reshape(
        A + (states,) + (observations,) * n_agents)
    return from_joint_tables("random", states, agents, rng.dirichlet(np.ones(states)), T, O,
                             rng.normal(size=(states,) + A), discount=0.9)


def fast_first(cases, keep: int = 1) -> list:
    """Parameter sets for ``pytest.mark.parametrize`` of which the first ``keep`` stay in the fast
    tier (``-m "not slow"``) and the others are marked slow: a check runs once on its smallest
    case there, and on every case in the full suite."""
    cases = list(cases)
    return cases[:keep] + [pytest.param(*(c if isinstance(c, tuple) else (c,)), marks=pytest.mark.slow)
                           for c in cases[keep:]]


#: Dec-Tiger's listen action.
LISTEN = 0


def listen_policy(n_agents=2):
    """One node per agent, always listen (Dec-Tiger's action 0)."""
    return dp.JointPolicy([dp.FSC.deterministic([LISTEN], [[0, 0]], n_actions=3)] * n_agents)


#: The repository's root.
REPO = Path(__file__).resolve().parent.parent


def env_with_repo() -> dict:
    """This process's environment with the repository first on ``PYTHONPATH`` (for child processes)."""
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


class CtrlC:
    """A callback that raises KeyboardInterrupt at (restart, iteration), like Ctrl-C there."""

    def __init__(self, restart, iteration):
        self.at = (restart, iteration)
        self.seen = []

    def __call__(self, k, record, policy):
        self.seen.append((k, record.iteration, record.value))
        if (k, record.iteration) == self.at:
            raise KeyboardInterrupt
