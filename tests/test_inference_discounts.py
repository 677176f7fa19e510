"""Every benchmark file at every discount: exact values against the dense
reference, and EM runs that stay monotone (long horizons must not cost accuracy)."""

import warnings

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.em import run_em
from decpomdp.inference.engines.general import DENSE_MAX
from decpomdp.inference.locality import components

DISCOUNTS = [0.9, 0.95, 0.99, 0.999]
DPOMDP = ["dectiger", "broadcastChannel", "recycling", "GridSmall", "boxPushingUAI07", "Mars", "fireFighting_2_3_3"]
NDPOMDP = ["example4_3-1", "example4_star_3-1", "example5P_3-1", "example5_star_3-1", "example7H_3-1",
           "example11_3-1", "example15-3D_3-1", "example15-mod_3-1"]
#: (file, nodes, discount) EM runs of 200 iterations too slow for the suite
#: (they run in ``benchmarks/discounts.py``).
SLOW = set()


def load(problems, name, gamma):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the files' data defects are tested in test_models_ndpomdp
        if name in DPOMDP:
            return dp.load(problems / f"{name}.dpomdp", discount=gamma)
        if name in NDPOMDP:
            return dp.load(problems / "ndpomdp" / f"{name}.ndpomdp", discount=gamma)
        return dp.models.get(name, discount=gamma)  # firefighting:3 is FFG343.pgmx (tested in test_models_nd_builtins)


def dense_reference(model, policy) -> float:
    """``V(b0)`` by dense LU on the whole interface, or, beyond the dense
    limit, summed over the reward groups each solved densely on its sub-network."""
    if dp.plan(model, policy).interface <= DENSE_MAX:
        return dp.evaluate(model, policy, method="dense")
    return sum(dp.evaluate(c.model, c.policy(policy), method="dense") for c in components(model, policy))


@pytest.mark.slow
@pytest.mark.parametrize("gamma", DISCOUNTS)
@pytest.mark.parametrize("name", DPOMDP + NDPOMDP + ["firefighting:3"])
def test_exact_values_equal_the_dense_reference_at_every_discount(problems, name, gamma):
    model = load(problems, name, gamma)
    for nodes in (2, 3):
        policy = dp.random_policy(model, nodes, seed=nodes)
        value, reference = dp.evaluate(model, policy), dense_reference(model, policy)
        assert np.isfinite(value)
        assert value == pytest.approx(reference, rel=1e-8, abs=1e-300), (name, gamma, nodes, dp.plan(model, policy).name)


@pytest.mark.slow
@pytest.mark.parametrize("gamma", DISCOUNTS)
@pytest.mark.parametrize("name", DPOMDP + NDPOMDP + ["firefighting:3"])
def test_em_runs_monotone_at_every_discount(problems, name, gamma):
    if (name, 2, gamma) in SLOW:
        pytest.skip("covered by benchmarks/discounts.py")
    model = load(problems, name, gamma)
    r = run_em(model, dp.random_policy(model, 2, seed=0), max_iter=200, tol=-1)  # accelerated (the default)
    L = [h.likelihood for h in r.history]
    assert r.e_steps == 201 and len(L) >= 67 and all(np.isfinite(L))
    assert all(b >= a - 1e-12 * abs(a) for a, b in zip(L, L[1:]))
    assert L[-1] > L[0]
    assert r.value == pytest.approx(dp.evaluate(model, r.policy), rel=1e-12)
