"""The decomposed E-step (ND-POMDP locality) against the joint computation."""

import warnings

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.em import m_step, run_em
from decpomdp.inference import reference_local_e_step
from decpomdp.inference.locality import components
from builders import assert_counts_close

SMALL = ["example4_3-1", "example4_star_3-1", "example5P_3-1", "example5_star_3-1"]


def load_nd(problems, name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # data defects are tested in test_models_ndpomdp
        return dp.load(problems / "ndpomdp" / f"{name}.ndpomdp", discount=0.9)


@pytest.mark.slow
@pytest.mark.parametrize("name", SMALL)
def test_decomposed_counts_equal_joint(problems, name):
    m = load_nd(problems, name)
    policy = dp.random_policy(m, nodes=2, seed=1)
    plan = dp.plan(m, policy)
    assert plan.name == "decomposed" and all(not g.whole for g in plan.groups)
    local = dp.e_step(m, policy)
    joint_counts, joint_likelihood = reference_local_e_step(m, policy)
    assert local.likelihood == pytest.approx(joint_likelihood, abs=1e-12)
    assert_counts_close(local.counts, joint_counts, atol=1e-9)
    exact = dp.evaluate(m, policy, method="dense")
    assert local.value == pytest.approx(exact, abs=1e-9)
    assert dp.evaluate(m, policy) == pytest.approx(exact, abs=1e-9)


@pytest.mark.slow
def test_em_trajectories_match(problems):
    m = load_nd(problems, "example4_3-1")
    start = dp.random_policy(m, nodes=2, seed=2)
    a = run_em(m, start, max_iter=6, tol=-1, accelerate="none")
    policy = start
    for record in a.history[:-1]:
        counts, likelihood = reference_local_e_step(m, policy)
        assert likelihood == pytest.approx(record.likelihood, abs=1e-12)
        policy = m_step(policy, counts)
    for c, d in zip(policy.controllers, a.policy.controllers):
        np.testing.assert_allclose(c.pi, d.pi, atol=1e-9)
        np.testing.assert_allclose(c.lam, d.lam, atol=1e-9)


def test_sub_networks_are_hyperedges(problems):
    m = load_nd(problems, "example5P_3-1")
    policy = dp.random_policy(m, nodes=2, seed=0)
    groups = dp.plan(m, policy).groups
    # One group per linked pair of sensors, each with two agents.
    assert len(groups) == len(m.rewards)
    assert all(len(g.agents) == 2 and g.plan.name == "dense" for g in groups)
    for c in components(m, policy):
        assert c.model.n_agents == 2 and set(c.states) <= {v.name for v in m.states}


def test_flat_model_is_one_whole_component():
    m = dp.models.dectiger()
    comps = components(m, dp.random_policy(m, 2, seed=0))
    assert len(comps) == 1 and comps[0].whole and comps[0].model is m
