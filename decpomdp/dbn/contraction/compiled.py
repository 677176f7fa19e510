"""The compile-once API: :class:`Contraction` and :class:`Gradient` over named-index operands.

Both are planned when built (:mod:`~decpomdp.dbn.contraction.executor`) and
only execute their steps when called.  :func:`leave_one_out` is the
reference of :class:`Gradient` and ``Contraction(..., engine="opt_einsum")``
the reference of the executor.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import opt_einsum as oe

from ..factors import Factor
from .executor import Slot, _broadcaster, _identity, _ones, cheapest_tree, step_function
from .paths import SymbolMap, choose_optimizer


class Contraction:
    """A compiled contraction of factors (constants) and slots (arguments).

    Parameters
    ----------
    operands : sequence of Factor or Slot
        Factors are baked in as constants; slots are passed when calling, in
        the order they appear here.
    output : sequence of str
        Index names of the result, in order.
    optimize : str, optional
        opt_einsum path optimiser; default :func:`choose_optimizer`.
    engine : {"direct", "opt_einsum"}
        ``"direct"`` runs the planned steps with numpy (see the module notes);
        ``"opt_einsum"`` builds opt_einsum's ``contract_expression`` (slower
        per call; kept as the reference).

    Examples
    --------
    >>> import numpy as np
    >>> T = Factor([[0.9, 0.1], [0.2, 0.8]], ["s", "s'"], children=["s'"])
    >>> backup = Contraction([T, Slot(["s'"], [2])], ["s"])
    >>> backup(np.array([1.0, 0.0])).tolist()
    [0.9, 0.2]
    """

    def __init__(self, operands: Sequence, output: Sequence[str], optimize: str | None = None,
                 engine: str = "direct"):
        symbols = SymbolMap()
        self.output = tuple(output)
        self.slots = [op for op in operands if isinstance(op, Slot)]
        self.engine = engine
        self.cost = self.largest = None
        self._expr = self._value = None
        if engine == "opt_einsum":
            self._build_opt_einsum(operands, optimize, symbols)
            return
        if engine != "direct":
            raise ValueError(f"unknown contraction engine {engine!r}")
        self.equation = ",".join(symbols.term(op.inds) for op in operands) + "->" + symbols.term(self.output)
        p = cheapest_tree(operands, self.output, optimize)
        #: Index-space entries of the steps run per call (a cost estimate).
        self.cost = p.cost
        #: Entries of the largest intermediate (a memory estimate).
        self.largest = p.largest
        self.output_shape = tuple(p.sizes[i] for i in self.output)
        self._registers = [value for _, value in p.nodes]
        self._slot_regs = tuple(p.slot_nodes)
        self._ops = tuple((fn, tuple(ins), out) for ins, out, fn in p.steps if p.nodes[out][1] is None)
        self._root = p.root
        if p.nodes[p.root][1] is not None:  # all operands constant: evaluated once
            self._value = p.nodes[p.root][1]
        elif self._ops and self._ops[-1][0] is _identity or self._root in self._slot_regs:
            # Never hand back a caller's own array as the result.
            self._ops = self._ops + ((np.array, (self._root,), self._root),)

    def _build_opt_einsum(self, operands, optimize, symbols):
        optimize = optimize or choose_optimizer(len(operands))
        sizes: dict = {}
        terms, shapes, const_index = [], [], []
        for k, op in enumerate(operands):
            for ind, n in zip(op.inds, op.shape):
                if sizes.setdefault(ind, n) != n:
                    raise ValueError(f"index {ind!r} has length {sizes[ind]} in one operand and {n} in {op!r}")
            terms.append(symbols.term(op.inds))
            if isinstance(op, Factor):
                shapes.append(op.data)
                const_index.append(k)
            else:
                shapes.append(op.shape)
        missing = [i for i in self.output if i not in sizes]
        if missing:
            raise ValueError(f"output indices {missing} appear in no operand")
        self.output_shape = tuple(sizes[i] for i in self.output)
        self.equation = ",".join(terms) + "->" + symbols.term(self.output)
        if self.slots or not const_index:
            self._expr = oe.contract_expression(self.equation, *shapes, constants=const_index, optimize=optimize)
        else:
            self._value = oe.contract(self.equation, *shapes, optimize=optimize)

    def __call__(self, *arrays) -> np.ndarray:
        if len(arrays) != len(self.slots):
            raise TypeError(f"contraction expects {len(self.slots)} arrays {self.slots}, got {len(arrays)}")
        if self._value is not None:
            return self._value
        if self._expr is not None:
            return self._expr(*arrays)
        regs = list(self._registers)
        for k, a in zip(self._slot_regs, arrays):
            regs[k] = a
        for fn, ins, out in self._ops:
            regs[out] = fn(*[regs[k] for k in ins])
        return regs[self._root]

    def __repr__(self) -> str:
        return f"Contraction({self.equation})"


class Gradient:
    """All derivatives of a full (scalar) contraction with respect to some slots.

    ``Z = sum over every index of the product of the operands``; calling with
    the slots' arrays returns ``(Z, [dZ/d slot for slot in wrt])``, each
    derivative over its slot's indices.  One forward sweep over the planned
    tree keeps every intermediate; one backward sweep (reverse mode) passes
    each node's adjoint to its children, each backward step costing what its
    forward step cost.  All the derivatives together cost about three
    contractions, instead of one contraction per slot with that slot left
    out (:func:`leave_one_out`, the reference).

    Parameters
    ----------
    operands : sequence of Factor or Slot
    wrt : sequence of int
        Positions in ``operands`` of the slots to differentiate by.

    Examples
    --------
    >>> import numpy as np
    >>> x, y = Slot(["i"], [2], "x"), Slot(["i", "j"], [2, 3], "y")
    >>> z, (dx, dy) = Gradient([x, y], wrt=[0, 1])(np.array([1.0, 2.0]), np.ones((2, 3)))
    >>> float(z), dx.tolist(), dy.tolist()
    (9.0, [3.0, 3.0], [[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]])
    """

    def __init__(self, operands: Sequence, wrt: Sequence[int], optimize: str | None = None):
        operands = list(operands)
        wrt = list(wrt)
        for k in wrt:
            if not isinstance(operands[k], Slot):
                raise ValueError(f"operand {k} ({operands[k]!r}) is a constant, not a slot")
        self.slots = [op for op in operands if isinstance(op, Slot)]
        targets = [operands[k] for k in wrt]
        p = cheapest_tree(operands, (), optimize)
        #: Index-space entries of the forward steps run per call; the backward
        #: sweep costs about twice that (a cost estimate).
        self.cost = p.cost
        #: Entries of the largest intermediate of the forward sweep (the
        #: backward one's adjoints have the same sizes).
        self.largest = p.largest
        # Folding keeps the slots (objects and order), so find the wrt leaves by identity.
        slot_leaf = {id(s): leaf for s, leaf in zip(self.slots, p.slot_nodes)}
        wrt_leaves = [slot_leaf[id(s)] for s in targets]
        if p.nodes[p.root][1] is not None:
            raise ValueError("a gradient needs at least one slot")
        sizes = p.sizes
        n_nodes = len(p.nodes)
        parent_step = {}
        for s, (ins, out, _) in enumerate(p.steps):
            for k in ins:
                parent_step[k] = s
        # Which nodes need an adjoint: those on a path from the root to a wrt leaf.
        needs = set()
        for leaf in wrt_leaves:
            k = leaf
            while k not in needs:
                needs.add(k)
                if k == p.root:
                    break
                k = p.steps[parent_step[k]][1]
        ops = [(fn, tuple(ins), out) for ins, out, fn in p.steps if p.nodes[out][1] is None]
        adjoint = {p.root: None}  # None: the root's adjoint, 1
        n_regs = n_nodes
        for ins, out, _ in reversed(p.steps):
            if out not in needs:
                continue
            for k in ins:
                if k not in needs:
                    continue
                operand_regs = [] if adjoint[out] is None else [adjoint[out]]
                operand_inds = [] if adjoint[out] is None else [p.nodes[out][0]]
                for j in ins:
                    if j != k:
                        operand_regs.append(j)
                        operand_inds.append(p.nodes[j][0])
                target = p.nodes[k][0]
                present = {i for inds in operand_inds for i in inds}
                kept = tuple(i for i in target if i in present)
                reg = n_regs
                n_regs += 1
                if not operand_regs:
                    ops.append((_ones(tuple(sizes[i] for i in target)), (), reg))
                else:
                    ops.append((step_function(operand_inds, kept, sizes), tuple(operand_regs), reg))
                    if kept != target:
                        shape = tuple(sizes[i] for i in target)
                        view = tuple(sizes[i] if i in present else 1 for i in target)
                        ops.append((_broadcaster(shape, view), (reg,), reg))
                adjoint[k] = reg
        self._registers = [value for _, value in p.nodes] + [None] * (n_regs - n_nodes)
        self._slot_regs = tuple(p.slot_nodes)
        self._ops = tuple(ops)
        self._root = p.root
        self._outputs = tuple(adjoint[leaf] for leaf in wrt_leaves)
        self.wrt = tuple(targets)

    def __call__(self, *arrays) -> tuple:
        if len(arrays) != len(self.slots):
            raise TypeError(f"gradient expects {len(self.slots)} arrays {self.slots}, got {len(arrays)}")
        regs = list(self._registers)
        for k, a in zip(self._slot_regs, arrays):
            regs[k] = a
        for fn, ins, out in self._ops:
            regs[out] = fn(*[regs[k] for k in ins])
        return regs[self._root], [regs[k] for k in self._outputs]


def leave_one_out(operands: Sequence, k: int, engine: str = "opt_einsum") -> Contraction:
    """``dZ/d operands[k]`` as one contraction of the other operands (the
    reference for :class:`Gradient`); indices only ``operands[k]`` has get a
    vector of ones.  Its slots are the other operands' slots, in order."""
    others = [op for j, op in enumerate(operands) if j != k]
    target = operands[k]
    present = {i for op in others for i in op.inds}
    ones = [Factor(np.ones(n), [i]) for i, n in zip(target.inds, target.shape) if i not in present]
    return Contraction(others + ones, target.inds, engine=engine)


def slot_for(factor: Factor, label: str = "") -> Slot:
    """A slot with the indices and shape of ``factor``."""
    return Slot(factor.inds, factor.shape, label or factor.name)
