"""The one path choice: engine names refused everywhere with the valid ones, engines built and
described through their interface, every engine's value and counts the same where it applies, a
forced engine that cannot apply says why, and the plan's report."""

import numpy as np
import pytest

import decpomdp as dp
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
