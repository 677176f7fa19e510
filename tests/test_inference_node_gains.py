"""Node gains (what each action and successor of a node is worth one step on) on every engine.

A node's gains score each deterministic choice for it, ``reward[q, a] +
sum_o future[q, a, o, succ(o)]``; the sweeps take the best.  Two properties
hold on every engine:

* the gains sum to the engine's expected counts (``pi * (reward + lam .
  future) = counts["pi"]``, ``nu * start = counts["nu"]``);
* they rank the choices as the whole network's gains do.  The decomposed
  engine computes each reward group on its sub-network and sums the groups
  holding the agent; a group that does not hold it adds the same amount to
  every choice of a node, so on a sensor network the decomposed and the
  whole-network scores of a node's choices differ by a constant per node.
"""

import itertools

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.inference import reward_scale


def scores(gains, q):
    """The one-step score of every deterministic choice (action, successor per observation) of node q."""
    Q, A, O, _ = gains.future.shape
    return np.array([gains.reward[q, a] + sum(gains.future[q, a, o, succ[o]] for o in range(O))
                     for a in range(A) for succ in itertools.product(range(Q), repeat=O)])


def sums_to_counts(gains, controller, counts):
    per_action = controller.pi * (gains.reward + np.einsum("qon,qaon->qa", controller.lam, gains.future))
    np.testing.assert_allclose(per_action, counts["pi"], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(controller.nu * gains.start, counts["nu"], rtol=1e-8, atol=1e-12)


@pytest.fixture(scope="module")
def sensor_network():
    from conftest import problems_dir

    m = dp.load(problems_dir() / "ndpomdp" / "example4_3-1.ndpomdp")
    policy = dp.random_policy(m, 2, seed=1)
    return m, policy


@pytest.mark.slow
def test_decomposed_gains_rank_every_choice_as_the_whole_network_s(sensor_network):
    m, policy = sensor_network
    plan = dp.plan(m, policy)
    assert plan.name == "decomposed"
    held = [sum(a.name in g.agents for g in plan.groups) for a in m.agents]
    assert max(held) >= 2  # an agent in two reward groups: both must be summed
    scale = reward_scale(m)
    counts = dp.e_step(m, policy).counts
    for agent, c in enumerate(policy.controllers):
        local = plan.engine.node_gains(policy, scale, agent)
        whole = dp.plan(m, policy, "dense").engine.node_gains(policy, scale, agent)
        sums_to_counts(local, c, counts[agent])
        for q in range(c.size):
            difference = scores(whole, q) - scores(local, q)
            assert np.ptp(difference) < 1e-10, (agent, q)  # the same ranking, shifted by a constant
            assert np.ptp(scores(local, q)) > 1e-6  # and there is a ranking to get wrong


@pytest.mark.slow
@pytest.mark.parametrize("spec,nodes", [("dectiger", 2), ("meeting:3", 2)])
def test_node_gains_sum_to_the_expected_counts_on_every_exact_engine(spec, nodes):
    m = dp.models.get(spec)
    p = dp.random_policy(m, nodes, seed=5)
    scale = reward_scale(m)
    counts = dp.e_step(m, p, method="dense").counts
    whole = [dp.plan(m, p, "dense").engine.node_gains(p, scale, i) for i in range(m.n_agents)]
    for method in ("dense", "sparse", "series"):
        for i, c in enumerate(p.controllers):
            g = dp.plan(m, p, method).engine.node_gains(p, scale, i)
            sums_to_counts(g, c, counts[i])
            for name in ("reward", "future", "start"):
                np.testing.assert_allclose(getattr(g, name), getattr(whole[i], name), rtol=1e-8, atol=1e-12,
                                           err_msg=f"{method} {name}")


def factored_gradients(gains, controller):
    """``dL/dpi`` (Q, A) and ``dL/dlam`` (Q, O, Q) behind a set of gains."""
    by_pi = gains.reward + np.einsum("qon,qaon->qa", controller.lam, gains.future)
    by_lam = np.einsum("qa,qaon->qon", controller.pi, gains.future)
    return by_pi, by_lam


def test_factored_gains_are_the_exact_gradients_with_one_joint_cluster():
    """With one cluster the factored likelihood is exact: its gradients by pi and by lam are the
    dense engine's (up to a constant per parent, as for any normalised table)."""
    m = dp.models.firefighting(2)
    p = dp.random_policy(m, 2, seed=0)
    scale = reward_scale(m)
    for agent, c in enumerate(p.controllers):
        joint = dp.plan(m, p, "factored", clusters="joint").engine.node_gains(p, scale, agent)
        dense = dp.plan(m, p, "dense").engine.node_gains(p, scale, agent)
        for got, want in zip(factored_gradients(joint, c), factored_gradients(dense, c)):
            np.testing.assert_allclose(got - got[..., :1], want - want[..., :1], atol=1e-10)
            assert np.ptp(want) > 1e-3
        np.testing.assert_allclose(joint.start - joint.start[0], dense.start - dense.start[0], atol=1e-10)


def test_factored_gains_are_the_approximate_value_s_slopes_and_sum_to_its_counts():
    """On the default clusters (an approximation) the gains are the derivatives of the factored
    engine's own likelihood: moving probability from one action to another changes it by their
    difference, and ``pi * dL/dpi`` is its E-step's counts."""
    m = dp.models.firefighting(3)
    p = dp.random_policy(m, 2, seed=2)
    scale = reward_scale(m)
    engine = dp.plan(m, p, "factored").engine
    assert not engine.exact and len(engine.clusters) > 1
    agent, q, a, b, eps = 1, 1, 0, 1, 1e-5
    gains = engine.node_gains(p, scale, agent)
    c = p.controllers[agent]
    sums_to_counts(gains, c, engine.e_step(p, scale).counts[agent])
    by_pi, _ = factored_gradients(gains, c)

    def likelihood(shift):
        pi = np.array(c.pi)
        pi[q, a] -= shift
        pi[q, b] += shift
        moved = dp.FSC(c.nu, pi, c.lam)
        return scale.likelihood(engine.value(p.replace({id(c): moved}), scale))

    slope = (likelihood(eps) - likelihood(-eps)) / (2 * eps)
    assert abs(slope - (by_pi[q, b] - by_pi[q, a])) < 1e-6 * max(1.0, abs(slope))
    assert abs(by_pi[q, b] - by_pi[q, a]) > 1e-4
