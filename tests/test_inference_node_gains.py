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
