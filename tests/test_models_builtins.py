"""Acceptance tests on every built-in model: fast tables equal the brute-force
enumeration, exact evaluation equals the reference evaluator and Monte Carlo,
the two linear solvers agree, and values and table entries derived by hand
from each problem's rules."""

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.models import get as resolve_model
from decpomdp.inference import flat_tables, reference_value
from decpomdp.models import BUILTINS, joint_tables
from decpomdp.models.builtins.broadcast import SEND, WAIT
from decpomdp.models.builtins.recycling import BIG, RECHARGE, SMALL

BUILDERS = {
    "dectiger": lambda: dp.models.dectiger(),
    "dectiger-3": lambda: dp.models.dectiger(3),
    "dectiger-4": lambda: dp.models.dectiger(4),
    "broadcast": lambda: dp.models.broadcast_channel(),
    "recycling": lambda: dp.models.recycling_robots(),
    "meeting": lambda: dp.models.meeting_grid(2),
    "meeting-3": lambda: dp.models.meeting_grid(3),
}
_MODELS: dict = {}


def model(name):
    """Built models, shared across tests (they are immutable)."""
    if name not in _MODELS:
        _MODELS[name] = BUILDERS[name]()
    return _MODELS[name]


SEEDS = range(5)
CASES = [(name, seed) for name in BUILDERS for seed in SEEDS]


def constant(action, n_actions, n_obs):
    """A one-node controller that always takes ``action``."""
    return dp.FSC.deterministic([action], [[0] * n_obs], n_actions=n_actions)


# -- tables ---------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", BUILDERS)
def test_fast_tables_equal_enumeration(name):
    m = model(name)
    fast = joint_tables(m)
    slow = flat_tables(m)
    for label, x, y in zip(("b0", "T", "O", "R"), fast, slow):
        assert x.shape == y.shape, label
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12, err_msg=label)
    b0, T, O, R = fast
    np.testing.assert_allclose(b0.sum(), 1.0, atol=1e-12)
    np.testing.assert_allclose(T.sum(axis=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(O.sum(axis=2), 1.0, atol=1e-12)
    assert np.all(T >= 0) and np.all(O >= 0)


@pytest.mark.parametrize("name", BUILDERS)
def test_builtin_names_and_registry(name):
    m = model(name)
    assert m.name == name
    assert [a.action.name for a in m.agents] == [f"a{i + 1}" for i in range(m.n_agents)]
    assert [a.observation.name for a in m.agents] == [f"o{i + 1}" for i in range(m.n_agents)]
    assert [v.name for v in m.states] == ["s"]
    assert m.discount == 0.9


def test_registry_and_cli_names():
    assert {"dectiger", "broadcast", "recycling", "meeting"} <= set(BUILTINS)
    assert resolve_model("broadcast").name == "broadcast"
    assert resolve_model("recycling").name == "recycling"
    assert resolve_model("meeting").n_states == 16
    assert resolve_model("meeting:3").n_states == 81
    assert resolve_model("meeting:3", discount=0.95).discount == 0.95


def test_discount_argument():
    for builder in (dp.models.broadcast_channel, dp.models.recycling_robots):
        assert builder(discount=0.95).discount == 0.95
    assert dp.models.meeting_grid(3, discount=0.8).discount == 0.8


# -- exact evaluation vs reference, solvers, Monte Carlo ---------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name, seed", CASES)
def test_exact_equals_reference(name, seed):
    m = model(name)
    pol = dp.random_policy(m, nodes=2, seed=seed)
    assert dp.evaluate(m, pol) == pytest.approx(reference_value(m, pol), abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("name, seed", CASES)
def test_iterative_equals_dense(name, seed):
    m = model(name)
    pol = dp.random_policy(m, nodes=2, seed=seed)
    dense = dp.value_function(m, pol, method="dense")
    iterative = dp.value_function(m, pol, method="series")
    assert iterative.value == pytest.approx(dense.value, abs=1e-9)
    np.testing.assert_allclose(iterative.table, dense.table, rtol=0, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("name, seed", CASES)
def test_monte_carlo_agrees_with_exact(name, seed):
    m = model(name)
    pol = dp.random_policy(m, nodes=2, seed=seed)
    exact = dp.evaluate(m, pol)
    result = dp.simulate(m, pol, episodes=20000, seed=1000 + seed)
    gamma = m.discount
    assert result.episodes == 20000
    assert gamma ** result.horizon < 1e-4
    lo, hi = m.reward_range()
    truncation = gamma ** result.horizon * max(abs(lo), abs(hi)) / (1 - gamma)
    assert result.stderr > 0
    assert abs(result.mean - exact) <= 4 * result.stderr + truncation


# -- hand-derived values ---------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_n_agent_tiger_always_listen(n):
    # Everyone listens forever: reward -n per step.
    m = dp.models.dectiger(n)
    pol = dp.JointPolicy([constant(0, 3, 2)] * n)
    assert dp.evaluate(m, pol) == pytest.approx(-n / (1 - 0.9), abs=1e-9)


def test_broadcast_one_agent_always_sends():
    m = model("broadcast")
    # Agent 1 sends every step, agent 2 waits: a delivery whenever agent 1's
    # buffer is full; it is full at t = 0 and refills with 0.9 after each send.
    pol = dp.JointPolicy([constant(SEND, 2, 2), constant(WAIT, 2, 2)])
    assert dp.evaluate(m, pol) == pytest.approx(1 + 0.9 * 0.9 / (1 - 0.9), abs=1e-9)
    # Agent 2 (arrival probability 0.1) sends instead.
    pol = dp.JointPolicy([constant(WAIT, 2, 2), constant(SEND, 2, 2)])
    assert dp.evaluate(m, pol) == pytest.approx(1 + 0.1 * 0.9 / (1 - 0.9), abs=1e-9)


def test_broadcast_nobody_or_everybody_sends():
    m = model("broadcast")
    for action in (SEND, WAIT):
        pol = dp.JointPolicy([constant(action, 2, 2)] * 2)
        assert dp.evaluate(m, pol) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.slow
def test_broadcast_alternating_senders():
    # Agent 1 sends at even steps, agent 2 at odd steps.  Both buffers start
    # full, so t = 0 and t = 1 deliver.  Later, the sender's buffer was emptied
    # two steps ago and had two chances to refill: P(full) = 1 - 0.1**2 for
    # agent 1 (even t >= 2) and 1 - 0.9**2 for agent 2 (odd t >= 3).
    m = model("broadcast")
    g = 0.9
    alternate = lambda first: dp.FSC.deterministic([first, 1 - first], [[1, 1], [0, 0]], n_actions=2)
    pol = dp.JointPolicy([alternate(SEND), alternate(WAIT)])
    expected = 1 + g + g**2 / (1 - g**2) * ((1 - 0.1**2) + g * (1 - 0.9**2))
    assert dp.evaluate(m, pol) == pytest.approx(expected, abs=1e-9)
    assert dp.simulate(m, pol, episodes=20000, seed=0).mean == pytest.approx(expected, abs=0.05)


def test_recycling_recharging_forever_is_worth_nothing():
    m = model("recycling")
    pol = dp.JointPolicy([constant(RECHARGE, 3, 2)] * 2)
    assert dp.evaluate(m, pol) == pytest.approx(0.0, abs=1e-12)


def test_recycling_one_robot_searches_small_cans():
    # Robot 1 recharges (battery always high, no reward); robot 2 searches for
    # small cans.  Robot 2 earns 2 when high; when low it finds a can (2) with
    # probability 0.8 and is rescued (-10) with probability 0.2: -0.4.
    # V_H = 2 + g (0.7 V_H + 0.3 V_L),  V_L = -0.4 + g (0.2 V_H + 0.8 V_L).
    # With g = 0.9, Cramer's rule gives V_H = 0.452 / 0.055 = 452/55.
    m = model("recycling")
    pol = dp.JointPolicy([constant(RECHARGE, 3, 2), constant(SMALL, 3, 2)])
    assert dp.evaluate(m, pol) == pytest.approx(452 / 55, abs=1e-9)
    g = 0.7
    v_high = (2 * (1 - 0.8 * g) - 0.3 * g * 0.4) / ((1 - 0.7 * g) * (1 - 0.8 * g) - 0.3 * g * 0.2 * g)
    assert dp.evaluate(m, pol, discount=g) == pytest.approx(v_high, abs=1e-9)


def test_meeting_robots_that_stay_never_meet():
    for n in (2, 3):
        m = model("meeting" if n == 2 else "meeting-3")
        pol = dp.JointPolicy([constant(4, 5, m.agents[0].observation.size)] * 2)
        assert dp.evaluate(m, pol) == pytest.approx(0.0, abs=1e-12)


# -- table entries from the problems' rules ----------------------------------------------


def test_broadcast_tables_by_hand():
    b0, T, O, R = joint_tables(model("broadcast"))
    S00, S01, S10, S11 = range(4)
    ja = lambda a1, a2: 2 * a1 + a2
    np.testing.assert_array_equal(b0, [0, 0, 0, 1])
    # Both send: both buffers emptied, then refilled with 0.9 / 0.1.
    for s in range(4):
        np.testing.assert_allclose(T[s, ja(SEND, SEND)], [0.1 * 0.9, 0.1 * 0.1, 0.9 * 0.9, 0.9 * 0.1], atol=1e-15)
    np.testing.assert_allclose(T[S11, ja(WAIT, WAIT)], [0, 0, 0, 1])
    np.testing.assert_allclose(T[S01, ja(WAIT, SEND)], [0.1 * 0.9, 0.1 * 0.1, 0.9 * 0.9, 0.9 * 0.1], atol=1e-15)
    np.testing.assert_allclose(T[S10, ja(WAIT, SEND)], [0, 0, 0.9, 0.1], atol=1e-15)
    # Collision observed by each agent with 0.9 after both sent, else 0.1.
    np.testing.assert_allclose(O[ja(SEND, SEND), S00], [0.81, 0.09, 0.09, 0.01], atol=1e-15)
    for a in (ja(SEND, WAIT), ja(WAIT, SEND), ja(WAIT, WAIT)):
        np.testing.assert_allclose(O[a, S11], [0.01, 0.09, 0.09, 0.81], atol=1e-15)
    expected_R = np.zeros((4, 4))
    expected_R[[S10, S11], ja(SEND, WAIT)] = 1
    expected_R[[S01, S11], ja(WAIT, SEND)] = 1
    np.testing.assert_array_equal(R, expected_R)


def test_recycling_tables_by_hand():
    b0, T, O, R = joint_tables(model("recycling"))
    HH, HL, LH, LL = range(4)
    ja = lambda a1, a2: 3 * a1 + a2
    np.testing.assert_array_equal(b0, [1, 0, 0, 0])
    np.testing.assert_allclose(T[LL, ja(SMALL, SMALL)], [0.04, 0.16, 0.16, 0.64], atol=1e-15)
    np.testing.assert_allclose(T[HH, ja(SMALL, BIG)], [0.35, 0.35, 0.15, 0.15], atol=1e-15)
    np.testing.assert_allclose(T[LL, ja(RECHARGE, RECHARGE)], [1, 0, 0, 0])
    # Observations: each robot sees its own battery.
    for s, (o1, o2) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        for a in range(9):
            assert O[a, s, 2 * o1 + o2] == 1.0
    assert R[HH, ja(BIG, BIG)] == pytest.approx(5.0)
    assert R[HH, ja(BIG, RECHARGE)] == 0.0
    assert R[HH, ja(SMALL, SMALL)] == pytest.approx(4.0)
    assert R[HH, ja(SMALL, BIG)] == pytest.approx(2.0)
    # Robot 2 low searching for the big can with robot 1: rescued w.p. 0.3.
    assert R[HL, ja(BIG, BIG)] == pytest.approx(0.7 * 5 - 0.3 * 10, abs=1e-12)
    # Both low, both small: any rescue voids the cans, -10 per rescued robot.
    assert R[LL, ja(SMALL, SMALL)] == pytest.approx(0.64 * 4 - 0.32 * 10 - 0.04 * 20, abs=1e-12)
    assert R[LH, ja(SMALL, RECHARGE)] == pytest.approx(0.8 * 2 - 0.2 * 10, abs=1e-12)


def test_meeting_2x2_tables_by_hand():
    b0, T, O, R = joint_tables(model("meeting"))
    up, down, left, right, stay = range(5)
    ja = lambda a1, a2: 5 * a1 + a2
    state = lambda c1, c2: 4 * c1 + c2
    # Robot 1 in the top-right square (1), robot 2 in the bottom-left (2).
    assert b0[state(1, 2)] == 1.0 and b0.sum() == 1.0
    # Robot 2 moving down from the top-left: intended 0.6; up, left, stay keep
    # it there (0.3); right 0.1.  Robot 1 stays.
    row = T[state(0, 0), ja(stay, down)]
    np.testing.assert_allclose(row[[state(0, 2), state(0, 0), state(0, 1)]], [0.6, 0.3, 0.1], atol=1e-15)
    assert row.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(T[state(3, 3), ja(stay, stay)], np.eye(16)[state(3, 3)])
    # Reward: probability of being on the same square after the step.
    assert R[state(0, 0), ja(stay, stay)] == 1.0
    assert R[state(0, 0), ja(up, up)] == pytest.approx(0.8**2 + 0.1**2 + 0.1**2)
    assert R[state(0, 3), ja(stay, stay)] == 0.0
    assert R[state(0, 1), ja(stay, left)] == pytest.approx(0.6)
    # Observation: which column each robot is in (left column -> 0).
    for c1 in range(4):
        for c2 in range(4):
            assert O[ja(up, up), state(c1, c2), 2 * (c1 % 2) + (c2 % 2)] == 1.0


def test_meeting_grid_rules_on_3x3():
    m = model("meeting-3")
    b0, T, O, R = joint_tables(m)
    assert m.agents[0].observation.labels == ("nnnnnynnn", "nnnynynnn", "nnnynnnnn")
    assert m.agents[0].action.labels == ("up", "down", "left", "right", "stay")
    assert m.n_states == 81
    assert b0[2 * 9 + 6] == 1.0  # robot 1 at top-right (2), robot 2 at bottom-left (6)
    up, stay = 0, 4
    ja = lambda a1, a2: 5 * a1 + a2
    state = lambda c1, c2: 9 * c1 + c2
    # From the centre (4) moving up: 1 with 0.6; 3, 5, 7 and staying 0.1 each.
    row = T[state(0, 4), ja(stay, up)]
    np.testing.assert_allclose(row[[state(0, c) for c in (1, 3, 5, 7, 4)]], [0.6, 0.1, 0.1, 0.1, 0.1], atol=1e-15)
    # From the top-left corner moving up: blocked, so 0.6 + 0.1 (left) + 0.1 (stay).
    row = T[state(0, 0), ja(stay, up)]
    np.testing.assert_allclose(row[[state(0, c) for c in (0, 1, 3)]], [0.8, 0.1, 0.1], atol=1e-15)
    for c in range(9):
        assert O[0, state(c, c), 3 * (c % 3) + (c % 3)] == 1.0  # column 0, 1, 2 -> obs 0, 1, 2
    assert R[state(4, 4), ja(stay, stay)] == 1.0


@pytest.mark.parametrize("n", [2, 3, 4])
def test_meeting_grid_general_n(n):
    m = dp.models.meeting_grid(n)
    assert m.n_states == n**4
    assert m.agents[1].observation.size == (2 if n == 2 else 3)
    b0, T, O, R = joint_tables(m)
    np.testing.assert_allclose(T.sum(axis=2), 1.0, atol=1e-12)
    # The robots move independently and identically: swapping them
    # (s = c1 n^2 + c2 -> c2 n^2 + c1, and the joint action) is a symmetry.
    cells, k = n * n, 5
    swap = np.arange(n**4).reshape(cells, cells).T.reshape(-1)
    swap_a = np.arange(k * k).reshape(k, k).T.reshape(-1)
    np.testing.assert_allclose(T[swap][:, swap_a][:, :, swap], T, atol=1e-15)
    np.testing.assert_allclose(R[swap][:, swap_a], R, atol=1e-15)
    # The reward is a probability of meeting.
    assert R.min() >= 0 and R.max() <= 1 + 1e-12


def test_meeting_grid_rejects_small_n():
    with pytest.raises(ValueError, match="at least 2, got 1"):
        dp.models.meeting_grid(1)


def test_arguments_in_the_wrong_order_get_a_model_error_naming_them():
    from decpomdp.dbn import Factor, Variable
    agent = dp.Agent("0", Variable("a0", ["x", "y"]), Variable("o0", ["c", "d"]))
    s = Variable("s", ["l", "r"])
    with pytest.raises(dp.ModelError, match=r"agents\[0\] is a Variable, not an Agent"):
        dp.DecPOMDP([s], [agent], [], [], [], [], 0.9)
    with pytest.raises(dp.ModelError, match=r"transitions\[0\] is a ndarray, not a Factor"):
        dp.DecPOMDP([agent], [s], [Factor([0.5, 0.5], ["s"], children=["s"])], [np.eye(2)], [], [], 0.9)
