"""Factored families where locality fails: the recycling team, random coupled
models, and the hand-written baseline policies of these families and of fire fighting.

Values are checked against hand derivations (the two-robot problem, scalar battery recurrences, a
four-state chain written from the rules), the brute-force reference, the other engines and Monte Carlo.
"""

import time

import networkx as nx
import numpy as np
import pytest

import decpomdp as dp
from decpomdp.cli import main
from decpomdp.controllers import PolicyError
from decpomdp.planners import baseline_policy
from decpomdp.planners.baselines import firefighting_baseline, myopic_policy, recycling_team_baseline
from decpomdp.inference import reference_value
from decpomdp.models import random_coupled, random_ndpomdp, recycling_team
from decpomdp.models.builtins.recycling_team import battery_transition

GAMMA = 0.9
SMALL, BIG = "search-small", "search-big"


def uniform_policy(model):
    """Every agent picks each action with equal probability, whatever it observes."""
    return dp.JointPolicy([dp.FSC.uniform(1, a.action.size, a.observation.size) for a in model.agents])


def open_loop(model, action):
    """Every agent always takes ``action`` (a label)."""
    return dp.JointPolicy([dp.FSC.deterministic([a.action.labels.index(action)], [[0] * a.observation.size],
                                                a.action.size) for a in model.agents])


# ------------------------------------------------------------------------------------------------
# the recycling team


def test_two_uncoupled_robots_are_the_two_robot_problem():
    """crowding = dock_sharing = 0, N = 2: the built-in recycling problem, for any policy."""
    team, classic = recycling_team(2, crowding=0.0, dock_sharing=0.0), dp.models.recycling_robots()
    for seed in range(3):
        pol = dp.random_policy(classic, 2, seed=seed)
        assert dp.evaluate(team, pol) == pytest.approx(dp.evaluate(classic, pol), abs=1e-10)
    # The same joint dynamics and rewards, the state split into two batteries (robot 1 most significant).
    b0, T, O, R = dp.inference.reference.flat_tables(team)
    c0, cT, cO, cR = dp.inference.reference.flat_tables(classic)
    assert np.allclose(T, cT, atol=1e-15) and np.allclose(R, cR, atol=1e-12) and np.array_equal(b0, c0)


def test_baseline_on_the_two_robot_problem_by_hand():
    """Search small while high, recharge when low, nobody crowds: no robot is ever rescued, each
    earns 2 per step while high, and P(high) follows p' = 0.7 p + (1 - p) = 1 - 0.3 p from p = 1, so
    p_t = 10/13 + (3/13)(-0.3)^t and V = 2 * 2 * (10/13 / (1 - g) + 3/13 / (1 + 0.3 g)) = 31.496...,
    the two-robot problem's best 2-node value (README)."""
    team = recycling_team(2, crowding=0.0, dock_sharing=0.0)
    by_hand = 4.0 * (10 / 13 / (1 - GAMMA) + 3 / 13 / (1 + 0.3 * GAMMA))
    assert by_hand == pytest.approx(31.49606, abs=1e-5)
    assert dp.evaluate(team, recycling_team_baseline(team)) == pytest.approx(by_hand, abs=1e-10)
    assert dp.evaluate(dp.models.recycling_robots(), recycling_team_baseline(team)) == pytest.approx(by_hand, abs=1e-10)


def test_coupled_baseline_on_two_robots_by_hand():
    """Default coupling, N = 2: the baseline's joint chain over (b1, b2) written from the rules.

    A high robot searches (for a small can: never rescued), a low one recharges.  High stays high
    w.p. 0.7, times 0.8 if the neighbour is searching (is high); a low robot's recharge completes
    w.p. 1, or 0.5 if the neighbour recharges too (is low).  Reward: 2 per high robot."""
    stay_high = {True: 0.7 * 0.8, False: 0.7}      # keyed by "the neighbour is high"
    charged = {True: 1.0, False: 0.5}
    states = [(h1, h2) for h1 in (True, False) for h2 in (True, False)]
    P = np.zeros((4, 4))
    for i, (h1, h2) in enumerate(states):
        p1 = stay_high[h2] if h1 else charged[h2]   # P(robot 1 high next)
        p2 = stay_high[h1] if h2 else charged[h1]
        for j, (n1, n2) in enumerate(states):
            P[i, j] = (p1 if n1 else 1 - p1) * (p2 if n2 else 1 - p2)
    r = np.array([2.0 * (h1 + h2) for h1, h2 in states])
    by_hand = np.linalg.solve(np.eye(4) - GAMMA * P, r)[0]
    m = recycling_team(2)
    assert dp.evaluate(m, recycling_team_baseline(m)) == pytest.approx(by_hand, abs=1e-10)
    assert by_hand == pytest.approx(27.8659, abs=1e-4)


@pytest.mark.parametrize("action", [SMALL, BIG])
def test_open_loop_search_by_scalar_recurrences(action):
    """Three robots on a line that always search: each battery is its own Markov chain (the crowding
    depends on the neighbours' fixed actions), so expected rewards are products of per-robot means.

    Robot i keeps a high battery w.p. h_i = stay * 0.8^(its neighbours); from low it is rescued (and back
    to high) w.p. r.  With p = P(low): p' = (1 - p)(1 - h_i) + p (1 - r); E[no rescue] = 1 - r p.
    Rewards: small cans 2 E[q_i] E[q_neighbours] - 10 (1 - E[q_i]) per robot; big cans 5 prod E[q] over
    each pair and its neighbours (here all three robots)."""
    stay, rescue = (0.7, 0.2) if action == SMALL else (0.5, 0.3)
    h = np.array([stay * 0.8, stay * 0.8 ** 2, stay * 0.8])
    p, value, weight = np.zeros(3), 0.0, 1.0
    for _ in range(600):
        q = 1.0 - rescue * p
        cans = 2.0 * (q[0] * q[1] + q[0] * q[1] * q[2] + q[1] * q[2]) if action == SMALL else 2 * 5.0 * q.prod()
        value += weight * (cans - 10.0 * (1.0 - q).sum())
        p = (1.0 - p) * (1.0 - h) + p * (1.0 - rescue)
        weight *= GAMMA
    m = recycling_team(3)
    assert dp.evaluate(m, open_loop(m, action)) == pytest.approx(value, abs=1e-9)


def test_battery_rules():
    assert battery_transition(0, 1, 1, 0, crowding=0.25).tolist() == pytest.approx([0.525, 0.475])
    assert battery_transition(0, 2, 2, 0, crowding=0.5).tolist() == pytest.approx([0.125, 0.875])
    assert battery_transition(1, 2, 2, 0, crowding=0.5).tolist() == pytest.approx([0.3, 0.7])   # crowding: high only
    assert battery_transition(1, 0, 1, 2, dock_sharing=0.25).tolist() == pytest.approx([0.5625, 0.4375])
    assert battery_transition(0, 0, 0, 2).tolist() == [1.0, 0.0]


def test_recycling_team_structure_and_sizes():
    for n in (2, 3, 4, 5):
        m = recycling_team(n)
        assert m.n_states == 2 ** n and len(m.rewards) == 2 * n - 1
        assert [a.action.size for a in m.agents] == [3] * n and [a.observation.size for a in m.agents] == [2] * n
    m = recycling_team(5)
    assert m.transitions[0].inds == ("b1", "a1", "a2", "b1'") and m.transitions[2].inds == ("b3", "a3", "a2", "a4", "b3'")
    assert m.rewards[2].inds == ("b2", "b3", "b4", "a2", "a3", "a4")
    assert [f.name for f in m.rewards[5:]] == ["R1-2", "R2-3", "R3-4", "R4-5"]
    assert m.rewards[6].inds == ("b1", "b2", "b3", "b4", "a1", "a2", "a3", "a4")
    # Robot 2's reward: all three robots low, 2 searches small, 1 and 3 search big:
    # 2 * 0.8 * 0.7 * 0.7 - 10 * 0.2.
    assert m.rewards[1].data[1, 1, 1, 2, 1, 2] == pytest.approx(2 * 0.8 * 0.49 - 2.0)
    ring = recycling_team(5, ring=True)
    assert ring.transitions[0].inds == ("b1", "a1", "a2", "a5", "b1'") and len(ring.rewards) == 10
    assert ring.name == "recycling-team-5-ring"
    # Two robots: the ring is the line.
    assert recycling_team(2, ring=True).digest() == recycling_team(2).digest()


@pytest.mark.parametrize("bad, message", [
    (dict(n_robots=1), "number of robots >= 2"),
    (dict(n_robots=2.5), "number of robots >= 2"),
    (dict(n_robots=True), "number of robots >= 2"),
    (dict(crowding=-0.1), "crowding must be a number in \\[0, 1\\]"),
    (dict(crowding=1.5), "crowding"),
    (dict(dock_sharing="half"), "dock_sharing must be a number in \\[0, 1\\]"),
])
def test_recycling_team_refuses_bad_parameters(bad, message):
    with pytest.raises(ValueError, match=message):
        recycling_team(**bad)


# ------------------------------------------------------------------------------------------------
# random coupled models


def test_random_coupled_is_deterministic_and_interpolates():
    g = nx.path_graph(4)
    a, b = random_coupled(g, seed=3), random_coupled(g, seed=3)
    assert a.digest() == b.digest() and a.digest() != random_coupled(g, seed=4).digest()
    # The draws do not depend on the coupling: the tables are the mixture of the two extremes.
    lo, hi, mid = (random_coupled(g, seed=3, coupling=c) for c in (0.0, 1.0, 0.25))
    for f0, f1, f in zip(lo.transitions, hi.transitions, mid.transitions):
        assert np.allclose(f.data, 0.75 * f0.data + 0.25 * f1.data, atol=1e-15)
    for group in ("initial", "observations", "rewards"):
        assert all(np.array_equal(x.data, y.data) for x, y in zip(getattr(lo, group), getattr(hi, group)))
    assert [f.inds for f in mid.transitions][1] == ("s1", "s0", "s2", "a1", "s1'")
    # Neighbours' actions too.
    assert random_coupled(g, neighbour_actions=True).transitions[1].inds == ("s1", "s0", "s2", "a1", "a0", "a2", "s1'")


def test_random_ndpomdp_unchanged():
    """The transition-independent generator keeps its draws (its digest for seed 0 on a 3-chain)."""
    m = random_ndpomdp(nx.path_graph(3), seed=0)
    assert [f.inds for f in m.transitions] == [("s0", "a0", "s0'"), ("s1", "a1", "s1'"), ("s2", "a2", "s2'")]
    assert m.name == "random-ndpomdp-3-s0"
    rng = np.random.default_rng(0)
    assert np.array_equal(m.initial[0].data, rng.dirichlet(np.ones(2)))


@pytest.mark.slow
def test_uncoupled_random_model_matches_the_decomposed_engine():
    """coupling = 0: constant along the neighbour axes.  Dropping them gives a transition-independent
    model that the plan decomposes; its value equals the coupled declaration's joint value."""
    m = random_coupled(nx.path_graph(4), seed=2, coupling=0.0)
    flat = dp.DecPOMDP(m.agents, m.states, m.initial, [f.drop_constant() for f in m.transitions],
                       m.observations, m.rewards, discount=m.discount, name="independent")
    assert [f.inds for f in flat.transitions][1] == ("s1", "a1", "s1'")
    pol = dp.random_policy(m, 2, seed=5)
    assert dp.plan(flat, pol).name == "decomposed" and dp.plan(m, pol).name != "decomposed"
    assert dp.evaluate(flat, pol) == pytest.approx(dp.evaluate(m, pol, method="dense"), abs=1e-9)
    coupled = random_coupled(nx.path_graph(4), seed=2)
    assert abs(dp.evaluate(coupled, pol) - dp.evaluate(m, pol)) > 1.0   # the coupling matters


def test_random_coupled_refuses_bad_parameters():
    with pytest.raises(ValueError, match="coupling must be a number in \\[0, 1\\]"):
        random_coupled(nx.path_graph(3), coupling=1.5)
    with pytest.raises(ValueError, match="coupling"):
        random_coupled(nx.path_graph(3), coupling=True)
    with pytest.raises(ValueError, match="has 20 neighbours: its coupled transition table would have"):
        random_coupled(nx.star_graph(20))
    with pytest.raises(ValueError, match="or neighbour_actions=False"):
        random_coupled(nx.star_graph(10), neighbour_actions=True)
    assert random_coupled(nx.star_graph(10)).transitions[0].data.size == 2 ** 13
    with pytest.raises(ValueError, match="n_local_states"):
        random_coupled(nx.path_graph(3), n_local_states=0)
    with pytest.raises(ValueError, match="no agents"):
        random_coupled(nx.Graph())


# ------------------------------------------------------------------------------------------------
# every family: plan, engines, reference, Monte Carlo, baselines

FAMILIES = ["recycling-team", "random-coupled", "firefighting"]


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("n", [3, 4])
def test_locality_fails(family, n):
    m = dp.models.get(f"{family}:{n}")
    p = dp.plan(m, dp.random_policy(m, 2, seed=0))
    assert p.name != "decomposed"
    assert ("decomposed", f"each of the {len(m.rewards)} reward factors can be influenced by the whole model") \
        in p.passed_over


def test_locality_fails_on_rings_and_two_robots():
    for m in (recycling_team(2), recycling_team(4, ring=True), random_coupled(nx.cycle_graph(4), neighbour_actions=True)):
        p = dp.plan(m, dp.random_policy(m, 2, seed=0))
        assert p.name != "decomposed" and p.passed_over[0][0] == "decomposed"
        assert "can be influenced by the whole model" in p.passed_over[0][1]


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
def test_engines_and_reference_agree_on_two_agents(family):
    m = dp.models.get(f"{family}:2")
    for pol in (dp.random_policy(m, 2, seed=1), baseline_policy(m)):
        ref = reference_value(m, pol)
        for method in ("dense", "sparse", "series", "auto"):
            assert dp.evaluate(m, pol, method=method) == pytest.approx(ref, abs=1e-8), method


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["recycling-team:3", "recycling-team:4", "random-coupled:3", "random-coupled:4",
                                  "firefighting:3"])
def test_dense_and_sparse_agree(spec):
    m = dp.models.get(spec)
    for pol in (dp.random_policy(m, 2, seed=2), baseline_policy(m)):
        assert dp.evaluate(m, pol, method="sparse") == pytest.approx(dp.evaluate(m, pol, method="dense"), abs=1e-8)


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["recycling-team:3", "random-coupled:3", "firefighting:3"])
def test_monte_carlo_agrees_with_exact_values(spec):
    m = dp.models.get(spec)
    for k, pol in enumerate((baseline_policy(m), dp.random_policy(m, 2, seed=3))):
        exact = dp.evaluate(m, pol)
        sim = dp.simulate(m, pol, episodes=20000, seed=10 + k)
        assert abs(sim.mean - exact) < 4 * sim.stderr, (exact, sim)
        assert sim.stderr < 0.05 * max(1.0, abs(exact))


#: Exact values (gamma 0.9) of the baseline and of the uniform random policy, N = 2, 3, 4.
EXPECTED = {
    "firefighting": ([-9.2154, -10.2834, -11.5122], [-12.2585, -13.7733, -15.4764]),
    "recycling-team": ([27.8659, 39.9371, 51.8565], [3.8428, 5.9068, 7.9342]),
    "random-coupled": ([78.1498, 123.5349, 181.2587], [67.2665, 102.4665, 156.7005]),
}


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
def test_baselines_beat_the_uniform_random_policy(family):
    for n, want_base, want_uniform in zip((2, 3, 4), *EXPECTED[family]):
        m = dp.models.get(f"{family}:{n}")
        base, rand = dp.evaluate(m, baseline_policy(m)), dp.evaluate(m, uniform_policy(m))
        assert base == pytest.approx(want_base, abs=1e-4) and rand == pytest.approx(want_uniform, abs=1e-4)
        assert base > rand + 2.0
        assert base > dp.evaluate(m, dp.random_policy(m, 2, seed=0))


def test_firefighting_baseline_by_hand():
    """One agent, two houses, two fire levels: the agent stays at a burning house it sees.

    The agent fights house 1 (node 0).  Where it fights, a burning house is put out for sure when
    the other house is not burning (one agent, no burning neighbour) and otherwise w.p. 0.6; the other
    house catches fire w.p. 0.8 from a burning neighbour and keeps burning otherwise w.p. 1 (two levels:
    'rises' clips at the top).  The chain over (node, h1, h2) is written from these rules and the
    observation (flames w.p. 0.2 at level 0, 0.5 at level 1 at the house fought)."""
    m = dp.models.firefighting(1, 2)
    pol = firefighting_baseline(m)

    def house(level, neighbour_burning, fought):
        if fought:
            p_fire = (0.4 if level else 0.0) if neighbour_burning else 0.0
        else:
            p_fire = 1.0 if level else (0.8 if neighbour_burning else 0.0)
        return np.array([1 - p_fire, p_fire])

    p_flames = np.array([0.2, 0.5])
    states = [(n, h1, h2) for n in (0, 1) for h1 in (0, 1) for h2 in (0, 1)]
    P, r = np.zeros((8, 8)), np.zeros(8)
    for i, (n, h1, h2) in enumerate(states):
        n1, n2 = house(h1, h2 > 0, n == 0), house(h2, h1 > 0, n == 1)
        r[i] = -(n1[1] + n2[1])                      # minus the next fire levels, in expectation
        for j, (m_, g1, g2) in enumerate(states):
            seen = p_flames[g1] if n == 0 else p_flames[g2]    # flames at the house fought
            stay = seen if m_ == n else 1 - seen
            P[i, j] = n1[g1] * n2[g2] * stay
    V = np.linalg.solve(np.eye(8) - GAMMA * P, r)
    by_hand = float(np.mean([V[states.index((0, h1, h2))] for h1 in (0, 1) for h2 in (0, 1)]))
    assert dp.evaluate(m, pol) == pytest.approx(by_hand, abs=1e-10)


def test_recycling_baseline_search_big_and_the_myopic_rule():
    m = recycling_team(3)
    big = recycling_team_baseline(m, search=BIG)
    assert [int(c.pi[0].argmax()) for c in big.controllers] == [2, 2, 2]
    assert dp.evaluate(m, big) == pytest.approx(34.6528, abs=1e-4)
    with pytest.raises(PolicyError, match="search must be"):
        recycling_team_baseline(m, search="nap")
    # The myopic rule by brute force on a 2-agent random model: E[R | a1, a2] under b0, then each
    # agent's action maximising the mean over the other's.
    r = dp.models.get("random-coupled:2")
    b1, b2 = r.initial[0].data, r.initial[1].data
    R = np.einsum("xyab,x,y->ab", r.rewards[0].data, b1, b2)
    pol = myopic_policy(r)
    assert [int(c.pi[0].argmax()) for c in pol.controllers] == [int(R.mean(1).argmax()), int(R.mean(0).argmax())]
    assert [c.size for c in pol.controllers] == [1, 1]


def test_baseline_policy_refuses_other_families():
    with pytest.raises(PolicyError, match="no baseline policy for model dectiger"):
        baseline_policy("dectiger")
    with pytest.raises(PolicyError, match="is not a fire fighting model"):
        firefighting_baseline(recycling_team(2))
    with pytest.raises(PolicyError, match="is not a recycling team model"):
        recycling_team_baseline(dp.models.firefighting(2))
    with pytest.raises(dp.ModelError, match="must be >= 2"):
        baseline_policy("recycling-team:1")


# ------------------------------------------------------------------------------------------------
# scale and the registry


@pytest.mark.parametrize("build", [lambda: recycling_team(50), lambda: recycling_team(50, ring=True),
                                   lambda: random_coupled(nx.path_graph(50), seed=1),
                                   lambda: random_coupled(nx.path_graph(50), neighbour_actions=True)])
def test_fifty_agents_are_declared_fast(build):
    start = time.perf_counter()
    m = build()
    baseline = baseline_policy(m)
    elapsed = time.perf_counter() - start
    assert m.n_agents == 50 and m.n_states == 2 ** 50 and len(baseline.controllers) == 50
    assert max(f.data.size for f in m.transitions + m.rewards) <= 1296
    assert elapsed < 1.5, elapsed


def test_registry_and_cli(capsys):
    m = dp.models.get("recycling-team:5")
    assert m.n_agents == 5 and m.digest() == recycling_team(5).digest()
    assert dp.models.get("recycling-team").n_agents == 3
    r = dp.models.get("random-coupled:6", discount=0.95)
    assert r.discount == 0.95 and r.digest() == random_coupled(nx.path_graph(6), seed=0, discount=0.95).digest()
    for spec in ("recycling-team:1", "random-coupled:1", "random-coupled:x"):
        with pytest.raises(dp.ModelError):
            dp.models.get(spec)
    assert {"recycling-team", "random-coupled"} <= set(dp.models.names())
    assert main(["info", "--list"]) == 0
    listing = capsys.readouterr().out
    assert "recycling-team" in listing and "random-coupled" in listing
    assert main(["info", "recycling-team:4"]) == 0
    out = capsys.readouterr().out
    assert "16 (b1:2 x b2:2 x b3:2 x b4:2)" in out and "(7 factors)" in out
