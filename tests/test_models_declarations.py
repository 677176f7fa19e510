"""Declaring factors and models: a table that is not a distribution, of the wrong shape or not
finite, an unknown or undefined parent, a name used twice, a cycle within a slice or a discount out
of range is refused with the factor's name, the row's label and what is wrong."""

import re

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.dbn import Factor, FactorError, NetworkError, TwoSliceDBN, Variable
from decpomdp.models import DecPOMDP, ModelError, make_agents


# -- bad input: factors ------------------------------------------------------------

S = Variable("s", ["left", "right"])


def test_cpt_row_summing_to_097_is_rejected():
    with pytest.raises(FactorError, match=r"factor T: distribution over \(s'\) sums to 0\.97 \(not 1\) at s=left"):
        Factor([[0.5, 0.47], [0.5, 0.5]], ["s", "s'"], children=["s'"], name="T", domains={"s": S})


def test_second_row_reported_with_its_label():
    with pytest.raises(FactorError, match=r"sums to 0\.97 \(not 1\) at s=right"):
        Factor([[0.5, 0.5], [0.5, 0.47]], ["s", "s'"], children=["s'"], name="T", domains={"s": S})


def test_negative_entry_is_rejected():
    with pytest.raises(FactorError, match=r"factor T: negative entry -0\.1 at s=left, s'=right"):
        Factor([[1.1, -0.1], [0.5, 0.5]], ["s", "s'"], children=["s'"], name="T", domains={"s": S})


def test_negative_reward_is_allowed():
    assert Factor([-1.0, 2.0], ["s"], name="R").data.tolist() == [-1.0, 2.0]


def test_wrong_shape_against_variable():
    with pytest.raises(FactorError, match=r"factor T: axis 's' has length 3 but variable 's' has 2 values"):
        Factor(np.full((3, 2), 0.5), ["s", "s'"], children=["s'"], name="T", domains={"s": S})


def test_wrong_number_of_axes():
    with pytest.raises(FactorError, match=r"factor T: table has 1 axes but 2 indices"):
        Factor([0.5, 0.5], ["s", "s'"], children=["s'"], name="T")


def test_non_finite_entry():
    with pytest.raises(FactorError, match=r"factor R: non-finite entry nan"):
        Factor([0.0, np.nan], ["s"], name="R")


def test_normalize_true_renormalises():
    f = Factor([[1.0, 3.0], [2.0, 2.0]], ["s", "s'"], children=["s'"], name="T", normalize=True)
    np.testing.assert_array_equal(f.data, [[0.25, 0.75], [0.5, 0.5]])
    np.testing.assert_allclose(f.data.sum(axis=1), 1.0)


def test_normalize_true_rejects_zero_row():
    with pytest.raises(FactorError, match=r"factor T: cannot normalise, distribution over \(s'\) sums to 0 at s=1"):
        Factor([[1.0, 3.0], [0.0, 0.0]], ["s", "s'"], children=["s'"], name="T", normalize=True)


def test_fsc_normalize_true():
    c = dp.FSC([2.0], [[1.0, 1.0, 2.0]], [[[5.0], [1.0]]], normalize=True)
    np.testing.assert_array_equal(c.pi, [[0.25, 0.25, 0.5]])
    np.testing.assert_array_equal(c.nu, [1.0])


def test_fsc_row_summing_to_097_names_table():
    with pytest.raises(FactorError, match=r"factor pi: distribution over \(a\) sums to 0\.97"):
        dp.FSC([1.0], [[0.5, 0.47, 0.0]], [[[1.0], [1.0]]])


# -- bad input: models and networks ------------------------------------------------


def tiger_parts():
    m = dp.models.dectiger()
    return m, dict(agents=m.agents, states=m.states, initial=m.initial, transitions=m.transitions,
                   observations=m.observations, rewards=m.rewards)


def test_unknown_parent_is_rejected():
    m, parts = tiger_parts()
    parts["transitions"] = [Factor(np.full((2, 2, 3, 3, 2), 0.5), ["s", "x", "a1", "a2", "s'"], children=["s'"],
                                   name="Tx")]
    with pytest.raises(ModelError, match=r"transition factor Tx: index 'x' is not a declared variable"):
        DecPOMDP(**parts)


def test_parent_declared_but_undefined_at_t0_is_rejected():
    m, parts = tiger_parts()
    # An observation factor conditioned on the *current* observation o1.
    parts["observations"] = [Factor(np.full((2, 2), 0.5), ["o1", "o1'"], children=["o1'"], name="Obad"),
                             m.observations[1]]
    with pytest.raises(ModelError, match=r"factor Obad: parent 'o1' is neither a state variable defined at t = 0"):
        DecPOMDP(**parts)


def test_wrong_shape_in_model_factor():
    m, parts = tiger_parts()
    parts["transitions"] = [Factor(np.full((3, 3, 3, 2), 0.5), ["s", "a1", "a2", "s'"], children=["s'"], name="Tbad")]
    with pytest.raises(ModelError, match=r"factor Tbad: axis 's' has length 3, variable 's' has 2 values"):
        DecPOMDP(**parts)


def test_wrong_shape_in_reward():
    m, parts = tiger_parts()
    parts["rewards"] = [Factor(np.zeros((2, 3, 4)), ["s", "a1", "a2"], name="Rbad")]
    with pytest.raises(ModelError, match=r"reward factor Rbad: axis 'a2' has length 4, variable has 3 values"):
        DecPOMDP(**parts)


def test_variable_defined_twice():
    m, parts = tiger_parts()
    parts["transitions"] = list(m.transitions) + [
        Factor(np.full((2, 2), 0.5), ["s", "s'"], children=["s'"], name="T2")]
    with pytest.raises(ModelError, match=r"variable \"s'\" is defined twice in the transition: by T and by T2"):
        DecPOMDP(**parts)


def test_variable_name_used_twice():
    m, parts = tiger_parts()
    agents = make_agents([3, 3], [2, 2])
    bad = dp.models.Agent("2", Variable("a1", 3), Variable("o2", 2))  # second agent reuses "a1"
    parts["agents"] = [agents[0], bad]
    with pytest.raises(ModelError, match=r"variable names used twice: \['a1'\]"):
        DecPOMDP(**parts)


def factored_parts(x_next_parents):
    """A two-variable state (x, y) model with y' depending on x' and x' on ``x_next_parents``."""
    x, y = Variable("x", 2), Variable("y", 2)
    agents = make_agents([2], [2])
    half = lambda *shape: np.full(shape, 0.5)
    return dict(
        agents=agents, states=[x, y],
        initial=[Factor([0.5, 0.5], ["x"], children=["x"], name="bx"),
                 Factor([0.5, 0.5], ["y"], children=["y"], name="by")],
        transitions=[Factor(half(2, 2, 2), [*x_next_parents, "x'"], children=["x'"], name="Fx"),
                     Factor(half(2, 2), ["x'", "y'"], children=["y'"], name="Fy")],
        observations=[Factor(half(2, 2), ["a1", "o1'"], children=["o1'"], name="O1")],
        rewards=[Factor(np.zeros((2, 2)), ["x", "a1"], name="R")],
    )


def test_factored_state_without_cycle_is_accepted():
    m = DecPOMDP(**factored_parts(["x", "a1"]))
    assert m.n_states == 4


def test_cycle_within_a_slice_is_rejected():
    with pytest.raises(ModelError, match=re.escape("cycle within a slice in the transition: ")):
        DecPOMDP(**factored_parts(["y'", "a1"]))
    with pytest.raises(ModelError, match=r"(x' -> y' -> x'|y' -> x' -> y')"):
        DecPOMDP(**factored_parts(["y'", "a1"]))


def test_cycle_in_a_bare_network():
    x, y = Variable("x", 2), Variable("y", 2)
    with pytest.raises(NetworkError, match=r"cycle within a slice in the prior: (x -> y -> x|y -> x -> y)"):
        TwoSliceDBN({"x": x, "y": y},
                    prior=[Factor(np.full((2, 2), 0.5), ["y", "x"], children=["x"], name="Px"),
                           Factor(np.full((2, 2), 0.5), ["x", "y"], children=["y"], name="Py")],
                    transition=[Factor(np.full((2, 2), 0.5), ["x", "x'"], children=["x'"]),
                                Factor(np.full((2, 2), 0.5), ["y", "y'"], children=["y'"])])


def test_discount_out_of_range():
    m, parts = tiger_parts()
    with pytest.raises(ModelError, match=r"discount must be in \(0, 1\], got 0\.0"):
        DecPOMDP(**parts, discount=0.0)
