"""The compiled executor: a contraction planned into pairwise steps, each a direct numpy call.

:class:`ContractionTree` plans a path (:mod:`~decpomdp.dbn.contraction.paths`)
over the operands, combines the constant ones at once, and turns every
remaining pairwise step into one callable (:func:`step_function`): a
transposed view, ``numpy.tensordot`` (BLAS) for large matrix products, or
one ``numpy.einsum`` with a precomputed equation.  :func:`cheapest_tree`
also tries the constants folded into one table and keeps the cheaper plan.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Sequence

import numpy as np
import opt_einsum as oe

from ...files import check_memory
from ..factors import Factor
from .paths import SymbolMap, choose_optimizer

#: A pairwise step that is a matrix product runs as ``numpy.tensordot`` (BLAS)
#: when its index space has at least this many entries; smaller steps run as
#: one ``numpy.einsum`` call (tensordot's Python wrapper costs more than the
#: arithmetic on tiny operands).
BLAS_MIN_SIZE = 16384
#: The constant operands of a contraction are also tried folded into one
#: table (planned separately, the cheaper plan kept) when that table has at
#: most this many entries.
FOLD_LIMIT = 1 << 20

_LETTERS = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"


class Slot:
    """A placeholder operand: named indices and a shape, supplied at call time."""

    __slots__ = ("inds", "shape", "label")

    def __init__(self, inds: Sequence[str], shape: Sequence[int], label: str = ""):
        self.inds = tuple(inds)
        self.shape = tuple(int(s) for s in shape)
        self.label = label

    def __repr__(self) -> str:
        return f"Slot({self.label or '?'}, {self.inds})"


# -- pairwise steps ---------------------------------------------------------------------
def _identity(x):
    return x


def _transposer(axes):
    return lambda x: x.transpose(axes)


def _broadcaster(shape, view_shape):
    return lambda x: np.broadcast_to(x.reshape(view_shape), shape)


def _ones(shape):
    ones = np.broadcast_to(np.float64(1.0), shape)
    return lambda: ones


def _tensordot(axes, perm):
    if perm is None:
        return lambda a, b: np.tensordot(a, b, axes)
    return lambda a, b: np.tensordot(a, b, axes).transpose(perm)


def step_function(in_inds: Sequence[tuple], out_inds: tuple, sizes: dict):
    """A callable computing ``out_inds`` from arrays over ``in_inds`` (sum of products).

    One input whose indices are ``out_inds`` (in some order) gives the input
    or a transposed view; two inputs forming a large matrix product give
    ``numpy.tensordot``; anything else one ``numpy.einsum`` call with a
    precomputed equation.
    """
    if len(in_inds) == 1 and sorted(in_inds[0]) == sorted(out_inds) and len(set(out_inds)) == len(out_inds):
        (a,) = in_inds
        if tuple(a) == tuple(out_inds):
            return _identity
        return _transposer(tuple(a.index(i) for i in out_inds))
    union = list(dict.fromkeys(i for inds in in_inds for i in inds))
    if len(in_inds) == 2 and math.prod(sizes[i] for i in union) >= BLAS_MIN_SIZE:
        a, b = in_inds
        out = set(out_inds)
        blas = all((i in a) + (i in b) + (i in out) == 2 for i in union)
        if blas:
            contracted = [i for i in a if i in b]
            axes = (tuple(a.index(i) for i in contracted), tuple(b.index(i) for i in contracted))
            natural = [i for i in a if i not in b] + [i for i in b if i not in a]
            perm = None if natural == list(out_inds) else tuple(natural.index(i) for i in out_inds)
            return _tensordot(axes, perm)
    if len(union) > len(_LETTERS):
        raise ValueError(f"a pairwise step over {len(union)} indices exceeds numpy.einsum's {len(_LETTERS)} letters")
    letter = {i: _LETTERS[k] for k, i in enumerate(union)}
    eq = ",".join("".join(letter[i] for i in inds) for inds in in_inds) + "->" + "".join(letter[i] for i in out_inds)
    return partial(np.einsum, eq)


# -- planning -------------------------------------------------------------------------------
class ContractionTree:
    """A contraction tree: leaves are operands, internal nodes the planned steps.

    ``nodes[k] = (inds, value)``: value is an array for constants (leaves and
    steps over constants only), None for anything depending on a slot.
    ``steps = [(input node ids, output node id)]`` in execution order.
    """

    def __init__(self, operands, output, optimize):
        sizes: dict = {}
        for op in operands:
            for ind, n in zip(op.inds, op.shape):
                if sizes.setdefault(ind, n) != n:
                    raise ValueError(f"index {ind!r} has length {sizes[ind]} in one operand and {n} in {op!r}")
        missing = [i for i in output if i not in sizes]
        if missing:
            raise ValueError(f"output indices {missing} appear in no operand")
        self.sizes = sizes
        self.output = tuple(output)
        self.nodes = [(tuple(op.inds), op.data if isinstance(op, Factor) else None) for op in operands]
        self.slot_nodes = [k for k, op in enumerate(operands) if isinstance(op, Slot)]
        symbols = SymbolMap()
        equation = ",".join(symbols.term(op.inds) for op in operands) + "->" + symbols.term(self.output)
        if len(operands) == 1:
            path = [(0,)]
        else:
            path, _ = oe.contract_path(equation, *[op.shape for op in operands], shapes=True, optimize=optimize)
        live = list(range(len(operands)))
        self.steps = []
        self.cost = 0  # index-space entries summed over the steps that run at call time
        self.largest = 0  # entries of the largest intermediate result
        for n, contract in enumerate(path):
            ins = [live.pop(p) for p in sorted(contract, reverse=True)]
            if n == len(path) - 1:
                out = self.output
            else:
                keep = {i for k in live for i in self.nodes[k][0]} | set(self.output)
                out = tuple(dict.fromkeys(i for k in ins for i in self.nodes[k][0] if i in keep))
            fn = step_function([self.nodes[k][0] for k in ins], out, sizes)
            values = [self.nodes[k][1] for k in ins]
            entries = math.prod(sizes[i] for i in out)
            self.largest = max(self.largest, entries)
            if all(v is not None for v in values):
                # Constants are combined now, once: their result must fit.
                check_memory(8 * entries, f"a constant table over {', '.join(out)} ({entries:,} entries)",
                             "the model's factors are too large to combine; use a factored model or a sparse engine")
                value = np.asarray(fn(*values))
                value.setflags(write=False)
            else:
                value = None
                union = {i for k in ins for i in self.nodes[k][0]}
                self.cost += math.prod(sizes[i] for i in union)
            self.nodes.append((out, value))
            self.steps.append((ins, len(self.nodes) - 1, fn))
            live.append(len(self.nodes) - 1)
        self.root = live[0]


def _fold_constants(operands, output):
    """``operands`` with every constant replaced by one folded constant (or None
    when there are fewer than two constants or the fold would be too large)."""
    constants = [op for op in operands if isinstance(op, Factor)]
    if len(constants) < 2:
        return None
    others = [op for op in operands if not isinstance(op, Factor)]
    needed = {i for op in others for i in op.inds} | set(output)
    inds = tuple(dict.fromkeys(i for f in constants for i in f.inds if i in needed))
    sizes = {i: n for f in constants for i, n in zip(f.inds, f.shape)}
    if math.prod(sizes[i] for i in inds) > FOLD_LIMIT:
        return None
    symbols = SymbolMap()
    eq = ",".join(symbols.term(f.inds) for f in constants) + "->" + symbols.term(inds)
    data = oe.contract(eq, *[f.data for f in constants], optimize=choose_optimizer(len(constants)))
    folded = Factor.unchecked(np.asarray(data), inds, name="*".join(f.name for f in constants))
    return [folded] + others


def cheapest_tree(operands, output, optimize=None) -> ContractionTree:
    """The cheaper of the trees with constants as given and folded into one.

    Examples
    --------
    >>> A = Factor(np.ones((3, 4)), ["i", "j"]); B = Factor(np.ones((4, 5)), ["j", "k"])
    >>> cheapest_tree([A, B, Slot(["k"], [5])], ["i"]).cost  # A B folded: one 3 x 5 step per call
    15
    """
    optimize = optimize or choose_optimizer(len(operands))
    best = ContractionTree(operands, output, optimize)
    folded = _fold_constants(operands, output)
    if folded is not None and len(folded) > 1:
        alternative = ContractionTree(folded, output, choose_optimizer(len(folded)))
        if alternative.cost < best.cost:
            # The slots keep their order, so call arguments are unchanged.
            best = alternative
    return best
