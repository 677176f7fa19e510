"""The factored (Boyen-Koller) engine: approximate messages over clusters.

* With one cluster holding every variable it is exact: its likelihood, value
  and expected counts equal the dense engine's to 1e-10 (Moore, Mealy, 3 agents
  with unequal controllers, several state variables).
* With finer clusters its forward marginals stay normalised, its counts are
  ``theta * dL/dtheta`` of its own likelihood (against central differences
  along the simplex), they feed the generic M-step, and EM raises the
  approximate likelihood at every iteration.
* Its values approximate the exact ones on small fire fighting and Monte
  Carlo agrees with it on a model too large for the exact engines.
* The plan picks it past the exact bound and says so with the sizes; the CLI
  prints the engine and clusters; the result file says which value is exact
  and which is estimated; bad clusters get clear errors.
"""

import json

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.cli import main
from decpomdp.em import m_step
from decpomdp.inference import reward_scale
from decpomdp.inference.clusters import ClusterError, check_clusters, default_clusters, parse_clusters
from decpomdp.inference.engines.factored import EXACT_LIMIT, FactoredEngine, forward_steps
from builders import assert_counts_close, fast_first

GAMMA = 0.9


def engines(model, policy, clusters):
    return FactoredEngine(model, policy, clusters), dp.plan(model, policy, "dense").engine


CASES = [
    ("dectiger", 2, "moore"),
    ("firefighting:2", 2, "moore"),
    ("firefighting:2", 2, "mealy"),
    ("recycling", 3, "moore"),
    ("firefighting:3", (2, 1, 3), "moore"),
    ("recycling-team:3", 2, "moore"),
]


@pytest.mark.parametrize("name,nodes,kind", fast_first(CASES))
def test_one_cluster_of_everything_equals_the_dense_engine(name, nodes, kind):
    m = dp.models.get(name)
    for seed in range(2):
        pol = dp.random_policy(m, nodes, seed=seed, kind=kind)
        approx, dense = engines(m, pol, "joint")
        assert len(approx.clusters) == 1
        scale = reward_scale(m, GAMMA)
        a, d = approx.e_step(pol, scale), dense.e_step(pol, scale)
        assert a.likelihood == pytest.approx(d.likelihood, abs=1e-12)
        assert a.value == pytest.approx(d.value, abs=1e-9)
        assert approx.value(pol, scale) == pytest.approx(dp.evaluate(m, pol), abs=1e-9)
        assert_counts_close(a.counts, d.counts, atol=1e-10)


def test_default_clusters_follow_the_agents_actions():
    m = dp.models.firefighting(3)
    pol = dp.random_policy(m, 2, seed=0)
    # Agent i fights at houses i and i+1: its nodes go with house i.
    assert default_clusters(m, pol) == (("h1", "n_1"), ("h2", "n_2"), ("h3", "n_3"), ("h4",))
    t = dp.models.get("recycling-team:3")
    names = [v.name for v in t.states]
    clusters = default_clusters(t, dp.random_policy(t, 2, seed=0))
    assert [c[0] for c in clusters] == names and all(len(c) == 2 for c in clusters)


@pytest.mark.slow
def test_finer_clusters_keep_normalised_marginals_and_feed_the_m_step():
    m = dp.models.firefighting(3)
    pol = dp.random_policy(m, 2, seed=3)
    engine = FactoredEngine(m, pol)
    net = engine.network
    tables = net.tables(pol)
    mus, expected, _ = net.trajectory(tables, net.rewards_pi(tables, reward_scale(m, GAMMA).span), GAMMA)
    assert 2 < len(mus) <= forward_steps(GAMMA) + 1
    for mu in mus:
        for marginal, shape in zip(mu, net.cluster_shapes):
            assert marginal.shape == shape
            assert marginal.min() >= 0.0
            assert marginal.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all((expected >= -1e-15) & (expected <= 1.0 + 1e-12))  # rescaled rewards are in [0, 1]
    e = engine.e_step(pol, reward_scale(m, GAMMA))
    new = m_step(pol, e.counts)
    for before, after in zip(pol.controllers, new.controllers):
        for name in ("nu", "pi", "lam"):
            table = getattr(after, name)
            assert table.shape == getattr(before, name).shape
            np.testing.assert_allclose(table.sum(axis=-1), 1.0, atol=1e-12)


def _directional(net, tables, kind, j, index, other, span, eps=1e-6):
    """Central difference of the approximate likelihood moving mass ``eps`` from ``other`` to ``index``
    in one row of table ``j`` (so the table stays on its simplex)."""
    def at(sign):
        moved = {k: [t.copy() for t in v] for k, v in tables.items()}
        moved[kind][j][index] += sign * eps
        moved[kind][j][other] -= sign * eps
        return net.likelihood(moved, span, GAMMA)
    return (at(1) - at(-1)) / (2 * eps)


@pytest.mark.slow
@pytest.mark.parametrize("name,clusters", [("firefighting:3", None), ("firefighting:3", [["h1", "h2", "1", "2"],
                                                                                        ["h3", "h4", "3"]]),
                                           ("recycling-team:3", None)])
def test_counts_are_theta_times_the_derivative_of_the_approximate_likelihood(name, clusters):
    m = dp.models.get(name)
    pol = dp.random_policy(m, 2, seed=5)
    net = FactoredEngine(m, pol, clusters).network
    tables = net.tables(pol)
    span = reward_scale(m, GAMMA).span
    likelihood, prior, step = net.counts(tables, span, GAMMA)
    assert likelihood == pytest.approx(net.likelihood(tables, span, GAMMA), rel=1e-13)
    rng = np.random.default_rng(0)
    checked = 0
    for kind, counts in (("prior", prior), ("step", step)):
        for j, (theta, c) in enumerate(zip(tables[kind], counts)):
            grad = c / theta
            for _ in range(3):
                row = tuple(int(rng.integers(s)) for s in theta.shape[:-1])
                a, b = rng.choice(theta.shape[-1], size=2, replace=False)
                expected = _directional(net, tables, kind, j, row + (a,), row + (b,), span)
                assert grad[row + (a,)] - grad[row + (b,)] == pytest.approx(expected, rel=1e-5, abs=1e-9)
                checked += 1
    assert checked >= 3 * len(tables["step"])


@pytest.mark.slow
def test_em_raises_the_approximate_likelihood_every_iteration():
    m = dp.models.firefighting(3)
    pol = dp.random_policy(m, 2, seed=1)
    engine = FactoredEngine(m, pol)
    scale = reward_scale(m, GAMMA)
    likelihoods = []
    for _ in range(12):
        e = engine.e_step(pol, scale)
        likelihoods.append(e.likelihood)
        pol = m_step(pol, e.counts)
    steps = np.diff(likelihoods)
    assert steps.min() >= -1e-10, steps
    assert likelihoods[-1] > likelihoods[0] + 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("houses", [2, 3, 4])
def test_approximate_values_are_close_to_exact_on_small_fire_fighting(houses):
    m = dp.models.firefighting(houses)
    for seed in range(3):
        pol = dp.random_policy(m, 2, seed=seed)
        exact = dp.evaluate(m, pol)
        approx = dp.evaluate(m, pol, method="factored")
        assert approx != exact  # the clusters really approximate
        assert abs(approx - exact) <= 0.05 * abs(exact), (seed, approx, exact)


@pytest.mark.slow
def test_the_plan_picks_the_factored_engine_past_the_exact_bound_and_says_why():
    small = dp.models.firefighting(5)
    verdict = FactoredEngine.assess(small, dp.random_policy(small, 2, seed=0))
    assert verdict.applies and not verdict.preferred and "23,328 interface entries <= 65,536" in verdict.reason
    m = dp.models.firefighting(6)
    pol = dp.random_policy(m, 2, seed=0)
    p = dp.plan(m, pol)
    assert p.name == "factored" and not p.exact and p.interface == 3 ** 7 * 2 ** 6 > EXACT_LIMIT
    assert p.sizes["clusters"] == 7 and p.sizes["largest cluster"] == 6
    text = str(p)
    assert f"{p.interface:,} interface entries > {EXACT_LIMIT:,}" in text
    assert "clusters: {h1,n_1} {h2,n_2}" in text and "approximate" in text
    assert "passed over: decomposed (each of the 7 reward factors can be influenced by the whole model)" in text
    # Forced on a small model, and exact with one cluster.
    f = dp.plan(small, dp.random_policy(small, 2, seed=0), "factored")
    assert f.name == "factored" and not f.exact
    tiny = dp.models.firefighting(2)
    pol2 = dp.random_policy(tiny, 2, seed=0)
    joint = dp.plan(tiny, pol2, "factored", clusters="joint")
    assert joint.engine.value(pol2, reward_scale(tiny, GAMMA)) == pytest.approx(dp.evaluate(tiny, pol2), abs=1e-10)


@pytest.mark.slow
def test_monte_carlo_agrees_with_the_approximate_value_where_the_exact_engines_do_not_fit():
    m = dp.models.firefighting(6)
    pol = dp.planners.baseline_policy(m)
    approx = dp.evaluate(m, pol)
    r = dp.simulate(m, pol, episodes=4000, seed=1)
    # The approximation error on small fire fighting is a few per cent; the interval is ~1%.
    assert abs(r.mean - approx) <= 0.05 * abs(approx) + 3 * r.stderr, (r.mean, r.stderr, approx)


@pytest.mark.parametrize("clusters,message", [
    ([["h1", "zz"], ["h2", "h3", "2"], ["1"]], "'zz' is neither a state variable"),
    ([["h1", "1"], ["h2", "h1", "2"], ["h3"]], "h1 is in clusters 1 and 2"),
    ([["h1", "1"], ["h2"], ["h3"]], "n_2 in no cluster"),
    ([["h1", "1"], [], ["h2", "h3", "2"]], "cluster 2 is empty"),
    ("everything", "clusters must be a list of lists"),
])
def test_bad_clusters_are_refused_with_the_name(clusters, message):
    m = dp.models.firefighting(2)
    pol = dp.random_policy(m, 2, seed=0)
    with pytest.raises(ClusterError, match=message):
        check_clusters(m, pol, clusters)


@pytest.mark.slow
def test_cli_solve_prints_the_engine_and_writes_the_estimate(tmp_path, capsys):
    out = tmp_path / "ff6.json"
    assert main(["solve", "firefighting:6", "--algorithm", "em", "--nodes", "2", "--restarts", "1",
                 "--max-iter", "3", "--episodes", "1000", "--out", str(out)]) == 0
    text = capsys.readouterr()
    printed = text.out + text.err
    assert "engine factored (auto)" in printed
    assert "clusters: {h1,n_1} {h2,n_2} {h3,n_3}" in printed
    assert "(approximate: the factored engine)" in printed and "simulated value" in printed
    doc = json.loads(out.read_text())
    assert doc["values"] == "approximate"
    assert doc["engine"]["name"] == "factored" and doc["engine"]["exact"] is False
    assert doc["engine"]["clusters"][0] == ["h1", "n_1"]
    est = doc["estimate"]
    assert est["episodes"] == 1000 and est["seed"] == 0
    assert est["interval"] == pytest.approx([est["mean"] - 1.96 * est["stderr"], est["mean"] + 1.96 * est["stderr"]])
    assert est["stderr"] > 0
    # The estimate is the simulation `decpomdp simulate` repeats, and the value `decpomdp evaluate` gives.
    m = dp.models.get("firefighting:6")
    pol = dp.JointPolicy.load(out, m)
    again = dp.simulate(m, pol, episodes=1000, seed=0)
    assert again.mean == pytest.approx(est["mean"], abs=1e-12)
    assert main(["evaluate", "firefighting:6", str(out)]) == 0
    text = capsys.readouterr()
    assert float(text.out.split()[0]) == pytest.approx(doc["value"], abs=1e-9)
    assert "approximate value" in text.err


@pytest.mark.slow
def test_cli_evaluate_forces_the_engine_and_adds_a_monte_carlo_line(tmp_path, capsys):
    m = dp.models.firefighting(2)
    pol = dp.random_policy(m, 2, seed=0)
    path = tmp_path / "p.json"
    pol.save(path, discount=GAMMA)
    assert main(["evaluate", "firefighting:2", str(path), "--method", "factored", "--clusters", "joint"]) == 0
    assert float(capsys.readouterr().out.split()[0]) == pytest.approx(dp.evaluate(m, pol), abs=1e-9)
    assert main(["evaluate", "firefighting:2", str(path), "--method", "factored", "--episodes", "500",
                 "--seed", "3"]) == 0
    text = capsys.readouterr()
    value, simulated = text.out.strip().splitlines()
    assert float(value) == pytest.approx(dp.evaluate(m, pol, method="factored"), abs=1e-9)
    r = dp.simulate(m, pol, episodes=500, seed=3)
    assert simulated.startswith(f"simulated {r.mean:.6g} +- {1.96 * r.stderr:.3g}")
    assert "approximate value" in text.err and "exact engines fit" in text.err


def test_cli_refuses_bad_clusters_before_the_work(tmp_path, capsys):
    out = tmp_path / "x.json"
    assert main(["solve", "firefighting:6", "--nodes", "1", "--clusters", "h1,1;zz", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "'zz'" in err and "Traceback" not in err
    assert not out.exists()


def test_parse_clusters():
    assert parse_clusters("h1,1; h2,2 ;h3") == [["h1", "1"], ["h2", "2"], ["h3"]]
    assert parse_clusters("joint") == "joint" and parse_clusters(" default ") is None


def test_settings_keep_clusters_and_episodes_and_old_files_simulate_nothing():
    s = dp.Settings(clusters=[["h1", "1"], ["h2", "h3", "2"]], episodes=10)
    doc = s.to_dict()
    assert doc["clusters"] == [["h1", "1"], ["h2", "h3", "2"]] and doc["episodes"] == 10
    assert dp.Settings.from_dict(doc) == s
    old = {k: v for k, v in dp.Settings().to_dict().items() if k not in ("episodes", "clusters")}
    assert dp.Settings.from_dict(old).episodes == 0
    with pytest.raises(ValueError, match="episodes"):
        dp.Settings(episodes=-1)


@pytest.mark.slow
def test_exact_solves_simulate_nothing_and_say_exact(tmp_path):
    m = dp.models.firefighting(2)
    r = dp.solve(m, nodes=2, restarts=1, max_iter=3, method="factored", algorithm="em")
    assert r.exact and r.estimate is None  # the reported value is decpomdp evaluate's, exact here
    assert r.value == pytest.approx(dp.evaluate(m, r.policy), abs=1e-12)
