"""EM: the generic E/M steps against the paper's equations, monotonicity,
Theorem 1, N agents, tied and non-Moore controllers."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import decpomdp as dp
from decpomdp.controllers import FSC, JointPolicy
from decpomdp.em import em_iteration, run_em
from decpomdp.em.paper import paper_em_iteration
from decpomdp.inference import reference_value, reward_scale
from decpomdp.models.flat import from_joint_tables, make_agents
from builders import factored_node_controller


@pytest.mark.parametrize("nodes,seed", [((2, 2), 0), ((3, 2), 1), ((1, 3), 2)])
def test_generic_m_step_equals_paper_equations(nodes, seed):
    m = dp.models.dectiger()
    policy = dp.random_policy(m, nodes=nodes, seed=seed)
    by_hand, likelihood = paper_em_iteration(m, policy)
    new, msg = em_iteration(m, policy)
    assert msg.likelihood == pytest.approx(likelihood, abs=1e-12)
    for c, ref in zip(new.controllers, by_hand.controllers):
        np.testing.assert_allclose(c.pi, ref.pi, rtol=0, atol=1e-10)
        np.testing.assert_allclose(c.lam, ref.lam, rtol=0, atol=1e-10)
        np.testing.assert_allclose(c.nu, ref.nu, rtol=0, atol=1e-10)


def test_paper_series_messages_converge_to_exact():
    m = dp.models.dectiger()
    policy = dp.random_policy(m, nodes=2, seed=4)
    _, exact = paper_em_iteration(m, policy)
    _, truncated = paper_em_iteration(m, policy, steps=400)
    assert truncated == pytest.approx(exact, abs=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["dense", "series"])
def test_theorem1_value_equals_exact_evaluation(method):
    for n_agents, seed in [(2, 0), (3, 1)]:
        m = dp.models.dectiger(n_agents)
        policy = dp.random_policy(m, nodes=2, seed=seed)
        msg = dp.plan(m, policy, method).engine.messages(policy, reward_scale(m))
        assert abs(msg.value - dp.evaluate(m, policy)) < 1e-6
        assert abs(msg.alpha.sum() - 1) < 1e-8


def test_theorem1_dectiger_constants():
    # The paper prints V = 1210 L - 1004.5 for Dec-Tiger.  The slope is
    # (20 - (-101)) / (1 - 0.9) = 1210; Theorem 1's offset is
    # Rmin / (1 - gamma) = -1010 (the printed -1004.5 does not follow from it).
    scale = reward_scale(dp.models.dectiger())
    assert scale.value(1.0) - scale.value(0.0) == pytest.approx(1210.0)
    assert scale.value(0.0) == pytest.approx(-1010.0)


def _assert_monotone(history):
    L = [h.likelihood for h in history]
    for before, after in zip(L, L[1:]):
        assert after >= before - 1e-12 * abs(before)


@pytest.mark.parametrize("n_agents", [2, 3, 4])
def test_em_improves_and_is_monotone_on_n_agent_tiger(n_agents):
    m = dp.models.dectiger(n_agents)
    start = dp.random_policy(m, nodes=2, seed=3)
    r = run_em(m, start, max_iter=60)
    _assert_monotone(r.history)
    assert r.value > dp.evaluate(m, start) + 1.0
    # The reported (exactly evaluated) value is Theorem 1's value of the best E-step.
    assert r.value == pytest.approx(max(r.history, key=lambda h: h.likelihood).value, abs=1e-9)


def random_model(rng, n_agents=3, states=3, actions=2, observations=2):
    agents = make_agents([actions] * n_agents, [observations] * n_agents)
    A = (actions,) * n_agents
    Ob = (observations,) * n_agents
    T = rng.dirichlet(np.ones(states), size=(states,) + A)
    O = rng.dirichlet(np.ones(observations**n_agents), size=A + (states,)).reshape(A + (states,) + Ob)
    R = rng.normal(size=(states,) + A)
    b0 = rng.dirichlet(np.ones(states))
    return from_joint_tables("random", states, agents, b0, T, O, R, discount=0.9)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_agents=st.integers(1, 3), nodes=st.integers(1, 3))
def test_likelihood_never_decreases_on_random_models(seed, n_agents, nodes):
    rng = np.random.default_rng(seed)
    m = random_model(rng, n_agents=n_agents)
    r = run_em(m, dp.random_policy(m, nodes=nodes, seed=rng), max_iter=15, tol=0)
    _assert_monotone(r.history)
    assert r.history[1].likelihood > r.history[0].likelihood  # a random start is no fixed point


def test_tied_controllers_stay_tied_and_improve():
    m = dp.models.dectiger(3)
    shared = FSC.random(2, 3, 2, np.random.default_rng(0))
    start = JointPolicy.tied(shared, 3)
    r = run_em(m, start, max_iter=40)
    controllers = r.policy.controllers
    assert controllers[0] is controllers[1] is controllers[2]
    _assert_monotone(r.history)
    assert r.value > dp.evaluate(m, start)


def test_factored_node_controller_evaluates_and_solves():
    m = dp.models.dectiger()
    rng = np.random.default_rng(5)
    start = JointPolicy([factored_node_controller(rng, 3, 2) for _ in range(2)])
    assert dp.evaluate(m, start) == pytest.approx(reference_value(m, start), abs=1e-9)
    r = run_em(m, start, max_iter=40)
    _assert_monotone(r.history)
    assert r.value > dp.evaluate(m, start)


def test_solve_is_reproducible_and_keeps_best():
    m = dp.models.dectiger()
    a = dp.solve(m, nodes=2, restarts=3, seed=3, max_iter=40, accelerate="none", algorithm="em")  # the middle is best
    b = dp.solve(m, nodes=2, restarts=3, seed=3, max_iter=40, accelerate="none", algorithm="em")
    assert a.value == b.value
    assert [r.value for r in a.runs] == [r.value for r in b.runs]
    assert [r.value for r in a.runs].index(a.value) == 1  # the middle one: neither first nor last wins by accident
    # The best restart's policy, by the E-steps' own (Theorem 1) values, with its exact value.
    assert a.value == pytest.approx(max(h.value for r in a.runs for h in r.history), abs=1e-9)
    assert a.value == pytest.approx(reference_value(m, a.policy), abs=1e-9)
    np.testing.assert_array_equal(a.policy.controllers[0].pi, b.policy.controllers[0].pi)


def test_callback_stops_run():
    m = dp.models.dectiger()
    seen = []
    r = run_em(m, dp.random_policy(m, 2, seed=0), max_iter=100,
               callback=lambda record, policy: seen.append(record.iteration) or record.iteration >= 4)
    assert r.stopped == "callback" and seen == [0, 1, 2, 3, 4]


def test_floor_keeps_every_table_above_its_bound():
    """``(p + eps) / (1 + k eps) >= eps / (1 + k eps)``, k the number of
    children's values: 2 nodes for nu and lam, 3 actions for pi (the formula
    itself: ``test_em_floor``).  Without the floor, EM drives entries
    below that bound."""
    m = dp.models.dectiger()
    eps = 1e-3
    start = dp.random_policy(m, 2, seed=0)
    floored = run_em(m, start, max_iter=100, tol=-1, floor=eps, accelerate="none")
    plain = run_em(m, start, max_iter=100, tol=-1, accelerate="none")
    for c, d in zip(floored.policy.controllers, plain.policy.controllers):
        for name, k in (("nu", 2), ("pi", 3), ("lam", 2)):
            assert c.tables[name].data.min() >= eps / (1 + k * eps) - 1e-15, name
        assert d.pi.min() < eps / (1 + 3 * eps)
