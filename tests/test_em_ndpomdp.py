"""EM with the decomposed E-step on ND-POMDPs: the expanded .ndpomdp files and
the literature sensor layouts, against the joint computation and baselines.

The baselines: the best one-node policy (exact max-sum over per-group values,
:func:`decpomdp.planners.open_loop.best_open_loop_by_groups`, checked here against
enumeration) and random policies.  Full-length solves and timings are that script's and ``benchmarks/nd_scaling.py``'s;
the runs here are short.
"""

import json
import math
import warnings
from itertools import product
from pathlib import Path

import numpy as np
import pytest

import decpomdp as dp
from decpomdp import cli
from decpomdp.dbn import Factor
from decpomdp.em import run_em
from decpomdp.inference import locality, reference_local_e_step
from decpomdp.inference.locality import components, sub_model
from decpomdp.models import DecPOMDP
from decpomdp.planners.open_loop import best_open_loop_by_groups, one_node_policy
from builders import assert_counts_close
from decpomdp.models.builtins.sensors import layout, sensor_network

REPO = Path(__file__).resolve().parent.parent
FILES = ["example4_3-1", "example4_star_3-1", "example5P_3-1", "example5_star_3-1", "example7H_3-1", "example11_3-1",
         "example15-mod_3-1", "example15-3D_3-1"]
SMALL = ["example4_3-1", "example4_star_3-1", "example5P_3-1", "example5_star_3-1"]
LARGE = ["example11_3-1", "example15-3D_3-1", "example15-mod_3-1"]
LAYOUTS = ["5P", "7H", "11-helix", "15-3D"]
AGENTS = {"example4_3-1": 4, "example4_star_3-1": 4, "example5P_3-1": 5, "example5_star_3-1": 5, "example7H_3-1": 7,
          "example11_3-1": 11, "example15-mod_3-1": 15, "example15-3D_3-1": 15}


def load_nd(problems, name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the files' data defects are tested in test_models_ndpomdp
        return dp.load(problems / "ndpomdp" / f"{name}.ndpomdp", discount=0.9)


def monotone(history, rel=1e-12):
    lik = [h.likelihood for h in history]
    return all(b >= a - rel * abs(a) for a, b in zip(lik, lik[1:]))


# -- the files ------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", FILES)
def test_expanded_file_loads_into_local_groups(problems, name):
    m = load_nd(problems, name)
    policy = dp.random_policy(m, 2, seed=0)
    plan = dp.plan(m, policy)
    assert m.n_agents == AGENTS[name]
    assert plan.name == "decomposed"
    assert len(plan.groups) == len(m.rewards) and not any(g.whole for g in plan.groups)
    assert all(len(g.agents) == 2 for g in plan.groups)
    assert plan.passed_over == ()  # locality is tried first
    assert max(g.plan.joint_states for g in plan.groups) <= m.n_states


@pytest.mark.slow
@pytest.mark.parametrize("name", LARGE)
def test_large_files_are_too_big_to_flatten_and_solve_decomposed(problems, name):
    m = load_nd(problems, name)
    joint_obs = m.n_states * math.prod(a.action.size for a in m.agents) * 2 ** m.n_agents
    assert joint_obs > 1e8  # P(s', o | s, a) flattened: ~1e9 entries and more
    start = dp.random_policy(m, 2, seed=0)
    assert dp.plan(m, start).interface == m.n_states * 2 ** m.n_agents
    r = dp.solve(m, algorithm="improve", nodes=2, restarts=1, seed=0, max_iter=40, tol=1e-8)
    assert r.runs[0].e_steps == 41 and monotone(r.history)
    assert all(not c.whole and c.model.n_agents == 2 and c.size <= 60 for c in components(m, start))
    # The exact value of the best policy is its E-step's (Theorem 1) value.
    assert r.value == pytest.approx(max(h.value for h in r.history), rel=1e-10)
    assert r.value > r.history[0].value + 1.0


@pytest.mark.slow
@pytest.mark.parametrize("name", FILES)
def test_em_is_monotone_on_the_files(problems, name):
    m = load_nd(problems, name)
    r = run_em(m, dp.random_policy(m, 2, seed=3), max_iter=25, tol=-1)
    assert r.e_steps == 26 and monotone(r.history)


@pytest.mark.slow
@pytest.mark.parametrize("name", SMALL)
def test_decomposed_value_of_the_em_policy_equals_the_joint_one(problems, name):
    m = load_nd(problems, name)
    r = run_em(m, dp.random_policy(m, 2, seed=1), max_iter=40)
    assert monotone(r.history)
    joint = dp.evaluate(m, r.policy, method="dense")
    assert dp.evaluate(m, r.policy, method="decomposed") == pytest.approx(joint, rel=1e-11, abs=1e-9)
    assert r.value == pytest.approx(joint, rel=1e-11, abs=1e-9)
    assert r.history[-1].value == pytest.approx(dp.evaluate(m, r.state.best_policy, method="dense"), rel=1e-9)


# -- the baselines ----------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", ["example4_3-1", "example5_star_3-1"])
def test_best_one_node_policy_is_the_exhaustive_optimum(problems, name):
    m = load_nd(problems, name)
    policy, value = best_open_loop_by_groups(m)
    actions = tuple(int(c.pi.argmax()) for c in policy.controllers)
    sizes = [a.action.size for a in m.agents]
    values = {acts: dp.evaluate(m, one_node_policy(m, acts)) for acts in product(*map(range, sizes))}
    assert value == pytest.approx(max(values.values()), abs=1e-9)
    assert values[actions] == pytest.approx(value, abs=1e-9)
    assert dp.evaluate(m, policy) == pytest.approx(value, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("name", LAYOUTS)
def test_em_beats_the_best_one_node_and_random_policies(name):
    m = sensor_network(layout(name))
    _, one = best_open_loop_by_groups(m)
    rand = [dp.evaluate(m, dp.random_policy(m, 2, seed=k)) for k in range(5)]
    # 200 iterations: every layout is then well above the one-node optimum
    # (11-helix overtakes it after about 100); converged values are higher still.
    r = dp.solve(m, algorithm="improve", nodes=2, restarts=1, seed=0, max_iter=200, tol=1e-8)
    assert monotone(r.history)
    assert r.value >= one + 1e-6 * abs(one)
    assert r.value >= max(rand)


# -- locality details -------------------------------------------------------------------------
def test_reward_group_without_states_equals_joint(problems):
    """15-mod's blind agents give groups no state can influence (one-value state)."""
    big = load_nd(problems, "example15-mod_3-1")
    names = [f.name for f in big.rewards]
    keep = [names.index("r0-3"), names.index("r4-8")]
    base = sub_model(big, tuple(v.name for v in big.states), (0, 3, 4, 8), keep, "mini")
    rng = np.random.default_rng(0)
    extra = Factor(rng.normal(size=(big.agents[0].action.size, big.agents[3].action.size)), ["a0", "a3"],
                   name="u0-3")
    m = DecPOMDP(base.agents, base.states, base.initial, base.transitions, base.observations,
                 list(base.rewards) + [extra], discount=0.9, name="mini")
    policy = dp.random_policy(m, 2, seed=2)
    groups = dp.plan(m, policy).groups
    assert [g.states for g in groups if g.agents == ("0", "3")] == [()]
    assert [g.plan.joint_states for g in groups if g.agents == ("0", "3")] == [1]
    local = dp.e_step(m, policy)
    joint_counts, joint_likelihood = reference_local_e_step(m, policy)
    assert local.likelihood == pytest.approx(joint_likelihood, abs=1e-12)
    assert_counts_close(local.counts, joint_counts, atol=1e-9)
    assert dp.evaluate(m, policy) == pytest.approx(dp.evaluate(m, policy, method="dense"), abs=1e-9)


@pytest.mark.slow
def test_equal_sub_networks_share_one_compiled_model_without_changing_counts(monkeypatch):
    m = sensor_network(layout("chain", 30))
    policy = dp.random_policy(m, 2, seed=3)
    comps = components(m, policy)
    assert len({id(c.model) for c in comps}) < len(comps) / 3
    shared = dp.e_step(m, policy)
    monkeypatch.setattr(locality, "_shared", lambda model, sub, label: sub)
    m2 = sensor_network(layout("chain", 30))
    policy2 = dp.random_policy(m2, 2, seed=3)
    assert len({id(c.model) for c in components(m2, policy2)}) == len(comps)
    alone = dp.e_step(m2, policy2)
    assert shared.likelihood == alone.likelihood
    assert_counts_close(shared.counts, alone.counts, atol=0)


# -- the command line ------------------------------------------------------------------------
@pytest.mark.slow
def test_cli_solve_reports_sub_networks_and_writes_a_policy(problems, tmp_path, capsys):
    path = problems / "ndpomdp" / "example5P_3-1.ndpomdp"
    out = tmp_path / "policy.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main(["solve", str(path), "--nodes", "2", "--restarts", "1", "--max-iter", "30",
                         "--progress", "lines", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert "engine decomposed (auto): 5 of 5 reward groups act on sub-networks of 2 agents, smaller than the " \
           "model" in text
    assert ("  largest group: 12 joint states x 4 joint nodes = 48 interface entries (the largest sub-network a reward "
            "factor needs)") in text
    assert "  group r0-1: agents 0,1, 12 joint states (t0 x t1) x 4 joint nodes, engine dense" in text
    doc = json.loads(out.read_text())
    policy = dp.JointPolicy.load(out)
    m = load_nd(problems, "example5P_3-1")
    assert len(policy.controllers) == 5 and all(c.size == 2 for c in policy.controllers)
    assert dp.evaluate(m, policy) == pytest.approx(doc["value"], rel=1e-12)
    assert dp.evaluate(m, policy, method="dense") == pytest.approx(doc["value"], rel=1e-10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = cli.main(["solve", str(path), "--nodes", "2", "--restarts", "1", "--max-iter", "5", "--quiet",
                         "--out", str(tmp_path / "q.json")])
    assert code == 0 and capsys.readouterr().out == ""


def test_plan_report_on_a_large_file_lists_the_histogram(problems):
    m = load_nd(problems, "example11_3-1")
    lines = dp.plan(m, dp.random_policy(m, 2, seed=0)).lines()
    assert lines[0] == "engine decomposed (auto): 12 of 12 reward groups act on sub-networks of 2 agents, smaller " \
                       "than the model"
    assert lines[1] == ("  example11_3-1: 49 joint states x 2,048 joint nodes = 100,352 interface entries (a message "
                        "has one per joint state and joint controller node)")
    assert lines[2] == ("  largest group: 49 joint states x 4 joint nodes = 196 interface entries (the largest "
                        "sub-network a reward factor needs)")
    assert lines[3] == "  12 groups by (agents, joint states, joint nodes, engine): 8 x (2, 7, 4, dense), " \
                       "4 x (2, 49, 4, sparse)"
    flat = dp.plan(dp.models.dectiger(), dp.random_policy(dp.models.dectiger(), 2, seed=0)).lines()
    assert flat[0] == "engine dense (auto): 8 interface entries <= 4,096: one LU factorisation"
    assert "decomposed (one reward factor)" in flat[-1]
