"""EM's properties on random models of random sizes.

* From a start that is not a fixed point EM improves *strictly*, by at least
  the bound its derivation gives: with expected counts ``C = theta dL/dtheta``
  and ``theta'`` the normalised counts (the M-step),
  ``log L(theta') - log L(theta) >= sum_rows N_row KL(theta'_row || theta_row) / L(theta) > 0``
  (Jensen's inequality on the mixture likelihood), ``N_row`` the row's total
  count.  An M-step that does nothing, or counts off by a factor, breaks it.
* For two agents one iteration is the paper's equations (4)-(6), by hand.
* Theorem 1 against the brute-force value, with several reward factors
  (random ND-POMDPs) and every engine that applies.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import decpomdp as dp
from decpomdp.em import em_iteration, m_step
from decpomdp.em.paper import paper_em_iteration
from decpomdp.inference import reference_value, reward_scale
from decpomdp.inference.engines.general import SeriesEngine
from decpomdp.models.flat import from_joint_tables, make_agents
from decpomdp.models.builtins.random_nd import random_ndpomdp
from references import Enumeration

PROPERTY = settings(max_examples=20, deadline=None, derandomize=True)


@st.composite
def flat_problems(draw, agents=st.integers(1, 3)):
    """A random flat model (its sizes drawn too) and a random policy."""
    n = draw(agents)
    states = draw(st.integers(1, 4))
    actions = draw(st.lists(st.integers(2, 3), min_size=n, max_size=n))
    observations = draw(st.lists(st.integers(1, 3), min_size=n, max_size=n))
    nodes = draw(st.lists(st.integers(1, 3), min_size=n, max_size=n))
    gamma = draw(st.sampled_from([0.5, 0.8, 0.9, 0.95]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    A, O = tuple(actions), tuple(observations)
    T = rng.dirichlet(np.ones(states), size=(states,) + A)
    Z = rng.dirichlet(np.ones(int(np.prod(O))), size=A + (states,)).reshape(A + (states,) + O)
    R = rng.normal(size=(states,) + A) * draw(st.sampled_from([1.0, 100.0]))
    b0 = rng.dirichlet(np.ones(states))
    model = from_joint_tables("random", states, make_agents(actions, observations), b0, T, Z, R, discount=gamma)
    return model, dp.random_policy(model, nodes=nodes, seed=rng)


def em_bound(policy, counts, likelihood):
    """``sum_rows N_row KL(theta'_row || theta_row) / L`` with ``theta'`` the normalised counts."""
    total = 0.0
    for c, per_agent in zip(policy.controllers, counts):
        for name, table in c.tables.items():
            axes = tuple(table.inds.index(x) for x in table.children)
            C = np.maximum(per_agent[name], 0.0)
            N = C.sum(axis=axes, keepdims=True)
            new = np.divide(C, N, out=np.zeros_like(C), where=N > 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                terms = np.where(C > 0, C * np.log(new / table.data), 0.0)
            total += float(terms.sum())
    return total / likelihood


@pytest.mark.slow
@PROPERTY
@given(flat_problems())
def test_em_improves_strictly_by_at_least_its_bound(problem):
    model, policy = problem
    reference = Enumeration(model)
    e = dp.e_step(model, policy)
    L0 = reference.policy_likelihood(policy)
    assert e.likelihood == pytest.approx(L0, rel=1e-10)
    bound = em_bound(policy, e.counts, e.likelihood)
    new = m_step(policy, e.counts)
    L1 = reference.policy_likelihood(new)
    assert np.log(L1) - np.log(L0) >= bound - 1e-9 * (1 + bound)
    # A random start is not a fixed point: the bound, hence the gain, is positive.
    assert bound > 1e-12 and L1 > L0
    # The M-step is the normalised counts.
    for c, old, counts in zip(new.controllers, policy.controllers, e.counts):
        for name, table in old.tables.items():
            axes = tuple(table.inds.index(x) for x in table.children)
            np.testing.assert_allclose(c.tables[name].data, counts[name] / counts[name].sum(axis=axes, keepdims=True),
                                       rtol=0, atol=1e-12)


@PROPERTY
@given(flat_problems(agents=st.just(2)))
def test_two_agent_iterations_are_the_papers_equations(problem):
    model, policy = problem
    for _ in range(2):
        by_hand, likelihood = paper_em_iteration(model, policy)
        new, e = em_iteration(model, policy)
        assert e.likelihood == pytest.approx(likelihood, abs=1e-12)
        for c, ref in zip(new.controllers, by_hand.controllers):
            for mine, theirs in ((c.nu, ref.nu), (c.pi, ref.pi), (c.lam, ref.lam)):
                np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-10)
        policy = new


#: Interaction graphs (hyperedges: one reward factor each) of up to four agents.
GRAPHS = [[(0, 1)], [(0, 1), (1, 2)], [(0, 1), (1, 2), (0, 2)], [(0, 1, 2)], [(0, 1), (1, 2), (2, 3)],
          [(0, 1), (0, 2), (0, 3)], [(0, 1, 2), (2, 3)]]


@pytest.mark.slow
@settings(max_examples=10, deadline=None, derandomize=True)
@given(graph=st.sampled_from(GRAPHS), seed=st.integers(0, 2**16), nodes=st.integers(1, 2),
       shared=st.sampled_from([0, 0, 2]), gamma=st.sampled_from([0.6, 0.9, 0.95]))
def test_theorem1_against_the_brute_force_value_with_several_reward_factors(graph, seed, nodes, shared, gamma):
    model = random_ndpomdp(graph, seed=seed, shared_states=shared, discount=gamma)
    assert len(model.rewards) == len(graph) >= 1
    policy = dp.random_policy(model, nodes=nodes, seed=seed)
    exact = reference_value(model, policy)
    scale = reward_scale(model)
    L = (exact * (1 - gamma) - scale.rmin) / scale.span  # Theorem 1 read backwards
    assert L == pytest.approx(Enumeration(model).policy_likelihood(policy), abs=1e-12)
    assert 0 <= L <= 1
    # The automatic choice (decomposed here) and, on two agents, the joint engines (compiling
    # those for more agents costs more than it tests; test_em_paper_values has them on built-ins).
    for method in ("auto",) + (("dense", "series") if model.n_agents <= 2 else ()):
        e = dp.e_step(model, policy, method=method)
        tol = SeriesEngine.tol if method == "series" else 1e-12
        assert e.likelihood == pytest.approx(L, abs=tol), method
        assert e.value == pytest.approx(exact, abs=tol * scale.span / (1 - gamma) + 1e-9), method
