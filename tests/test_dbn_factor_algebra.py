"""Factor algebra: marginals, products, restriction and normalisation on hand-written tables."""

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.dbn import FactorError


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
