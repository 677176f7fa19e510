"""Theorem 1 with several reward factors, and one of the paper's values (the recycling robots with
two nodes)."""

import runpy
from pathlib import Path

import networkx as nx
import pytest

import decpomdp as dp
from decpomdp.inference import reference_value, reward_scale
from decpomdp.inference.engines.general import SeriesEngine
from decpomdp.models.builtins.sensors import sensor_network
from references import Enumeration


REPO = Path(__file__).resolve().parent.parent


# -- Theorem 1 with several reward factors ------------------------------------------------------------
def custom_example():
    return runpy.run_path(str(REPO / "examples" / "custom_ndpomdp.py"))["model"]


@pytest.mark.slow
@pytest.mark.parametrize("build", [lambda: dp.models.firefighting(2), custom_example,
                                   lambda: sensor_network(nx.cycle_graph(3)), lambda: dp.models.get("random-ndpomdp:3")],
                         ids=["firefighting:2", "custom example", "sensors 3-cycle", "random-ndpomdp:3"])
def test_theorem1_with_several_reward_factors(build):
    m = build()
    assert len(m.rewards) >= 2
    ranges = [(float(r.data.min()), float(r.data.max())) for r in m.rewards]
    scale = reward_scale(m)
    # The mixture: Rmin and the span add up over the factors (the span is not the summed reward's range).
    assert scale.rmin == pytest.approx(sum(lo for lo, _ in ranges))
    assert scale.span == pytest.approx(sum(hi - lo for lo, hi in ranges))
    policy = dp.random_policy(m, nodes=2, seed=5)
    exact = reference_value(m, policy)
    L = Enumeration(m).policy_likelihood(policy)
    assert (scale.span * L + scale.rmin) / (1 - m.discount) == pytest.approx(exact, abs=1e-9)
    for method in ("auto", "dense", "series"):
        e = dp.e_step(m, policy, method=method)
        tol = SeriesEngine.tol if method == "series" else 1e-12
        assert e.likelihood == pytest.approx(L, abs=tol), method
        assert e.value == pytest.approx(exact, abs=tol * scale.span / (1 - m.discount) + 1e-9), method


# -- one of the paper's values ---------------------------------------------------------------------------
@pytest.mark.slow
def test_recycling_robots_reach_the_papers_value_with_two_nodes():
    """Section 5 and benchmarks/results/paper.md: 31.496 with 2-node
    controllers at gamma 0.9 (every one of the 10 restarts reached it)."""
    m = dp.models.recycling_robots()
    assert m.discount == 0.9
    for accelerate in ("none", "squarem"):  # plain EM: about 1,000 iterations; SQUAREM: about 30 records
        r = dp.solve(m, nodes=2, restarts=1, seed=0, accelerate=accelerate, algorithm="em")
        assert r.runs[0].stopped == "tolerance"
        assert round(r.value, 3) == 31.496
    assert r.value == pytest.approx(reference_value(m, r.policy), abs=1e-9)
