"""Looped policy trees: the controller of a tree, the horizon its budget allows, the exhaustive
search against an independent enumeration, and the hand-derived three-agent Dec-Tiger policy it
must contain ("listen twice, open the door opposite to the side heard twice, else listen once
more": 19.0822 where EM ends at -16.67)."""

import itertools

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.files import ResourceError
from decpomdp.inference import reference_value
from decpomdp.planners import LoopedTreesPlanner, looped_tree, register_planner, unregister_planner
from decpomdp.planners import looped_trees
from decpomdp.planners.looped_trees import TREE_BUDGET, TREE_WORK, LoopedTreeValues, search_horizon, tree_nodes

LISTEN, OPEN_LEFT, OPEN_RIGHT = 0, 1, 2
#: Breadth first: listen; listen, listen; then (left, left) open right, mixed listen, (right, right) open left.
TWICE_THEN_OPEN = [LISTEN, LISTEN, LISTEN, OPEN_RIGHT, LISTEN, LISTEN, OPEN_LEFT]


def test_a_looped_tree_branches_breadth_first_and_its_leaves_return_to_the_root():
    c = looped_tree(TWICE_THEN_OPEN, observations=2, n_actions=3)
    assert c.size == tree_nodes(3, 2) == 7
    assert c.pi.argmax(axis=1).tolist() == TWICE_THEN_OPEN and c.pi.max(axis=1).tolist() == [1.0] * 7
    assert c.lam.argmax(axis=2).tolist() == [[1, 2], [3, 4], [5, 6], [0, 0], [0, 0], [0, 0], [0, 0]]
    assert c.nu.tolist() == [1.0] + [0.0] * 6


@pytest.mark.slow
def test_listening_twice_then_opening_is_worth_19_08_on_three_agent_dectiger():
    m = dp.models.dectiger(3)
    c = looped_tree(TWICE_THEN_OPEN, 2, 3)
    value = reference_value(m, dp.JointPolicy([c] * 3))
    assert value == pytest.approx(19.0822, abs=1e-4)
    assert dp.evaluate(m, dp.JointPolicy([c] * 3)) == pytest.approx(value, abs=1e-9)


def test_the_default_budget_searches_horizon_3_on_three_agent_dectiger_so_it_contains_that_policy():
    m = dp.models.dectiger(3)
    assert search_horizon(m, [(0, 1, 2)]) == 3  # 3 ** 7 = 2187 trees within the budget
    assert 3 ** 7 <= TREE_BUDGET < 3 ** 15
    assert search_horizon(m, [(0,), (1,), (2,)]) == 1  # untied, horizon 2 is 27 ** 3 = 19683 candidates
    # Five agents: horizon 3's 2187 trees would each solve over 2 x 7^5 entries, past the work limit.
    five = dp.models.dectiger(5)
    assert search_horizon(five, [tuple(range(5))]) == 2
    assert 3 ** 7 * 2 * 7 ** 5 > TREE_WORK >= 3 ** 3 * 2 * 3 ** 5


def test_the_search_finds_the_best_looped_tree_that_an_independent_enumeration_finds():
    m = dp.models.dectiger().with_discount(0.8)
    register_planner("looped-trees-test", LoopedTreesPlanner(budget=27))
    try:
        r = dp.solve(m, algorithm="looped-trees-test", restarts=1, bounds=False, max_iter=0)
    finally:
        unregister_planner("looped-trees-test")
    trees = [reference_value(m, dp.JointPolicy([looped_tree(a, 2, 3)] * 2))
             for a in itertools.product(range(3), repeat=3)]
    best_tree = [h for h in r.history if h.phase == "trees"][-1]
    assert best_tree.value == pytest.approx(max(trees), abs=1e-9)
    assert r.value >= best_tree.value - 1e-12  # the sweeps never lower it
    assert r.value == pytest.approx(reference_value(m, r.policy), abs=1e-9)
    assert r.policy.ties == [(0, 1)]


@pytest.mark.parametrize("spec,horizon", [("dectiger:3", 3), ("dectiger", 3), ("broadcast", 2), ("meeting", 2),
                                          ("firefighting:3", 2)])
def test_the_fast_pass_equals_evaluate_of_the_looped_controllers(spec, horizon):
    m = dp.models.get(spec)
    values = LoopedTreeValues(m, horizon)
    rng = np.random.default_rng(7)
    for _ in range(6):
        trees = [rng.integers(0, a.action.size, tree_nodes(horizon, a.observation.size)) for a in m.agents]
        policy = dp.JointPolicy([looped_tree(t, a.observation.size, a.action.size) for t, a in zip(trees, m.agents)])
        assert values(trees) == pytest.approx(dp.evaluate(m, policy), abs=1e-9)


def test_past_the_memory_limit_the_search_evaluates_each_tree_by_the_plan_to_the_same_result(monkeypatch):
    m = dp.models.dectiger().with_discount(0.8)
    register_planner("looped-trees-test-2", LoopedTreesPlanner(budget=27))
    try:
        fast = dp.solve(m, algorithm="looped-trees-test-2", restarts=1, bounds=False, max_iter=0)
        monkeypatch.setattr(looped_trees, "check_memory", lambda *a, **k: (_ for _ in ()).throw(
            ResourceError("refused for the test")))
        with pytest.raises(ResourceError):
            LoopedTreeValues(m, 2)
        slow = dp.solve(m, algorithm="looped-trees-test-2", restarts=1, bounds=False, max_iter=0)
    finally:
        unregister_planner("looped-trees-test-2")
    assert slow.value == fast.value
    assert [h.value for h in slow.history][-1] == [h.value for h in fast.history][-1]
