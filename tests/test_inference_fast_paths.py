"""The fast paths against the slow ones they replace.

* expected counts from gradients against the per-factor reference, messages
  built with one transition matrix against ``solve_linear``;
* the E-step's per-structure plan cache against a from-scratch E-step (and
  bitwise against itself, whatever was computed before);
* the M-step's unvalidated rebuild against validated construction.

No timings here: see ``benchmarks/em_speed.py``.
"""

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.controllers import FSC, JointPolicy
from decpomdp.dbn import Factor
from decpomdp.dbn import contraction as plans
from decpomdp.dbn.contraction import executor
from decpomdp.em import e_step, em_iteration, m_step, normalize_counts, pool
from decpomdp.em.paper import paper_em_iteration
from decpomdp.inference import linear, reward_scale
from decpomdp.inference.counts import CountPlans
from decpomdp.inference.locality import components
from decpomdp.inference.messages import linear_messages, series_messages
from decpomdp.inference.policy_network import compile_network
from decpomdp.inference.reference import ReferenceCounts
from decpomdp.models import cache
from builders import assert_counts_close, factored_node_controller

SMALL = {
    "dectiger": lambda: dp.models.dectiger(),
    "broadcast": lambda: dp.models.broadcast_channel(),
    "recycling": lambda: dp.models.recycling_robots(),
    "meeting": lambda: dp.models.meeting_grid(2),
    "dectiger-3": lambda: dp.models.dectiger(3),
}



# -- E-step pieces --------------------------------------------------------------------------------
def cases():
    out = [(name, nodes) for name in SMALL for nodes in (1, 2, 3)]
    return out + [("dectiger-factored", None)]


def build(name, nodes, seed=0):
    if name == "dectiger-factored":
        m = dp.models.dectiger()
        rng = np.random.default_rng(seed)
        return m, JointPolicy([factored_node_controller(rng, 3, 2) for _ in range(2)])
    m = SMALL[name]()
    return m, dp.random_policy(m, nodes=nodes, seed=seed)


def _tables(net, policy):
    return net.prior_tables(policy), net.step_tables(policy)


@pytest.mark.slow
@pytest.mark.parametrize("name,nodes", cases())
def test_gradient_counts_equal_leave_one_out_counts(name, nodes):
    m, policy = build(name, nodes)
    net = compile_network(m, policy)
    scale = reward_scale(m)
    priors, tables = _tables(net, policy)
    msg = linear_messages(net, priors, tables, scale)
    fast_prior, fast_step = CountPlans(net)(priors, tables, msg, scale)
    slow_prior, slow_step = ReferenceCounts(net)(priors, tables, msg, scale)
    assert len(fast_prior) == len(slow_prior) and len(fast_step) == len(slow_step)
    for f, s in zip(fast_prior + fast_step, slow_prior + slow_step):
        np.testing.assert_allclose(f, s, rtol=0, atol=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("name,nodes", cases())
def test_messages_equal_explicit_solves(name, nodes):
    m, policy = build(name, nodes)
    net = compile_network(m, policy)
    scale = reward_scale(m)
    priors, tables = _tables(net, policy)
    msg = linear_messages(net, priors, tables, scale)
    reward = (net.reward_table_by_components(tables) - scale.rmin) / scale.span
    start = net.initial_table(priors)
    g = scale.gamma
    A = np.eye(net.size) - g * net.transition_matrix(*tables).reshape(net.size, net.size)
    beta = (1 - g) * np.linalg.solve(A, reward.ravel()).reshape(net.shape)
    alpha = (1 - g) * np.linalg.solve(A.T, start.ravel()).reshape(net.shape)
    np.testing.assert_allclose(msg.reward, reward, rtol=0, atol=1e-12)
    np.testing.assert_allclose(msg.beta, beta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(msg.alpha, alpha, rtol=0, atol=1e-12)
    series = series_messages(net, priors, tables, scale, tol=1e-13)
    np.testing.assert_allclose(series.beta, msg.beta, atol=1e-10)
    assert series.likelihood == pytest.approx(msg.likelihood, abs=1e-11)


def slow_e_step(model, policy):
    """The E-step by hand: each reward group's sub-network, dense messages, reference counts."""
    total = reward_scale(model)
    counts = tuple({} for _ in range(model.n_agents))
    likelihood = 0.0
    ranges = model.reward_ranges()
    for c in components(model, policy):
        sub_policy = c.policy(policy)
        net = compile_network(c.model, sub_policy)
        scale = total.part(sum(ranges[k][0] for k in c.rewards))
        priors, tables = _tables(net, sub_policy)
        msg = linear_messages(net, priors, tables, scale)
        likelihood += msg.likelihood
        prior, step = ReferenceCounts(net)(priors, tables, msg, scale)
        for (j, name), count in zip(net.prior_owners + net.step_owners, prior + step):
            mine = counts[c.agents[j]]
            mine[name] = mine[name] + count if name in mine else count
    return counts, likelihood


def nd_model():
    return dp.models.random_ndpomdp([(0, 1), (1, 2), (2, 3)], seed=4, shared_states=2)


@pytest.mark.slow
@pytest.mark.parametrize("name,nodes", cases() + [("nd", 2)])
def test_cached_e_step_equals_from_scratch(name, nodes):
    if name == "nd":
        m = nd_model()
        policy = dp.random_policy(m, nodes=2, seed=1)
    else:
        m, policy = build(name, nodes)
    counts, likelihood = slow_e_step(m, policy)
    fast = e_step(m, policy)
    assert fast.likelihood == pytest.approx(likelihood, abs=1e-12)
    assert_counts_close(fast.counts, counts, atol=1e-10)


def test_e_step_is_bitwise_the_same_with_a_cold_or_warm_cache():
    m = dp.models.dectiger()
    a = dp.random_policy(m, nodes=2, seed=0)
    b = dp.random_policy(m, nodes=2, seed=1)
    cache.clear(m)
    cold = e_step(m, a)
    e_step(m, b)  # another policy of the same structure in between
    warm = e_step(m, a)
    assert warm.likelihood == cold.likelihood
    assert_counts_close(warm.counts, cold.counts, atol=0)
    new_b = e_step(m, b)
    assert new_b.likelihood != warm.likelihood


def test_tied_and_untied_policies_get_their_own_pooling():
    m = dp.models.dectiger()
    shared = FSC.random(2, 3, 2, np.random.default_rng(0))
    tied = JointPolicy.tied(shared, 2)
    untied = JointPolicy([shared, FSC(shared.nu, shared.pi, shared.lam)])
    assert tied.structure == untied.structure
    t, u = pool(tied, e_step(m, tied).counts), pool(untied, e_step(m, untied).counts)
    assert set(t) == {(id(shared), n) for n in ("nu", "pi", "lam")}
    assert len(u) == 6
    for n in ("nu", "pi", "lam"):
        np.testing.assert_allclose(t[(id(shared), n)],
                                   u[(id(untied.controllers[0]), n)] + u[(id(untied.controllers[1]), n)], atol=1e-12)


# -- M-step ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,nodes", [("dectiger", 2), ("broadcast", 3), ("dectiger-factored", None)])
def test_m_step_trusted_tables_equal_validated_ones(name, nodes):
    m, policy = build(name, nodes)
    e = e_step(m, policy)
    new = m_step(policy, e.counts)
    pooled = pool(policy, e.counts)
    for old_c, c in zip(policy.controllers, new.controllers):
        expected = {n: normalize_counts(pooled[(id(old_c), n)], t) for n, t in old_c.tables.items()}
        validated = old_c.with_tables(expected)
        assert c.structure == old_c.structure == validated.structure
        for n, t in c.tables.items():
            assert np.array_equal(t.data, validated.tables[n].data)
            assert t.inds == validated.tables[n].inds and t.children == validated.tables[n].children
            assert t.name == validated.tables[n].name and not t.data.flags.writeable
            # What the public constructor would accept.
            Factor(t.data, t.inds, children=t.children)


def test_public_with_tables_still_validates_and_drops_the_cached_structure():
    c = FSC.uniform(2, 3, 2)
    assert c.structure[1] == (("n", 2),)
    with pytest.raises(ValueError):
        c.with_tables({"pi": np.array([[0.5, 0.6, 0.0], [1.0, 0.0, 0.0]])})
    d = c.with_tables({"pi": np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])})
    assert "_structure" not in d.__dict__ and d.structure == c.structure


def test_normalize_counts_branches_agree():
    t = Factor(np.full((3, 2), 0.5), ["n", "a"], children=["a"])
    counts = np.array([[3.0, 1.0], [0.0, 0.0], [2.0, 2.0]])
    mixed = normalize_counts(counts, t)
    assert mixed.tolist() == [[0.75, 0.25], [0.5, 0.5], [0.5, 0.5]]
    positive = normalize_counts(counts[[0, 2]], Factor(np.full((2, 2), 0.5), ["n", "a"], children=["a"]))
    assert positive.tolist() == [[0.75, 0.25], [0.5, 0.5]]


# -- whole iterations ---------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["dectiger", "broadcast", "recycling", "meeting"])
def test_em_iteration_equals_the_papers_equations(name):
    m = SMALL[name]()
    policy = dp.random_policy(m, nodes=(2, 3), seed=5)
    for _ in range(3):
        by_hand, likelihood = paper_em_iteration(m, policy)
        new, e = em_iteration(m, policy)
        assert e.likelihood == pytest.approx(likelihood, abs=1e-12)
        for c, ref in zip(new.controllers, by_hand.controllers):
            for mine, theirs in ((c.nu, ref.nu), (c.pi, ref.pi), (c.lam, ref.lam)):
                np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-10)
        policy = new


def test_trajectory_is_reproducible_from_a_reloaded_policy(tmp_path):
    m = dp.models.broadcast_channel()
    policy = dp.random_policy(m, nodes=2, seed=9)
    for _ in range(3):
        policy, _ = em_iteration(m, policy)
    policy.save(tmp_path / "p.json")
    cache.clear(m)
    reloaded = JointPolicy.load(tmp_path / "p.json")
    a, b = policy, reloaded
    for _ in range(5):
        a, ea = em_iteration(m, a)
        b, eb = em_iteration(m, b)
        assert ea.likelihood == eb.likelihood
    for c, d in zip(a.controllers, b.controllers):
        assert np.array_equal(c.lam, d.lam) and np.array_equal(c.pi, d.pi) and np.array_equal(c.nu, d.nu)


def test_constants_fold_only_when_cheaper():
    def trees(m):
        net = compile_network(m, dp.random_policy(m, nodes=2, seed=0))
        operands = list(m.transitions) + list(m.observations) + net.step_slots
        output = net.state_inds + net.next_inds
        assert executor._fold_constants(operands, output) is not None  # folding is possible in both cases
        return plans.cheapest_tree(operands, output), plans.ContractionTree(operands, output,
                                                                             plans.RepeatableOptimal())

    # Folding T and O of Dec-Tiger into one table saves steps at call time: the
    # measured gain (index-space entries per call, optimal paths).
    p, raw = trees(dp.models.dectiger())
    assert (p.cost, raw.cost) == (736, 776)
    assert len(p.nodes) < len(raw.nodes)  # the folded tree: one constant leaf instead of two
    # On the recycling robots folding gains nothing: the tree as given is kept.
    p, raw = trees(dp.models.recycling_robots())
    assert p.cost == raw.cost == 864
    assert [(ins, out) for ins, out, _ in p.steps] == [(ins, out) for ins, out, _ in raw.steps]


@pytest.mark.parametrize("name,nodes", [("dectiger", 2), ("meeting", 3)])
def test_one_lu_factorisation_equals_two_solves(name, nodes, monkeypatch):
    m, policy = build(name, nodes)
    net = compile_network(m, policy)
    priors, tables = _tables(net, policy)
    scale = reward_scale(m)
    monkeypatch.setattr(linear, "LU_MIN_SIZE", 0)
    lu = linear_messages(net, priors, tables, scale)
    monkeypatch.setattr(linear, "LU_MIN_SIZE", 10**9)
    two = linear_messages(net, priors, tables, scale)
    np.testing.assert_allclose(lu.alpha, two.alpha, rtol=0, atol=1e-12)
    np.testing.assert_allclose(lu.beta, two.beta, rtol=0, atol=1e-12)
    assert lu.likelihood == pytest.approx(two.likelihood, abs=1e-12)
