"""The engine a user chose (method and factored clusters) reaches every evaluation a solve makes."""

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
    assert [run.planner for run in r.runs] == ["best-response", "periodic", "best-response", "open-loop"]
    assert {"em", "open-loop"} <= phases and phases & {"response", "polish", "grow"}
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
