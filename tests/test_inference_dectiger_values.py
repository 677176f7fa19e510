"""Dec-Tiger's values that can be derived by hand (always listen: -20 at discount 0.9; both opening
the left door blindly), the value function's table, and that every method and the reference agree on
a random policy."""

import numpy as np
import pytest

import decpomdp as dp
from builders import listen_policy
from decpomdp.inference import EvaluationError, reference_value


# -- Dec-Tiger values ---------------------------------------------------------------


def test_dectiger_always_listen_is_minus_20():
    # Both agents listen forever: reward -2 per step, -2 / (1 - 0.9) = -20.
    assert dp.evaluate(dp.models.dectiger(), listen_policy()) == pytest.approx(-20.0, abs=1e-9)


def test_dectiger_always_listen_with_discount_override():
    assert dp.evaluate(dp.models.dectiger(), listen_policy(), discount=0.95) == pytest.approx(-40.0, abs=1e-9)
    assert dp.evaluate(dp.models.dectiger().with_discount(0.5), listen_policy()) == pytest.approx(-4.0, abs=1e-9)


def test_dectiger_both_always_open_left():
    # Every step resets the tiger uniformly: half the time both open the tiger
    # door (-50), half the time the treasure door (+20): -15 / (1 - 0.9).
    open_left = dp.FSC.deterministic([1], [[0, 0]], n_actions=3)
    pol = dp.JointPolicy([open_left, open_left])
    assert dp.evaluate(dp.models.dectiger(), pol) == pytest.approx(-150.0, abs=1e-9)


def test_value_function_table_of_listen_policy():
    vf = dp.value_function(dp.models.dectiger(), listen_policy())
    assert vf.inds == ("s", "n_1", "n_2")
    np.testing.assert_allclose(vf.table, np.full((2, 1, 1), -20.0), atol=1e-9)


def test_random_policy_reference_and_methods_agree_on_dectiger():
    m = dp.models.dectiger()
    for seed in range(3):
        pol = dp.random_policy(m, nodes=[1, 3], seed=seed)
        dense = dp.evaluate(m, pol, method="dense")
        assert dense == pytest.approx(reference_value(m, pol), abs=1e-9)
        assert dp.evaluate(m, pol, method="series") == pytest.approx(dense, abs=1e-9)


def test_evaluation_needs_a_discount_below_one():
    with pytest.raises(EvaluationError, match=r"model dectiger: .*discount in \(0, 1\), got 1\.0"):
        dp.evaluate(dp.models.dectiger().with_discount(1.0), listen_policy())
