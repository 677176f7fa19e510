"""The compiled contractions against opt_einsum and the leave-one-out definition.

* ``Contraction`` (direct numpy executor, constants folded) against opt_einsum's
  ``contract_expression`` of the same operands;
* ``Gradient`` (one forward and one backward sweep) against one leave-one-out
  contraction per slot.
"""

import numpy as np
import pytest

from decpomdp.dbn import Factor
from decpomdp.dbn.contraction import Contraction, Gradient, Slot, leave_one_out


# -- random tensor networks ---------------------------------------------------------------
def random_network(rng, n_operands, n_indices, max_size=4, constant_share=0.4):
    """Operands over random subsets of indices; some constants, the rest slots."""
    names = [f"i{k}" for k in range(n_indices)]
    sizes = {n: int(rng.integers(1, max_size + 1)) for n in names}
    operands, arrays = [], []
    for k in range(n_operands):
        inds = list(rng.choice(names, size=int(rng.integers(1, min(4, n_indices) + 1)), replace=False))
        data = rng.random([sizes[i] for i in inds])
        if rng.random() < constant_share:
            operands.append(Factor(data, inds))
        else:
            operands.append(Slot(inds, data.shape, f"x{k}"))
            arrays.append(data)
    if not arrays:  # at least one slot
        f = operands[0]
        operands[0] = Slot(f.inds, f.shape, "x0")
        arrays.append(np.array(f.data))
    return operands, arrays, names, sizes


@pytest.mark.parametrize("seed", range(25))
def test_direct_contraction_equals_opt_einsum(seed):
    rng = np.random.default_rng(seed)
    operands, arrays, names, _ = random_network(rng, int(rng.integers(1, 8)), int(rng.integers(2, 7)))
    present = list(dict.fromkeys(i for op in operands for i in op.inds))
    output = list(rng.choice(present, size=int(rng.integers(0, len(present) + 1)), replace=False))
    fast = Contraction(operands, output)
    slow = Contraction(operands, output, engine="opt_einsum")
    np.testing.assert_allclose(fast(*arrays), slow(*arrays), rtol=1e-12, atol=1e-12)
    assert fast.output_shape == slow.output_shape and fast.equation == slow.equation


def test_blas_steps_and_folded_constants_equal_opt_einsum():
    rng = np.random.default_rng(7)
    A = Factor(rng.random((30, 40)), ["i", "j"])
    B = Factor(rng.random((40, 20)), ["j", "k"])
    x = Slot(["k", "l"], (20, 50))
    y = Slot(["l", "m", "i"], (50, 30, 30))
    xs = [rng.random((20, 50)), rng.random((50, 30, 30))]
    for output in (["i", "m"], ["m", "i"], [], ["l"]):
        fast = Contraction([A, B, x, y], output)
        slow = Contraction([A, B, x, y], output, engine="opt_einsum")
        np.testing.assert_allclose(fast(*xs), slow(*xs), rtol=1e-12)
        # Every step run at call time involves a slot: A B is computed once.
        assert all(any(fast._registers[k] is None for k in ins) for _, ins, _ in fast._ops)
        assert len(fast._ops) <= 3


def test_all_constant_and_single_slot_contractions():
    T = Factor([[0.9, 0.1], [0.2, 0.8]], ["s", "s'"], children=["s'"])
    assert Contraction([T], ["s'", "s"])().tolist() == [[0.9, 0.2], [0.1, 0.8]]
    x = np.array([[1.0, 2.0], [3.0, 4.0]])
    same = Contraction([Slot(["a", "b"], (2, 2))], ["a", "b"])(x)
    assert same is not x and same.tolist() == x.tolist()  # never the caller's own array
    assert Contraction([Slot(["a", "b"], (2, 2))], ["b", "a"])(x).tolist() == x.T.tolist()
    assert float(Contraction([Slot(["a", "b"], (2, 2))], [])(x)) == 10.0


@pytest.mark.parametrize("seed", range(25))
def test_gradient_equals_leave_one_out(seed):
    rng = np.random.default_rng(100 + seed)
    operands, arrays, _, _ = random_network(rng, int(rng.integers(1, 8)), int(rng.integers(2, 7)))
    slots = [k for k, op in enumerate(operands) if isinstance(op, Slot)]
    wrt = [k for k in slots if rng.random() < 0.7] or slots[:1]
    value, grads = Gradient(operands, wrt)(*arrays)
    total = Contraction(operands, [], engine="opt_einsum")(*arrays)
    np.testing.assert_allclose(value, total, rtol=1e-12)
    position = {k: j for j, k in enumerate(slots)}
    for k, g in zip(wrt, grads):
        ref = leave_one_out(operands, k)(*[a for j, a in zip(slots, arrays) if j != k])
        assert g.shape == operands[k].shape
        np.testing.assert_allclose(g, ref, rtol=1e-10, atol=1e-12)
        # Z is linear in each operand: sum(x * dZ/dx) = Z.
        np.testing.assert_allclose(np.sum(arrays[position[k]] * g), total, rtol=1e-10)


def test_gradient_with_blas_steps_and_lonely_indices():
    rng = np.random.default_rng(3)
    # "z" appears only in the first slot: its derivative is constant along z.
    ops = [Slot(["i", "z"], (40, 3)), Factor(rng.random((40, 50)), ["i", "j"]), Slot(["j", "k"], (50, 60)),
           Slot(["k"], (60,))]
    arrays = [rng.random((40, 3)), rng.random((50, 60)), rng.random(60)]
    _, grads = Gradient(ops, [0, 2, 3])(*arrays)
    for k, g in zip([0, 2, 3], grads):
        others = [a for j, a in zip([0, 2, 3], arrays) if j != k]
        np.testing.assert_allclose(g, leave_one_out(ops, k)(*others), rtol=1e-10)
    x = Slot(["i"], (3,))
    _, (only,) = Gradient([x], [0])(np.arange(3.0))
    assert only.tolist() == [1.0, 1.0, 1.0]
    with pytest.raises(ValueError):
        Gradient([Factor(np.ones(2), ["i"]), x], [0])
