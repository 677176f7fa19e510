"""The engine a user chose (method and factored clusters) reaches every evaluation a solve makes."""

import sys

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.inference.engines.factored import FactoredEngine
from decpomdp.planners import Context, run_planner

CLUSTERS = [["h1", "h2", "n_1", "n_2"], ["h3", "h4", "n_3"]]
AS_PLANNED = (("h1", "h2", "n_1", "n_2"), ("h3", "h4", "n_3"))


@pytest.fixture
def factored_uses(monkeypatch):
    """Every call of a factored engine's value, E-step or node gains, with the engine's clusters."""
    used = []
    for name in ("value", "e_step", "node_gains"):
        original = getattr(FactoredEngine, name)

        def spy(self, *args, _original=original, _name=name, **kwargs):
            used.append((_name, tuple(tuple(c) for c in self.clusters)))
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(FactoredEngine, name, spy)
    return used


@pytest.mark.slow
def test_every_evaluation_of_a_pipeline_solve_uses_the_user_s_clusters(factored_uses):
    m = dp.models.firefighting(3)  # a fresh model: plans are kept per model
    # discount 0.5: the factored series is 8 times shorter than at 0.9, every evaluation as many times faster
    r = dp.solve(m, method="factored", clusters=CLUSTERS, nodes=1, restarts=4, max_iter=5, seed=0, episodes=0,
                 discount=0.5)
    phases = {h.phase for run in r.runs for h in run.history}
    assert [run.planner for run in r.runs] == ["best-response", "periodic", "best-response", "point-periodic"]
    assert {"em", "point-periodic"} <= phases and phases & {"response", "polish", "grow"}
    assert {name for name, _ in factored_uses} == {"value", "e_step", "node_gains"}
    assert {clusters for _, clusters in factored_uses} == {AS_PLANNED}


@pytest.mark.slow
def test_the_reported_value_is_evaluate_s_with_the_user_s_clusters():
    """Where the automatic engine is the factored one, a solve reports the value of its policy
    with the clusters it was given, which decpomdp evaluate --clusters repeats."""
    m = dp.models.firefighting(6)
    names = [v.name for v in m.states]
    clusters = [names[:3] + ["n_1", "n_2"], names[3:] + ["n_3", "n_4", "n_5", "n_6"]]
    settings = dp.Settings(nodes=2, clusters=clusters)
    policy = dp.random_policy(m, 2, seed=0)
    assert dp.plan(m, policy).name == "factored"
    run = run_planner(lambda context: policy, Context(m, settings, 0, np.random.SeedSequence(0), name="fixed"))
    assert run.value == dp.evaluate(m, policy, clusters=clusters)
    assert run.value != dp.evaluate(m, policy)  # the default clusters give another approximation


@pytest.fixture
def small_exact_limit(monkeypatch):
    """The automatic choice takes the factored engine from 100 interface entries (firefighting:2
    with 3 nodes has 243): the exact engines still fit easily, so values can be checked against them."""
    import decpomdp.inference.engines.factored as factored
    monkeypatch.setattr(factored, "EXACT_LIMIT", 100)
    m = dp.models.firefighting(2)  # a fresh model: plans are kept per model
    return m, dp.random_policy(m, 3, seed=0)


def test_values_are_exact_where_an_exact_engine_fits_even_where_e_steps_are_approximate(small_exact_limit):
    from decpomdp.inference.plan import value_plan
    m, pol = small_exact_limit
    assert dp.plan(m, pol).name == "factored" and not dp.plan(m, pol).exact  # the E-steps' engine
    how = value_plan(m, pol)
    assert how.exact and how.name == "sparse"  # the first exact engine of EXACT_ORDER that is preferred
    dense = dp.plan(m, pol, "dense").engine.value(pol, dp.inference.reward_scale(m))
    approximate = dp.evaluate(m, pol, method="factored")
    assert dp.evaluate(m, pol) == pytest.approx(dense, abs=1e-10) and abs(approximate - dense) > 1e-3
    # A solve reports the same exact value, says so, and has no Monte Carlo estimate to make.
    r = dp.solve(m, algorithm="em", nodes=3, restarts=1, max_iter=3, episodes=50)
    assert r.exact and r.estimate is None
    assert r.value == pytest.approx(dp.plan(m, r.policy, "dense").engine.value(r.policy, dp.inference.reward_scale(m)),
                                    abs=1e-10)
    settings = dp.Settings(algorithm="em", nodes=3, restarts=1, max_iter=3, episodes=50)
    assert dp.solver.result_document(r, m, settings=settings)["runs"][0]["values"] == "exact"


def test_values_stay_approximate_past_the_exact_value_limits(small_exact_limit, monkeypatch):
    plan_module = sys.modules["decpomdp.inference.plan"]  # the package's `plan` is the function
    m, pol = small_exact_limit
    approximate = dp.evaluate(m, pol, method="factored")
    monkeypatch.setattr(plan_module, "EXACT_VALUE_LIMIT", 200)  # 243 interface entries: past it
    assert not plan_module.value_plan(m, pol).exact and dp.evaluate(m, pol) == approximate
    monkeypatch.setattr(plan_module, "EXACT_VALUE_LIMIT", 2 ** 19)
    monkeypatch.setattr(plan_module, "EXACT_ORDER", ("series",))  # the series engine's operator: past the work
    monkeypatch.setattr(plan_module, "EXACT_VALUE_WORK", 10)
    assert not plan_module.value_plan(m, pol).exact and dp.evaluate(m, pol) == approximate
