"""The point-based periodic search: one agent's backup against brute force, the occupancies against
the exact value, the search against its MBDP start and decpomdp evaluate."""

import itertools

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.planners.mbdp import _Flat, _Gathered, _Periodic, _start, mbdp_search
from decpomdp.planners.point_periodic import (_AgentBackup, edge_beliefs, occupancies, point_periodic_search)


def random_layers(flat, layers, width, rng):
    acts = [[rng.integers(a, size=width) for a in flat.A] for _ in range(layers)]
    succ = [[rng.integers(width, size=(width, o)) for o in flat.O] for _ in range(layers)]
    return acts, succ


@pytest.mark.parametrize("name,agent", [("dectiger", 0), ("dectiger", 1), ("dectiger:3", 1), ("recycling-team:3", 2)])
def test_an_agent_s_backup_is_its_best_node_over_every_action_and_successors(name, agent):
    """At random beliefs over (the others' nodes, state), the backup's node is the best of every
    (action, successor per observation) of the agent, each valued by MBDP's own layer backup."""
    m = dp.models.get(name)
    rng = np.random.default_rng(3)
    width = 2
    flat = _Flat(m, 0.9, width, None)
    acts, succ = random_layers(flat, 2, width, rng)
    V = _Periodic(flat, acts, succ).values()
    backup = _AgentBackup(flat, acts[0], succ[0], V[1], agent)
    # Every node of the agent: a layer whose agent `agent` has all of them, the others their own nodes.
    nodes = list(itertools.product(range(flat.A[agent]), itertools.product(range(width), repeat=flat.O[agent])))
    layer_a = [a if i != agent else np.array([a_ for a_, _ in nodes]) for i, a in enumerate(acts[0])]
    layer_s = [s if i != agent else np.array([mp for _, mp in nodes]) for i, s in enumerate(succ[0])]
    table = _Gathered(flat, layer_a, layer_s, [width] * m.n_agents).values(V[1])  # (.., C at agent, .., S)
    alphas = np.moveaxis(table, agent, 0).reshape(len(nodes), -1, flat.S)  # (C, others, S)
    beliefs = rng.dirichlet(np.ones(alphas.shape[1] * flat.S), size=5).reshape(5, -1, flat.S)
    found = backup.best(beliefs)
    for b, (value, action, successors) in zip(beliefs, found):
        scores = np.einsum("qs,cqs->c", b, alphas)
        assert value == pytest.approx(scores.max(), abs=1e-10)
        assert np.einsum("qs,qs->", b, backup.alpha(action, successors)) == pytest.approx(value, abs=1e-10)


def test_occupancies_price_the_rewards_at_the_exact_value_and_edges_carry_them():
    """V(b0) = sum of occupancy x reward over every layer, joint node and state; the edges into a
    layer carry all of its occupancy (and the start, mass 1, into layer 0)."""
    m = dp.models.get("firefighting:3")
    rng = np.random.default_rng(0)
    flat = _Flat(m, 0.9, 2, None)
    acts, succ = random_layers(flat, 3, 2, rng)
    layers = [_Gathered(flat, acts[k], succ[k], [2, 2, 2]) for k in range(3)]
    V = _Periodic(flat, acts, succ).values()
    start, value = _start(flat, V[0])
    D = occupancies(flat, layers, start)
    priced = sum(float((D[k] * layers[k].R).sum()) for k in range(3))
    policy = dp.JointPolicy([dp.controllers.periodic_from_choices(np.stack([acts[k][i] for k in range(3)]),
                                                                  np.stack([succ[k][i] for k in range(3)]),
                                                                  flat.A[i], start=start[i]) for i in range(3)])
    assert priced == pytest.approx(dp.evaluate(m, policy), abs=1e-8) == pytest.approx(value, abs=1e-8)
    assert sum(float(d.sum()) for d in D) == pytest.approx(1 / (1 - 0.9), abs=1e-8)
    for k in range(3):
        for agent in range(3):
            edges, mass, beliefs = edge_beliefs(flat, layers, D, agent, k, start)
            assert mass.sum() == pytest.approx(D[k].sum(), abs=1e-9)
            assert len(edges) == 2 * flat.O[agent] + (k == 0)
            live = mass > 0
            assert np.allclose(beliefs[live].reshape(live.sum(), -1).sum(axis=1), 1.0)


@pytest.mark.parametrize("name,width", [("dectiger", 3), ("recycling", 2), ("dectiger:3", 5)])
def test_the_search_only_rises_from_its_mbdp_start_and_its_value_is_evaluate_s(name, width):
    m = dp.models.get(name)
    r = point_periodic_search(m, 3, width, seed=0)
    assert r.value >= r.start_value - 1e-12
    assert [c.size for c in r.policy.controllers] == [3 * width] * m.n_agents
    assert r.value == pytest.approx(dp.evaluate(m, r.policy), abs=1e-8)
    assert list(r.history) == sorted(r.history)
    if width ** m.n_agents <= 100:  # the start is MBDP's own at this width: at least as good
        search = mbdp_search(m, 3, width, seed=0, rounds=2)
        assert r.start_width == width and r.start_value == pytest.approx(search.value, abs=1e-9)
    else:
        assert r.start_width < width  # wider than MBDP affords with this many agents


def test_the_search_improves_on_its_start_where_the_start_is_weak():
    """Dec-Tiger, 3 layers of 4: the MBDP start is the always-listen value -20; the backups reach 13.45."""
    m = dp.models.dectiger()
    r = point_periodic_search(m, 3, 4, seed=0)
    assert r.start_value == pytest.approx(-20.0, abs=1e-6) and r.value == pytest.approx(13.4486, abs=1e-4)


def test_the_planner_s_width_is_not_cut_by_joint_trees():
    from decpomdp.planners import PeriodicPlanner, PointPeriodicPlanner
    m, s = dp.models.get("firefighting:3"), dp.Settings(nodes=4)
    assert PeriodicPlanner(3, 1).width_for(m, s) == 4 and PointPeriodicPlanner(3, 1).width_for(m, s) == 5
    with pytest.raises(ValueError, match="layers must be an integer >= 2, got 1"):
        point_periodic_search(m, 1, 2)
