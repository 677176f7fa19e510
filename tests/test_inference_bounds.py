"""Upper bounds on the value of any joint policy: above every policy, ordered, tight where the
agents see the state.

A bound that fell below a policy's value would be wrong; a bound that never
met a policy's value could be anything.  Both sides are checked: random
policies, the solver's best and every deterministic one-node policy (by
enumeration) stay below; on a DEC-MDP whose agents each observe the next
state, a controller with a node per state reaches the MDP bound exactly.
"""

import itertools

import numpy as np
import pytest

import decpomdp as dp
from builders import random_flat_model
from decpomdp.controllers import FSC, JointPolicy
from decpomdp.inference.bounds import upper_bounds
from decpomdp.models import joint_tables
from decpomdp.models.flat import from_joint_tables, make_agents


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["dectiger", "broadcast", "recycling", "meeting", "dectiger:3"])
def test_bounds_lie_above_every_policy_and_in_order(spec):
    m = dp.models.get(spec)
    b = upper_bounds(m)
    assert set(b.values) == {"mdp", "qmdp", "fib"} and not b.missing
    assert b.values["fib"] <= b.values["qmdp"] + 1e-9 <= b.values["mdp"] + 2e-9
    values = [dp.evaluate(m, dp.random_policy(m, 2, seed=k)) for k in range(5)]
    values.append(dp.solve(m, nodes=2, restarts=2, max_iter=100, seed=0).value)
    A = [a.action.size for a in m.agents]
    O = [a.observation.size for a in m.agents]
    for joint in itertools.product(*(range(n) for n in A)):  # every one-node deterministic policy
        values.append(dp.evaluate(m, JointPolicy([FSC.deterministic([a], [[0] * o], n)
                                                  for a, o, n in zip(joint, O, A)])))
    assert max(values) <= b.best + 1e-9
    assert b.gap(max(values)) == pytest.approx(b.best - max(values))


def test_the_bounds_on_random_models_lie_above_random_controllers():
    for seed in range(6):
        rng = np.random.default_rng(seed)
        m = random_flat_model(rng, n_agents=2 + seed % 2)
        b = upper_bounds(m)
        best = max(dp.evaluate(m, dp.random_policy(m, 2, seed=rng)) for _ in range(10))
        assert best <= b.values["fib"] + 1e-9 <= b.values["qmdp"] + 2e-9 <= b.values["mdp"] + 3e-9


def observed_state_model(seed, states=4, agents=2, actions=2):
    """Each agent observes the next state exactly; the start state is known."""
    rng = np.random.default_rng(seed)
    ag = make_agents([actions] * agents, [states] * agents)
    A = (actions,) * agents
    T = rng.dirichlet(np.ones(states), size=(states,) + A)
    O = np.zeros(A + (states,) + (states,) * agents)
    for s in range(states):
        O[(Ellipsis, s) + (s,) * agents] = 1.0
    b0 = np.zeros(states)
    b0[0] = 1.0
    return from_joint_tables("observed", states, ag, b0, T, O, rng.normal(size=(states,) + A), discount=0.9)


@pytest.mark.parametrize("seed", range(4))
def test_the_mdp_bound_is_reached_where_every_agent_sees_the_state(seed):
    """A node per state, the action of the MDP's optimal joint action there, the successor the
    observed state: this decentralised controller is optimal, and its value equals every bound."""
    m = observed_state_model(seed)
    b = upper_bounds(m)
    _, T, _, R = joint_tables(m)
    gamma, S = m.discount, m.n_states
    V = np.zeros(S)
    for _ in range(3000):
        V = (R + gamma * np.einsum("sax,x->sa", T, V)).max(axis=1)
    best = (R + gamma * np.einsum("sax,x->sa", T, V)).argmax(axis=1)  # joint action per state
    per_agent = np.array(np.unravel_index(best, [a.action.size for a in m.agents]))  # (N, S)
    successors = [[o for o in range(S)] for _ in range(S)]  # node s, observation o -> node o
    policy = JointPolicy([FSC.deterministic(list(per_agent[i]), successors, m.agents[i].action.size)
                          for i in range(m.n_agents)])
    value = dp.evaluate(m, policy)
    for name in ("mdp", "qmdp", "fib"):
        assert b.values[name] == pytest.approx(value, abs=1e-7), name


def test_a_model_too_large_for_the_flat_tables_says_why():
    b = upper_bounds(dp.models.get("firefighting:10"))
    assert b.values == {} and b.best is None and b.gap(1.0) is None
    assert "flat joint tables of firefighting" in b.missing["mdp"]
