"""Periodic controllers (decpomdp.controllers.periodic) and the MBDP start (decpomdp.planners.mbdp).

References are independent of the code under test: hand-derived values, the
brute-force flattened chain (``reference_value``), explicit recursion over
policy trees and over the joint FSC tables, and enumeration of every
candidate tree of an exhaustive backup.
"""

import itertools

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.controllers import (FSC, JointPolicy, PolicyError, check_periodic, layer_of, periodic_from_choices,
                                  periodic_fsc, periodic_mask)
from decpomdp.planners import mbdp_search, mbdp_start
from decpomdp.em import run_em
from decpomdp.planners import mbdp as mbdp_module
from decpomdp.files import ResourceError
from decpomdp.inference import EvaluationError, reference_value
from decpomdp.inference.reference import flat_tables, joint_policy_tables


# -- the structure ------------------------------------------------------------------------------------------------
def test_layers_and_mask_by_hand():
    assert [layer_of(n, 3) for n in range(7)] == [0, 0, 0, 1, 1, 1, 2]
    mask = periodic_mask(3, 1, 2)  # nodes 0 -> 1 -> 2 -> 0
    assert mask[:, 0, :].astype(int).tolist() == [[0, 1, 0], [0, 0, 1], [1, 0, 0]]
    assert (mask[:, 1, :] == mask[:, 0, :]).all()
    assert periodic_mask(1, 2, 1).all()  # one layer: every node may follow every node


@pytest.mark.parametrize("rng", [None, 3])
def test_periodic_fsc_has_the_zero_pattern(rng):
    c = periodic_fsc(3, 2, actions=3, observations=2, rng=rng)
    assert check_periodic(c, 2) == 3
    assert c.nu[2:].tolist() == [0.0] * 4 and c.nu[:2].sum() == pytest.approx(1.0)
    # Node 4 (layer 2) moves to layer 0 only, node 1 (layer 0) to layer 1 only.
    assert (c.lam[4][:, 2:] == 0).all() and (c.lam[4][:, :2].sum(axis=1) == pytest.approx(1.0))
    assert (c.lam[1][:, [0, 1, 4, 5]] == 0).all()
    if rng is None:
        assert c.lam[1, 0].tolist() == [0.0, 0.0, 0.5, 0.5, 0.0, 0.0]
        assert c.pi[5].tolist() == pytest.approx([1 / 3] * 3)
    else:
        assert len(set(np.round(c.pi[:, 0], 12))) == 6  # random rows, not uniform


def test_check_periodic_names_the_first_broken_entry():
    c = periodic_fsc(2, 2, 2, 2)
    lam = c.lam.copy()
    lam[3, 1] = [0.5, 0.0, 0.5, 0.0]  # node 3 (layer 1) moves into its own layer
    with pytest.raises(PolicyError, match=r"lam\[3\]\[1\]\[2\] = 0.5, but node 3 \(layer 1\) may only move to layer 0"):
        check_periodic(FSC(c.nu, c.pi, lam), 2)
    nu = np.array([0.5, 0.0, 0.5, 0.0])
    with pytest.raises(PolicyError, match=r"nu\[2\] = 0.5, but only layer 0 may start"):
        check_periodic(FSC(nu, c.pi, c.lam), 2)
    with pytest.raises(PolicyError, match="4 nodes is not a multiple of 3"):
        check_periodic(c, 3)


@pytest.mark.parametrize("call, message", [
    (lambda: periodic_fsc(0, 2, 3, 2), "layers must be an integer >= 1, got 0"),
    (lambda: periodic_fsc(2, 0, 3, 2), "width must be an integer >= 1, got 0"),
    (lambda: periodic_fsc(2, 1.5, 3, 2), "width must be an integer >= 1, got 1.5"),
    (lambda: layer_of(-1, 2), "a node is an integer >= 0"),
    (lambda: periodic_from_choices([[0], [3]], [[[0]], [[0]]], 3), r"actions must lie in \[0, 3\)"),
    (lambda: periodic_from_choices([[0], [0]], [[[1]], [[0]]], 3), r"successors index the next layer, in \[0, 1\)"),
    (lambda: periodic_from_choices([[0], [0]], [[[0]]], 3), r"successors must be integers of shape \(2, 1,"),
    (lambda: periodic_from_choices([[0]], [[[0]]], 3, epsilon=1.0), r"epsilon must be a number in \[0, 1\)"),
    (lambda: periodic_from_choices([[0]], [[[0]]], 3, start=1), r"start must be a node of layer 0"),
])
def test_bad_structures_are_refused(call, message):
    with pytest.raises(PolicyError, match=message):
        call()


def test_listen_then_open_by_hand():
    """Both agents listen, then open left, then repeat: -2 then -15 (the state is uniform
    at step 1 whatever was heard), so V = (-2 - 0.9 * 15) / (1 - 0.81)."""
    m = dp.models.dectiger()
    c = periodic_from_choices([[0], [1]], [[[0, 0]], [[0, 0]]], n_actions=3)
    pol = JointPolicy([c, c])
    expected = (-2.0 - 0.9 * 15.0) / (1.0 - 0.81)
    assert dp.evaluate(m, pol) == pytest.approx(expected, abs=1e-9)
    assert reference_value(m, pol) == pytest.approx(expected, abs=1e-9)


def test_smoothing_stays_within_the_structure():
    c = periodic_from_choices([[0, 1], [2, 0]], [[[1, 0], [0, 0]], [[0, 1], [1, 1]]], n_actions=3, start=1, epsilon=0.2)
    assert check_periodic(c, 2) == 2
    assert c.nu.tolist() == pytest.approx([0.1, 0.9, 0.0, 0.0])
    assert c.pi[2].tolist() == pytest.approx([0.2 / 3, 0.2 / 3, 0.8 + 0.2 / 3])
    assert c.lam[0, 0].tolist() == pytest.approx([0.0, 0.0, 0.1, 0.9])  # layer 0 node 0, o=0 -> layer 1 node 1
    assert c.lam[3, 1].tolist() == pytest.approx([0.1, 0.9, 0.0, 0.0])  # the last layer loops to layer 0


@pytest.mark.parametrize("model", [dp.models.dectiger(), dp.models.get("broadcast"), dp.models.dectiger(3)],
                         ids=["dectiger", "broadcast", "dectiger3"])
def test_periodic_values_equal_the_brute_force_chain(model):
    rng = np.random.default_rng(5)
    pol = JointPolicy([periodic_fsc(2, 2, a.action.size, a.observation.size, rng=rng) for a in model.agents])
    assert dp.evaluate(model, pol) == pytest.approx(reference_value(model, pol), abs=1e-9)


@pytest.mark.parametrize("accelerate", ["none", "squarem"])
def test_em_keeps_the_zero_pattern(accelerate):
    m = dp.models.dectiger()
    start = JointPolicy([periodic_fsc(3, 2, 3, 2, rng=s) for s in (1, 2)])
    r = run_em(m, start, max_iter=15, tol=-1.0, accelerate=accelerate)
    assert r.value > dp.evaluate(m, start) + 1.0
    for c in r.policy.controllers:
        assert check_periodic(c, 2) == 3
        assert (c.lam[~periodic_mask(3, 2, 2)] == 0).all()
    # The check can fail: a floor mixes in the uniform distribution and breaks the structure.
    floored = run_em(m, start, max_iter=2, tol=-1.0, accelerate="none", floor=1e-3)
    with pytest.raises(PolicyError, match="not periodic"):
        check_periodic(floored.policy.controllers[0], 2)


# -- MBDP ---------------------------------------------------------------------------------------------------------
def tree_value(model, tables, trees, h, q, s, gamma, memo=None):
    """The value of joint tree ``q`` (a tuple, one index per agent) of horizon ``h`` at state ``s``,
    by explicit recursion over the histories (per-agent trees, joint indices by hand)."""
    b0, T, O, R = tables
    memo = {} if memo is None else memo
    if h == 0:
        return 0.0
    if (h, q, s) in memo:
        return memo[(h, q, s)]
    layer = trees[h - 1]
    acts = [int(layer.actions[i][q[i]]) for i in range(len(q))]
    n_actions = [a.action.size for a in model.agents]
    n_obs = [a.observation.size for a in model.agents]
    ja = int(np.ravel_multi_index(acts, n_actions))
    total = R[s, ja]
    for s2 in range(len(b0)):
        for obs in itertools.product(*[range(k) for k in n_obs]):
            p = T[s, ja, s2] * O[ja, s2, int(np.ravel_multi_index(obs, n_obs))]
            if p:
                child = tuple(int(layer.successors[i][q[i], obs[i]]) for i in range(len(q)))
                total += gamma * p * tree_value(model, tables, trees, h - 1, child, s2, gamma, memo)
    memo[(h, q, s)] = total
    return total


@pytest.mark.slow
@pytest.mark.parametrize("model, width", [(dp.models.dectiger(), 3), (dp.models.dectiger(3), 2),
                                          (dp.models.get("meeting"), 2)], ids=["dectiger", "dectiger3", "meeting"])
def test_tree_values_by_backward_induction_equal_recursion(model, width):
    r = mbdp_search(model, layers=3, width=width, rounds=0, seed=1)
    tables = flat_tables(model)
    joint = list(itertools.product(range(width), repeat=model.n_agents))
    for h in (1, 2, 3):
        V = r.trees[h - 1].values
        for q in joint:
            for s in range(len(tables[0])):
                assert V[q + (s,)] == pytest.approx(tree_value(model, tables, r.trees, h, q, s, 0.9), abs=1e-9)
    assert r.finite_value == pytest.approx(max(V[q] @ tables[0] for q in joint))


def finite_horizon_value(model, policy, horizon, gamma):
    """``V_H(b0)`` of a joint FSC by H backward steps over the flattened joint tables."""
    b0, T, O, R = flat_tables(model)
    nu, step = joint_policy_tables(policy)
    pi = step[:, :, 0, :].sum(axis=2)
    V = np.zeros((nu.size, b0.size))
    for _ in range(horizon):
        V = np.einsum("na,sa->ns", pi, R) + gamma * np.einsum("naoN,sat,ato,Nt->ns", step, T, O, V)
    return float(nu @ V @ b0)


@pytest.mark.parametrize("layers, width", [(2, 2), (3, 2), (3, 3)])
def test_the_periodic_controller_with_the_loop_cut_is_the_tree(layers, width):
    """Its first H = layers steps are the horizon-H joint tree it starts in; its value is exact."""
    m = dp.models.dectiger()
    r = mbdp_search(m, layers=layers, width=width, rounds=0, seed=2)
    tree = r.trees[layers - 1].values[r.start]
    assert finite_horizon_value(m, r.policy, layers, 0.9) == pytest.approx(float(tree @ m_b0(m)), abs=1e-9)
    assert r.value == pytest.approx(dp.evaluate(m, r.policy), abs=1e-8)
    assert r.value == pytest.approx(reference_value(m, r.policy), abs=1e-8)
    assert r.history[0] == r.value  # no rounds: the closed loop as it is


def m_b0(model):
    return flat_tables(model)[0]


def test_the_implicit_backup_is_exhaustive():
    """The best joint tree at a belief equals the best of all |A| * K^|O| candidates per agent, enumerated."""
    m = dp.models.dectiger()
    flat = mbdp_module._Flat(m, 0.9, 2, None)
    rng = np.random.default_rng(0)
    Vn = rng.normal(size=(2, 2, 2)) * 10  # any continuation values of 2 x 2 next trees
    b = np.array([0.3, 0.7])
    b0, T, O, R = flat_tables(m)
    candidates = [(a, c) for a in range(3) for c in itertools.product(range(2), repeat=2)]
    best = -np.inf
    for (a1, c1), (a2, c2) in itertools.product(candidates, candidates):
        ja = a1 * 3 + a2
        v = b @ R[:, ja]
        for s, s2, o1, o2 in itertools.product(range(2), repeat=4):
            v += 0.9 * b[s] * T[s, ja, s2] * O[ja, s2, o1 * 2 + o2] * Vn[c1[o1], c2[o2], s2]
        best = max(best, v)
    exact = mbdp_module._Backup(flat, Vn, rng, max_maps=4096)
    assert exact.exact and exact.best(b)[0][0] == pytest.approx(best, abs=1e-12)
    ascent = mbdp_module._Backup(flat, Vn, rng, max_maps=1)  # alternating best responses
    assert not ascent.exact and ascent.best(b)[0][0] <= best + 1e-12


def test_three_agents_and_the_ascent_give_exact_values():
    m = dp.models.dectiger(3)
    r = mbdp_search(m, layers=2, width=2, rounds=1, seed=0, max_maps=2)
    assert r.value == pytest.approx(dp.evaluate(m, r.policy), abs=1e-8)
    assert max(r.history) == r.value


@pytest.mark.slow
def test_the_start_is_reproducible_from_its_seed():
    m = dp.models.get("recycling")  # its belief points depend on the samples (seeds 0, 1, 2: 27.75, 26.32, 24.92)
    for seed in (0, 1, 2):
        a, b = (mbdp_search(m, 3, 2, seed=seed, epsilon=0.1) for _ in range(2))
        assert a.history == b.history
        for x, y in zip(a.policy.controllers, b.policy.controllers):
            assert (x.pi == y.pi).all() and (x.lam == y.lam).all() and (x.nu == y.nu).all()


def test_dectiger_start_and_em_from_it():
    m = dp.models.dectiger()
    r = mbdp_search(m, layers=3, width=3, seed=0)
    assert r.value > 10.0  # always listening is -20; EM from random starts mostly stops there
    for c in r.policy.controllers:
        assert check_periodic(c, 3) == 3
        assert set(np.unique(c.pi)) == {0.0, 1.0}  # deterministic
    start = mbdp_start(m, 3, 3, seed=0, epsilon=0.05)
    em = run_em(m, start, max_iter=30)
    assert em.value >= dp.evaluate(m, start) - 1e-9
    assert all(check_periodic(c, 3) == 3 for c in em.policy.controllers)


@pytest.mark.parametrize("options, error, message", [
    (dict(layers=0, width=2), ValueError, "layers must be an integer >= 1, got 0"),
    (dict(layers=2, width=0), ValueError, "width must be an integer >= 1, got 0"),
    (dict(layers=3, width=2, horizon=2), ValueError, r"the horizon \(2\) must be at least the number of layers \(3\)"),
    (dict(layers=2, width=2, rounds=-1), ValueError, "rounds must be an integer >= 0"),
    (dict(layers=2, width=2, heuristics=("policy",)), ValueError, "heuristics must be among"),
    (dict(layers=2, width=2, epsilon=1.0), ValueError, r"epsilon must be a number in \[0, 1\)"),
    (dict(layers=2, width=2, discount=1.0), EvaluationError, "needs a discount in"),
    (dict(layers=2, width=2, memory_limit="1K"), ResourceError,
     r"the joint tables of dectiger \(\|S\| = 2, 9 joint actions, 4 joint observations, 2 agents, width 2\)"),
    (dict(layers=2, width=40, memory_limit="200K"), ResourceError, r"40\^2 = 1600 joint trees"),
])
def test_bad_parameters_are_refused(options, error, message):
    with pytest.raises(error, match=message):
        mbdp_search(dp.models.dectiger(), **options)


def test_box_pushing_start(problems):
    m = dp.load(problems / "boxPushingUAI07.dpomdp", discount=0.9)
    r = mbdp_search(m, layers=3, width=1, rounds=0, seed=0)
    assert r.value == pytest.approx(dp.evaluate(m, r.policy), abs=1e-7)
    assert r.value > 90.0  # plain EM's best of 10 restarts is 59.85 (benchmarks/results/paper.md)


@pytest.mark.parametrize("spec,layers,width", [("dectiger", 3, 3), ("broadcast", 3, 2), ("meeting", 2, 2)])
def test_the_loop_closes_on_the_best_children_by_brute_force(spec, layers, width):
    """MBDP closes the loop from each belief point its last layer was chosen at: for the joint action
    kept there, the children (a layer-0 node per agent and observation) that are best with layer 0's
    tree values as the continuation.  Every children map is enumerated here and valued directly."""
    from decpomdp.models import joint_tables

    m = dp.models.get(spec).with_discount(0.9)
    r = mbdp_search(m, layers, width, rounds=0, seed=0)
    b0, T, O, R = joint_tables(m)
    gamma = m.discount
    V0 = r.trees[-1].values  # horizon-H trees: the controller's layer 0, (W,)*N + (S,)
    n = m.n_agents
    Obs = [a.observation.size for a in m.agents]
    joint_obs = list(itertools.product(*(range(o) for o in Obs)))
    per_agent = [list(itertools.product(range(width), repeat=o)) for o in Obs]
    assert r.loop
    for belief, ja, children in r.loop:
        def value(maps):
            cont = np.array([[V0[tuple(maps[i][o[i]] for i in range(n))][s2] for o in joint_obs]
                             for s2 in range(b0.size)])  # (S', JO)
            return float(belief @ (R[:, ja] + gamma * np.einsum("sx,xo,xo->s", T[:, ja, :], O[ja], cont)))
        values = [value(maps) for maps in itertools.product(*per_agent)]
        chosen = value([tuple(int(x) for x in c) for c in children])
        assert chosen == pytest.approx(max(values), abs=1e-10)
    last = r.layers[-1].successors
    for _, _, children in r.loop:
        for i in range(n):
            assert any(np.array_equal(row, children[i]) for row in last[i])  # the controller uses them
