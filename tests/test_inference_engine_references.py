"""Each engine where the plan picks it by itself, against references that share no code with it.

* ``sparse`` (``meeting:3``; box pushing and Mars rovers with 2 nodes from the
  benchmark files) against the paper's equations written out by hand;
* ``decomposed`` (built-in ND-POMDPs: the custom example, a 3-cycle sensor
  network, a random chain, a sensor chain) against the whole network;
* expected counts of every engine against ``theta * dL/dtheta``, the
  derivative of the enumerated likelihood (:mod:`references`), for 3 agents,
  tied and factored-node controllers and several reward factors;
* ``series`` (above ``DENSE_LIMIT``, where the plan takes it) against a
  lumped controller's exact numbers, its messages against the exact ones
  within the truncation's rigorous bound, and its stopping step against the
  documented rule, on a model where the paper's rule is the one that binds.
"""

import runpy
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

import decpomdp as dp
from decpomdp.controllers import FSC, JointPolicy
from decpomdp.em import em_iteration, pool
from decpomdp.em.paper import paper_em_iteration
from decpomdp.inference import DENSE_LIMIT, reference_local_e_step, reference_value, reward_scale
from decpomdp.inference.engines.general import SeriesEngine
from decpomdp.inference.messages import linear_messages
from decpomdp.inference.policy_network import compile_network
from decpomdp.models.flat import from_joint_tables, make_agents
from decpomdp.models.builtins.sensors import sensor_network
from builders import assert_counts_close, factored_node_controller, fast_first
from references import Enumeration, flat_controller

REPO = Path(__file__).resolve().parent.parent


def assert_em_iterations_equal_the_papers(model, policy, iterations, atol=1e-10):
    """``iterations`` EM iterations by the plan's engine against equations (1), (4)-(6) by hand."""
    for _ in range(iterations):
        by_hand, likelihood = paper_em_iteration(model, policy)
        new, e = em_iteration(model, policy)
        assert e.likelihood == pytest.approx(likelihood, abs=1e-12)
        for c, ref in zip(new.controllers, by_hand.controllers):
            for mine, theirs in ((c.nu, ref.nu), (c.pi, ref.pi), (c.lam, ref.lam)):
                np.testing.assert_allclose(mine, theirs, rtol=0, atol=atol)
        policy = new


# -- 1. sparse, where it engages by itself ----------------------------------------------------------
@pytest.mark.parametrize("nodes,seed", [(2, 0), ((2, 3), 1)])
def test_sparse_engine_by_itself_follows_the_papers_equations_on_meeting3(nodes, seed):
    m = dp.models.get("meeting:3")
    policy = dp.random_policy(m, nodes=nodes, seed=seed)
    assert dp.plan(m, policy).name == "sparse"
    assert_em_iterations_equal_the_papers(m, policy, iterations=3)


def test_sparse_counts_by_itself_equal_the_leave_one_out_reference_on_meeting3():
    m = dp.models.get("meeting:3")
    policy = dp.random_policy(m, nodes=2, seed=2)
    assert dp.plan(m, policy).name == "sparse"
    e = dp.e_step(m, policy)
    counts, likelihood = dp.inference.reference_e_step(m, policy)  # dense, one contraction per table
    assert e.likelihood == pytest.approx(likelihood, abs=1e-13)
    assert_counts_close(e.counts, counts, atol=1e-10)


@pytest.mark.parametrize("name", ["boxPushingUAI07", "Mars"])
def test_sparse_engine_by_itself_follows_the_papers_equations_on_the_files(problems, name):
    m = dp.load(problems / f"{name}.dpomdp", discount=0.9)
    policy = dp.random_policy(m, nodes=2, seed=7)
    assert dp.plan(m, policy).name == "sparse"
    assert_em_iterations_equal_the_papers(m, policy, iterations=1)


# -- 2. decomposed, on built-in ND-POMDPs -----------------------------------------------------------
def nd_model(name):
    if name == "custom example":
        return runpy.run_path(str(REPO / "examples" / "custom_ndpomdp.py"))["model"]
    if name == "sensors 3-cycle":
        return sensor_network(nx.cycle_graph(3))
    return dp.models.get(name)


def acting_agents(model):
    """For each reward factor, the agents whose action it reads: on these
    transition-independent models, the agents that can influence it."""
    return [tuple(i for i, a in enumerate(model.agents) if a.action.name in r.inds) for r in model.rewards]


@pytest.mark.parametrize("name", fast_first(["custom example", "sensors 3-cycle", "random-ndpomdp:3"]))
def test_decomposed_engine_by_itself_equals_the_whole_network(name):
    m = nd_model(name)
    policy = dp.random_policy(m, nodes=2, seed=3)
    plan = dp.plan(m, policy)
    assert plan.name == "decomposed" and not any(g.whole for g in plan.groups)
    groups = acting_agents(m)
    # One group per reward factor, with exactly its acting agents.
    assert sorted((g.rewards, g.agents) for g in plan.groups) == sorted(
        ((r.name,), tuple(m.agents[i].name for i in agents)) for r, agents in zip(m.rewards, groups))
    e = dp.e_step(m, policy)
    # The likelihood against Theorem 1 applied to the brute-force value of the whole model.
    assert e.likelihood == pytest.approx(reward_scale(m).likelihood(reference_value(m, policy)), abs=1e-12)
    assert e.value == pytest.approx(reference_value(m, policy), abs=1e-9)
    # Counts: each group on the whole network (the locality's definition) ...
    counts, likelihood = reference_local_e_step(m, policy)
    assert e.likelihood == pytest.approx(likelihood, abs=1e-12)
    assert_counts_close(e.counts, counts, atol=1e-10)
    # ... and the derivative of the enumerated likelihood of each agent's rewards.
    rewards_of = [[k for k, agents in enumerate(groups) if i in agents] for i in range(m.n_agents)]
    assert_counts_close(e.counts, Enumeration(m).counts(policy, rewards_of), atol=1e-10)


# -- 3. every engine's counts are theta * dL/dtheta ----------------------------------------------
def tied(model, nodes=2, seed=0):
    a = model.agents[0]
    return JointPolicy.tied(FSC.random(nodes, a.action.size, a.observation.size, np.random.default_rng(seed)),
                            model.n_agents)


def factored(model, seed=0):
    """Agent 0 with a two-variable node, the others a one-node FSC."""
    rng = np.random.default_rng(seed)
    first, *others = model.agents
    return JointPolicy([factored_node_controller(rng, first.action.size, first.observation.size)] +
                       [FSC.random(1, a.action.size, a.observation.size, rng) for a in others])


#: (model, policy, method, the engine the automatic choice takes by itself or None where forced)
CASES = {
    "3 agents, dense": (lambda: dp.models.dectiger(3), lambda m: dp.random_policy(m, (2, 1, 2), seed=1), "auto",
                        "dense"),
    "3 agents, series": (lambda: dp.models.dectiger(3), lambda m: dp.random_policy(m, 2, seed=2), "series", None),
    "tied, dense": (lambda: dp.models.dectiger(3), tied, "auto", "dense"),
    "factored nodes, dense": (lambda: dp.models.dectiger(), factored, "auto", "dense"),
    "3 reward factors, dense": (lambda: dp.models.firefighting(2), lambda m: dp.random_policy(m, 2, seed=3),
                                "dense", None),
    "3 reward factors, auto": (lambda: dp.models.firefighting(2), lambda m: dp.random_policy(m, 2, seed=3),
                               "auto", None),
    "tied, sparse": (lambda: dp.models.get("meeting:3"), tied, "auto", "sparse"),
    "factored nodes, sparse": (lambda: dp.models.get("meeting:3"), factored, "auto", "sparse"),
}


@pytest.mark.parametrize("case", fast_first(CASES, keep=2))
def test_counts_are_theta_times_the_derivative_of_the_likelihood(case):
    build, make_policy, method, by_itself = CASES[case]
    m = build()
    policy = make_policy(m)
    engine = dp.plan(m, policy, method).name
    assert by_itself is None or engine == by_itself
    e = dp.e_step(m, policy, method=method)
    reference = Enumeration(m)
    # The series is cut where the neglected tail is below its tolerance.
    tol = SeriesEngine.tol if engine == "series" else 1e-12
    assert e.likelihood == pytest.approx(reference.policy_likelihood(policy), abs=tol)
    assert e.value == pytest.approx(reference.value(policy), abs=1e-12 + tol * reference.span / (1 - m.discount))
    if dp.plan(m, policy).interface > 64:
        # Larger chains: a random direction per table instead of entry by entry.
        rng = np.random.default_rng(9)
        for i, c in enumerate(policy.controllers):
            for name, table in c.tables.items():
                direction = rng.standard_normal(table.shape)
                along = reference.directional(policy, i, name, direction)
                assert np.sum(direction * e.counts[i][name] / table.data) == pytest.approx(along, abs=1e-9)
    else:
        atol = 1e-8 if engine == "series" else 1e-10
        assert_counts_close(e.counts, reference.counts(policy), atol=atol)
    if case.startswith("tied"):
        # Tied agents pool their counts: the derivative along the shared table.
        (controller, agents), = policy.distinct()
        pooled = pool(policy, e.counts)
        for name, table in controller.tables.items():
            direction = np.random.default_rng(5).random(table.shape)
            along = sum(reference.directional(policy, i, name, direction) for i in agents)
            assert np.sum(direction * pooled[(id(controller), name)] / table.data) == pytest.approx(along, abs=1e-9)


# -- 4. series ------------------------------------------------------------------------------------
def lumped(small, sizes, rng):
    """A controller of ``sum(sizes)`` nodes whose node ``j`` of class ``c``
    behaves as ``small``'s node ``c`` (weights ``w`` within each class): the
    chain is lumpable, so its value is ``small``'s and its counts are
    ``small``'s spread by the weights.  Returns ``(controller, classes, w)``."""
    classes = np.repeat(np.arange(len(sizes)), sizes)
    w = np.concatenate([rng.dirichlet(np.ones(n)) for n in sizes])
    nu = small.nu[classes] * w
    pi = small.pi[classes]
    lam = small.lam[classes][:, :, classes] * w
    return FSC(nu, pi, lam), classes, w


@pytest.mark.slow
def test_series_engine_above_the_dense_limit_equals_a_lumped_reference():
    m = dp.models.dectiger()
    rng = np.random.default_rng(11)
    small = dp.random_policy(m, nodes=2, seed=11)
    parts = [lumped(c, sizes, rng) for c, sizes in zip(small.controllers, [(20, 26), (30, 15)])]
    big = JointPolicy([c for c, _, _ in parts])
    plan = dp.plan(m, big)
    assert plan.name == "series" and plan.interface == 2 * 46 * 45 > DENSE_LIMIT
    assert ("dense", f"4,140 interface entries > {DENSE_LIMIT:,} (dense limit)") in plan.passed_over
    e = dp.e_step(m, big)
    reference = Enumeration(m)
    exact = reference.counts(small)
    # The truncation's rigorous bound on the likelihood: gamma^(k+1) <= 1e-10.
    assert abs(e.likelihood - reference.policy_likelihood(small)) <= SeriesEngine.tol
    for (c, classes, w), mine, theirs in zip(parts, e.counts, exact):
        np.testing.assert_allclose(mine["nu"], w * theirs["nu"][classes], rtol=0, atol=1e-9)
        np.testing.assert_allclose(mine["pi"], w[:, None] * theirs["pi"][classes], rtol=0, atol=1e-9)
        spread = w[:, None, None] * theirs["lam"][classes][:, :, classes] * w[None, None, :]
        np.testing.assert_allclose(mine["lam"], spread, rtol=0, atol=1e-9)
    assert dp.evaluate(m, big) == pytest.approx(reference.value(small), abs=1e-8)


def _series_and_exact_messages(m, policy):
    net = compile_network(m, policy)
    scale = reward_scale(m)
    series = dp.plan(m, policy, "series").engine.messages(policy, scale)
    exact = linear_messages(net, net.prior_tables(policy), net.step_tables(policy), scale)
    return series, exact


@pytest.mark.slow
@pytest.mark.parametrize("spec,nodes", [("dectiger", 2), ("dectiger:3", (1, 2, 3)), ("recycling", 3),
                                        ("firefighting:2", 2)])
def test_series_messages_are_the_exact_ones_within_the_truncation_bound(spec, nodes):
    """Forward messages are distributions and backward ones lie in [0, 1]: cut
    after k steps, alpha^ misses at most gamma^(k+1) of probability mass (1-norm)
    and beta^ at most gamma^(k+1) anywhere."""
    m = dp.models.get(spec)
    series, exact = _series_and_exact_messages(m, dp.random_policy(m, nodes=nodes, seed=4))
    bound = m.discount ** (series.steps + 1)
    assert bound <= SeriesEngine.tol
    assert float(series.alpha.sum()) == pytest.approx(1 - bound, abs=1e-13)  # exactly the tail is missing
    slack = bound + 1e-13  # the bound is attained (alpha^ misses exactly the tail's mass): round-off only
    assert np.all(series.alpha <= exact.alpha + 1e-15) and np.abs(series.alpha - exact.alpha).sum() <= slack
    assert np.all(series.beta <= exact.beta + 1e-15) and np.abs(series.beta - exact.beta).max() <= slack
    assert 0 <= exact.likelihood - series.likelihood <= bound


def expected_stop(start, P, r, gamma, tol):
    """The documented stopping step, from the exact mixture terms: the first k
    where the newest terms T = 2k - 1, 2k of ``sum_T (1-g) g^T L_T`` are below
    ``tol`` times the sum so far (the paper's rule) and ``g^(k+1) <= tol``."""
    b = r.copy()
    L = [float(start @ b)]
    accumulated = (1 - gamma) * L[0]
    ratios = [None]
    for k in range(1, 100000):
        for _ in range(2):
            b = P @ b
            L.append(float(start @ b))
        newest = (1 - gamma) * (gamma ** (2 * k - 1) * L[2 * k - 1] + gamma ** (2 * k) * L[2 * k])
        accumulated += newest
        ratios.append(newest / accumulated if accumulated else np.inf)
        if newest <= tol * accumulated and gamma ** (k + 1) <= tol:
            return k, ratios
    raise AssertionError("no stop")


def delayed_reward_chain(delay, gamma):
    """One agent, one action: states 0 -> 1 -> ... -> delay (absorbing), reward 1 at the end only."""
    S = delay + 1
    T = np.zeros((S, 1, S))
    T[np.arange(S), 0, np.minimum(np.arange(S) + 1, delay)] = 1.0
    O = np.ones((1, S, 1))
    R = np.zeros((S, 1))
    R[delay] = 1.0
    b0 = np.eye(S)[0]
    return from_joint_tables("delayed", S, make_agents([1], [1]), b0, T, O, R, discount=gamma)


@pytest.mark.parametrize("which", ["the tail bound binds", "the paper's rule binds"])
def test_series_stops_at_the_documented_step(which):
    if which == "the tail bound binds":
        m = dp.models.dectiger()
        policy = dp.random_policy(m, nodes=2, seed=6)
    else:
        # Nothing is earned before step 50: the paper's rule holds off until
        # the terms after it are negligible, long after gamma^(k+1) <= tol.
        m = delayed_reward_chain(50, 0.5)
        policy = dp.random_policy(m, nodes=1, seed=0)
    tol = SeriesEngine.tol
    reference = Enumeration(m)
    start, P, r = reference.chain([flat_controller(c) for c in policy.controllers])
    k, ratios = expected_stop(start, P, r, m.discount, tol)
    tail_only = int(np.ceil(np.log(tol) / np.log(m.discount))) - 1  # the first k with gamma^(k+1) <= tol
    assert m.discount ** (tail_only + 1) <= tol < m.discount ** tail_only
    if which == "the tail bound binds":
        assert k == tail_only
    else:
        # Not a borderline case: the rule's ratio crosses tol clearly at k.
        assert k > tail_only + 5 and ratios[k] < tol * (1 - 1e-3) and ratios[k - 1] > tol * (1 + 1e-3)
    series, exact = _series_and_exact_messages(m, policy)
    assert series.steps == k
    assert series.likelihood == pytest.approx(exact.likelihood, rel=1e-9)
    assert exact.likelihood == pytest.approx(reference.policy_likelihood(policy), rel=1e-12)


@pytest.mark.parametrize("spec,nodes", [("dectiger", (2, 3)), ("broadcast", 2), ("meeting", 2)])
def test_series_e_step_equals_the_dense_one_and_the_papers_equations(spec, nodes):
    m = dp.models.get(spec)
    policy = dp.random_policy(m, nodes=nodes, seed=8)
    series = dp.e_step(m, policy, method="series")
    dense = dp.e_step(m, policy, method="dense")
    assert abs(series.likelihood - dense.likelihood) <= SeriesEngine.tol
    assert_counts_close(series.counts, dense.counts, atol=1e-8)
    by_hand, likelihood = paper_em_iteration(m, policy)
    new, _ = em_iteration(m, policy, method="series")
    for c, ref in zip(new.controllers, by_hand.controllers):
        for mine, theirs in ((c.nu, ref.nu), (c.pi, ref.pi), (c.lam, ref.lam)):
            np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-8)


# -- 6. the sparse engine's anchor --------------------------------------------------------------
def test_sparse_anchor_is_renewed_by_its_rule_with_the_entering_policy():
    """README: the solves of an EM run are preconditioned by the incomplete LU of
    an anchor policy, renewed every 25 E-steps or once the solves took 40
    Krylov steps more than on it.  After E-step k the engine's state holds the
    Moore tables of the policy that entered E-step k + 1 - since, bit for bit,
    k + 1 as its age, and a new anchor exactly where the last state said it was
    stale; a checkpoint restores the anchor and the warm starts."""
    from decpomdp.em import run_em
    from decpomdp.inference.engines.sparse import ANCHOR_EVERY, STALE_STEPS

    m = dp.models.get("meeting:3")
    start = dp.random_policy(m, nodes=2, seed=4)
    engine = dp.plan(m, start).engine
    assert engine.name == "sparse"
    states = []
    run_em(m, start, max_iter=51, tol=-1, accelerate="none", on_state=states.append)  # one E-step per state
    assert len(states) == 52
    entering = [start] + [s.policy for s in states[:-1]]
    renewed = []
    for k, s in enumerate(states):
        anchor = s.engine_state
        assert anchor.age == k + 1 and 1 <= anchor.since <= ANCHOR_EVERY
        expected = engine.moore_tables(entering[k + 1 - anchor.since])
        for mine, theirs in zip(anchor.anchor, expected):
            assert all(np.array_equal(a, b) for a, b in zip(mine, theirs)), k
        before = states[k - 1].engine_state if k else None
        stale = before is None or before.since >= ANCHOR_EVERY or before.excess > STALE_STEPS
        assert (anchor.since == 1) == stale, k
        renewed += [k] if anchor.since == 1 else []
        assert anchor.excess == 0 if anchor.since == 1 else anchor.excess >= before.excess
    # Renewed at E-step 0 and at least every 25 E-steps after.
    assert renewed[0] == 0 and all(b - a <= ANCHOR_EVERY for a, b in zip(renewed, renewed[1:] + [52]))
    saved = states[37].engine_state
    restored = engine.restore(json_round_trip(saved.to_dict()))
    assert (restored.age, restored.since, restored.base, restored.excess) == (38, saved.since, saved.base, saved.excess)
    for mine, theirs in zip(restored.anchor, saved.anchor):
        assert all(np.array_equal(a, b) for a, b in zip(mine, theirs))
    assert all(np.array_equal(a, b) for a, b in zip(restored.guess, saved.guess))
    # The next E-step from the restored state is bitwise the one from the live state.
    scale = dp.inference.reward_scale(m)
    live, again = engine.e_step(entering[38], scale, saved), engine.e_step(entering[38], scale, restored)
    assert live.likelihood == again.likelihood


def json_round_trip(doc):
    import json

    return json.loads(json.dumps(doc))
