"""The floor's formula (every distribution mixed with the uniform one), that a zero cannot come back
at floor 0 but does with a floor, the floor under SQUAREM, and no underflow at a discount near 1."""

import numpy as np
import pytest

import decpomdp as dp
from builders import listen_policy
from decpomdp.em import m_step, normalize_counts, run_em
from decpomdp.inference import reference_value
from decpomdp.inference.engines.general import SeriesEngine


# -- the floor ----------------------------------------------------------------------------------
def test_floor_mixes_every_distribution_with_the_uniform_one_by_the_formula():
    from decpomdp.dbn import Factor

    t = Factor([[0.5, 0.5], [0.3, 0.7]], ["n", "a"], children=["a"])
    counts = np.array([[3.0, 1.0], [0.0, 0.0]])
    # (p + eps) / (1 + k eps), k = 2; an unreached row keeps its distribution first.
    np.testing.assert_allclose(normalize_counts(counts, t, floor=0.1),
                               [[0.85 / 1.2, 0.35 / 1.2], [0.4 / 1.2, 0.8 / 1.2]], rtol=0, atol=1e-15)
    m = dp.models.dectiger()
    policy = dp.random_policy(m, nodes=3, seed=4)
    e = dp.e_step(m, policy)
    eps = 1e-2
    new = m_step(policy, e.counts, floor=eps)
    for c, old, counts in zip(new.controllers, policy.controllers, e.counts):
        for name, axis, k in (("nu", (0,), 3), ("pi", (1,), 3), ("lam", (2,), 3)):
            p = counts[name] / counts[name].sum(axis=axis, keepdims=True)
            np.testing.assert_allclose(c.tables[name].data, (p + eps) / (1 + k * eps), rtol=0, atol=1e-14)


def test_a_zero_cannot_come_back_at_floor_0_and_comes_back_with_a_floor():
    m = dp.models.dectiger()
    start = dp.random_policy(m, nodes=2, seed=1)
    c = start.controllers[0]
    pi = c.pi.copy()
    pi[0] = [0.0, 0.5, 0.5]  # node 0 of agent 1 never listens
    lam = c.lam.copy()
    lam[1, 0] = [1.0, 0.0]  # node 1 hearing left never moves to node 1
    start = dp.JointPolicy([c.with_tables({"pi": pi, "lam": lam}), start.controllers[1]])
    plain = run_em(m, start, max_iter=30, tol=-1, accelerate="none")  # EM's own map
    floored = run_em(m, start, max_iter=30, tol=-1, floor=1e-3, accelerate="none")
    # EM multiplies by the old parameter: a zero stays exactly zero.
    assert plain.policy.controllers[0].pi[0, 0] == 0.0 and plain.policy.controllers[0].lam[1, 0, 1] == 0.0
    assert plain.value > dp.evaluate(m, start)
    # With a floor every entry is at least eps / (1 + k eps).
    for table in (floored.policy.controllers[0].pi, floored.policy.controllers[0].lam):
        assert table.min() >= 1e-3 / (1 + 3e-3) - 1e-15
    assert floored.policy.controllers[0].pi[0, 0] > 1e-3 / (1 + 3e-3)  # listening comes back above the floor


def test_the_floor_holds_under_the_squarem_accelerator():
    m = dp.models.dectiger()
    eps = 1e-3
    r = run_em(m, dp.random_policy(m, nodes=2, seed=0), max_iter=100, tol=-1, floor=eps, accelerate="squarem")
    for c in r.policy.controllers:
        for name, k in (("nu", 2), ("pi", 3), ("lam", 2)):
            assert c.tables[name].data.min() >= eps / (1 + k * eps) - 1e-15, name


# -- discounts near 1 -----------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("method", ["dense", "series"])
def test_no_underflow_at_a_discount_near_one(method):
    m = dp.models.dectiger()
    gamma = 0.999
    # Always listening: -2 a step, V = -2 / (1 - g) = -2000, L = (-2 + 101) / 121.
    e = dp.e_step(m, listen_policy(), discount=gamma, method=method)
    tol = 1e-12 if method == "dense" else SeriesEngine.tol
    assert e.likelihood == pytest.approx(99 / 121, abs=tol)
    assert e.value == pytest.approx(-2000.0, abs=tol * 121 / (1 - gamma) + 1e-9)
    for per_agent in e.counts:
        for c in per_agent.values():
            assert np.all(np.isfinite(c)) and c.min() >= 0
    policy = dp.random_policy(m, nodes=2, seed=3)
    exact = reference_value(m, policy, discount=gamma)
    assert dp.evaluate(m, policy, discount=gamma, method=method) == pytest.approx(exact, rel=1e-9)
    if method == "series":
        return  # 23,000 propagation steps per E-step: the hand-derived case above suffices
    e = dp.e_step(m, policy, discount=gamma, method=method)
    assert e.value == pytest.approx(exact, abs=tol * 121 / (1 - gamma) + 1e-9)
    # Counts are finite, nonnegative and the M-step improves.
    for per_agent in e.counts:
        for c in per_agent.values():
            assert np.all(np.isfinite(c)) and c.min() >= 0 and c.sum() > 0
    assert dp.evaluate(m, m_step(policy, e.counts), discount=gamma) > exact
