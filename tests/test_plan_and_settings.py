"""The one path choice (plans and engine names), the solver settings, and Factor algebra."""

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.dbn import FactorError
from decpomdp.solver import Settings, SettingsError
from decpomdp.inference import METHODS, EngineError, reward_scale


# -- engine names ---------------------------------------------------------------------------
def test_an_unknown_method_is_refused_everywhere_with_the_valid_names():
    m = dp.models.dectiger()
    p = dp.random_policy(m, nodes=2, seed=0)
    valid = "'auto', 'decomposed', 'factored', 'sparse', 'dense', 'series'"
    for call in (lambda: dp.evaluate(m, p, method="typo"), lambda: dp.e_step(m, p, method="typo"),
                 lambda: dp.plan(m, p, method="typo")):
        with pytest.raises(ValueError, match=f"unknown method 'typo'; valid: {valid}"):
            call()
    with pytest.raises(ValueError, match=f"method must be one of {valid}, got 'typo'"):
        dp.solve(m, method="typo")
    with pytest.raises(ValueError, match="method 'auto', 'dense' or 'series', not 'sparse'"):
        dp.value_function(m, p, method="sparse")


def test_engines_are_built_and_described_through_their_interface():
    m = dp.models.random_ndpomdp([(0, 1), (1, 2)], seed=0)
    p = dp.random_policy(m, nodes=2, seed=0)
    whole = dp.plan(m, p)
    assert whole.name == "decomposed" and whole.groups == whole.engine.group_plans()
    # Each group's sub-model is planned by the automatic choice without decomposing it again.
    assert [(g.plan.method, g.plan.name) for g in whole.groups] == [("auto", "dense")] * 2
    scale = reward_scale(m)
    assert whole.engine.value(p, scale) == pytest.approx(dp.evaluate(m, p, method="dense"), abs=1e-9)
    dense = dp.plan(m, p, "dense").engine
    assert dense.group_plans() == ()
    vf = dense.value_function(p, scale)
    assert vf.value == dense.value(p, scale) and vf.table.ndim == len(vf.inds) == 6
    with pytest.raises(EngineError, match="the decomposed engine gives no value table over the whole interface"):
        whole.engine.value_function(p, scale)
    with pytest.raises(EngineError, match="unknown method 'local'"):
        dp.plan(m, p, method="local")


def test_every_engine_gives_the_same_value_and_counts_where_it_applies():
    m = dp.models.recycling_robots()
    p = dp.random_policy(m, nodes=(2, 3), seed=4)
    reference = dp.inference.reference_value(m, p)
    counts = {}
    for method in METHODS:
        assert dp.evaluate(m, p, method=method) == pytest.approx(reference, abs=1e-9), method
        counts[method] = dp.e_step(m, p, method=method)
    for method, e in counts.items():
        assert e.likelihood == pytest.approx(counts["dense"].likelihood, abs=1e-9), method
        for mine, theirs in zip(e.counts, counts["dense"].counts):
            for name in theirs:
                np.testing.assert_allclose(mine[name], theirs[name], atol=1e-8, err_msg=f"{method} {name}")


def test_a_forced_engine_that_cannot_apply_says_why():
    m = dp.models.get("random-ndpomdp:10")  # 2^10 joint states and joint actions
    p = dp.random_policy(m, nodes=2, seed=0)
    with pytest.raises(dp.EngineError, match="engine 'sparse' does not apply to model .*: joint tables of "
                                             "1,073,741,824 entries > 20,000,000"):
        dp.evaluate(m, p, method="sparse")
    big = dp.models.dectiger(6)  # 2 states x 5^6 joint nodes: no dense matrix of that size
    with pytest.raises(dp.EngineError, match="engine 'dense' does not apply .* 31,250 interface entries > 20,000"):
        dp.plan(big, dp.random_policy(big, nodes=5, seed=0), "dense")


def test_the_plan_reports_engine_reason_sizes_and_what_was_passed_over():
    m = dp.models.meeting_grid(3)
    p = dp.random_policy(m, nodes=2, seed=0)
    plan = dp.plan(m, p)
    assert (plan.name, plan.method, plan.joint_states, plan.joint_nodes, plan.interface) == ("sparse", "auto", 81,
                                                                                               4, 324)
    text = str(plan)
    assert text.splitlines()[0].startswith("engine sparse (auto): one state variable, kernel density")
    assert "81 joint states x 4 joint nodes = 324 interface entries (a message" in text
    assert "\n  kernel nonzeros: " in text and "(entries P(s', o | s, a) above zero" in text
    assert plan.passed_over == (("decomposed", "one reward factor"),)
    small = dp.plan(m, dp.random_policy(m, nodes=1, seed=0))
    assert small.name == "dense" and small.passed_over[1] == ("sparse", "81 interface entries < 300 (a dense LU is "
                                                                        "cheaper)")
    forced = dp.plan(m, p, "series")
    assert forced.method == "series" and str(forced).startswith("engine series (forced)")


def test_a_policy_that_does_not_fit_is_refused_by_the_plan():
    m = dp.models.dectiger()
    wrong = dp.JointPolicy([dp.FSC.uniform(2, 2, 2), dp.FSC.uniform(2, 3, 2)])
    with pytest.raises(dp.PolicyError, match="2 actions, the model's agent has 3"):
        dp.plan(m, wrong)


# -- settings ----------------------------------------------------------------------------------
@pytest.mark.parametrize("fields,message", [
    ({"nodes": 2.5}, "nodes must be an integer, got 2.5"),
    ({"nodes": 0}, "nodes must be >= 1, got 0"),
    ({"nodes": [2, 0]}, "nodes must be >= 1, got 0"),
    ({"restarts": 0}, "restarts must be >= 1"),
    ({"seed": -1}, "seed must be >= 0"),
    ({"max_iter": -1}, "max_iter must be >= 0, got -1"),
    ({"tol": float("nan")}, "tol must be finite, got nan"),
    ({"floor": -0.5}, r"floor must be in \[0, 1\), got -0.5"),
    ({"floor": 2}, r"floor must be in \[0, 1\), got 2.0"),
    ({"discount": 1.0}, r"discount must be in \(0, 1\), got 1.0"),
    ({"method": "linear"}, "method must be one of"),
])
def test_settings_refuse_out_of_range_values_with_the_range(fields, message):
    with pytest.raises(SettingsError, match=message):
        Settings(**fields)
    with pytest.raises(SettingsError, match=message):
        dp.solve(dp.models.dectiger(), **fields)


def test_settings_are_the_single_source_of_defaults():
    s = Settings()
    assert (s.nodes, s.restarts, s.seed, s.max_iter, s.tol, s.floor, s.method, s.discount) == (
        3, 10, 0, 5000, 1e-8, 0.0, "auto", None)
    assert dp.em.DEFAULT_MAX_ITER == s.max_iter and dp.em.DEFAULT_TOL == s.tol
    from decpomdp.cli import build_parser

    solve_help = " ".join(build_parser()._subparsers._group_actions[0].choices["solve"].format_help().split())
    assert "(default 3)" in solve_help and "(default 5000)" in solve_help and "(default 1e-08" in solve_help
    with pytest.raises(TypeError, match="unexpected keyword argument 'nodez'"):
        dp.solve(dp.models.dectiger(), nodez=2)
    with pytest.raises(SettingsError, match="unknown settings \\['nodez'\\]"):
        Settings.from_dict({"nodez": 2})


def test_settings_round_trip_and_resolution():
    m = dp.models.dectiger()
    s = Settings(nodes=(2, 3), seed=None)
    r = s.resolved(m)
    assert isinstance(r.seed, int) and r.discount == 0.9 and r.nodes == (2, 3)
    assert Settings.from_dict(r.to_dict()) == r
    assert r.differences(r.replace(restarts=4)) == [("restarts", 10, 4)]


# -- factor algebra ---------------------------------------------------------------------------
def test_factor_algebra():
    P = dp.Factor([[[0.25, 0.25], [0.125, 0.375]], [[0.5, 0.0], [0.0, 0.5]]], ["x", "y", "z"], children=["y", "z"])
    marginal = P.marginalize(["z"])
    assert marginal.inds == ("x", "y") and marginal.children == ("y",)
    assert marginal.data.tolist() == [[0.5, 0.5], [0.5, 0.5]]
    assert P.restrict({"x": 1}).data.tolist() == [[0.5, 0.0], [0.0, 0.5]]
    with pytest.raises(FactorError, match="cannot sum out parents \\['x'\\]"):
        P.marginalize(["x"])
    with pytest.raises(FactorError, match="would leave no child"):
        P.marginalize(["y", "z"])
    with pytest.raises(FactorError, match="cannot fix children \\['y'\\]"):
        P.restrict({"y": 0})
    with pytest.raises(FactorError, match="out of range"):
        P.restrict({"x": 2})
    with pytest.raises(FactorError, match="not among its indices"):
        P.marginalize(["w"])
    # drop_constant: the observation ignores s.
    O = dp.Factor([[0.3, 0.7], [0.3, 0.7]], ["s", "o"], children=["o"])
    assert O.drop_constant().inds == ("o",) and O.drop_constant().data.tolist() == [0.3, 0.7]
    assert P.drop_constant() is P
    # product: P(x) P(y|x) = P(x, y), a valid conditional; with a utility factor, a utility factor.
    px = dp.Factor([0.25, 0.75], ["x"], children=["x"])
    py = dp.Factor([[0.5, 0.5], [0.1, 0.9]], ["x", "y"], children=["y"])
    joint = px.product(py)
    assert joint.children == ("x", "y")
    np.testing.assert_allclose(joint.data, [[0.125, 0.125], [0.075, 0.675]], rtol=1e-15)
    dp.Factor(joint.data, joint.inds, children=joint.children)  # validates
    u = dp.Factor([1.0, -2.0], ["y"])
    assert px.product(py, u).children is None
    with pytest.raises(FactorError, match="a child is defined twice"):
        py.product(py)
    with pytest.raises(FactorError, match="cyclic conditionals"):
        py.product(dp.Factor([[0.5, 0.5], [0.5, 0.5]], ["y", "x"], children=["x"]))
    with pytest.raises(FactorError, match="index 'x' has length 2 in one factor and 3"):
        px.product(dp.Factor(np.full(3, 1 / 3), ["x"], children=["x"]))
    assert u.aligned(["x", "y"]).shape == (1, 2)
    unchecked = dp.Factor.unchecked(np.array([0.5, 0.5]), ["s"], children=["s"])
    assert not unchecked.data.flags.writeable and unchecked.name == "P(s)"
