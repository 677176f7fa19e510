"""Named-index factors: conditional probability tables and utility tables.

A :class:`Factor` is an array with one named axis per variable, in the spirit
of ``quimb.Tensor(data, inds)``.  A *conditional* factor marks some axes as
children: for every assignment of the other axes (the parents) the entries over
the children form a probability distribution.  A *utility* factor (a reward)
has no children and may hold any finite real numbers.
"""

from __future__ import annotations

import math
import numbers
from typing import Iterable, Mapping

import numpy as np
import opt_einsum as oe

from .variables import Variable, base_name
from ..files import check_memory
from ..lazy import lazy_module

nx = lazy_module("networkx")

#: Tolerance used when checking that conditional distributions sum to one.
SUM_TOLERANCE = 1e-9


class FactorError(ValueError):
    """A factor's table is malformed; the message names the factor and the problem."""


class Factor:
    """An array with named axes, optionally conditional on some of them.

    Parameters
    ----------
    data : array_like
        The table, one axis per entry of ``inds``.
    inds : sequence of str
        Axis names: variable names, primed (``"s'"``) for the next slice.
    children : sequence of str, optional
        The axes the table is a distribution over.  ``None`` makes a utility
        factor (no normalisation, negative entries allowed).
    name : str, optional
        Used in error messages; defaults to ``P(children|parents)``.
    domains : mapping of str to Variable, optional
        Variables by base name; when given the shape is checked against the
        variables' sizes and errors quote labels instead of integers.
    normalize : bool
        Explicit opt-in: divide every child distribution by its sum instead
        of rejecting one that does not sum to 1.
    tol : float
        Tolerance for the sum-to-one check.

    Examples
    --------
    >>> import numpy as np
    >>> f = Factor([[0.9, 0.1], [0.2, 0.8]], ("s", "s'"), children=("s'",))
    >>> f.parents, f.shape
    (('s',), (2, 2))
    >>> Factor([[0.5, 0.4]], ("s", "s'"), children=("s'",))
    Traceback (most recent call last):
    ...
    decpomdp.dbn.factors.FactorError: factor P(s'|s): distribution over (s') sums to 0.9 (not 1) at s=0
    """

    __slots__ = ("data", "inds", "children", "name", "domains")

    def __init__(
        self,
        data,
        inds: Iterable[str],
        children: Iterable[str] | None = None,
        name: str | None = None,
        domains: Mapping[str, Variable] | None = None,
        normalize: bool = False,
        tol: float = SUM_TOLERANCE,
    ):
        inds = tuple(inds)
        bad = [i for i in inds + tuple(children or ()) if not isinstance(i, str)]
        if bad:
            raise FactorError(f"factor {name or '?'}: index names must be strings, got {bad[0]!r} "
                              f"({type(bad[0]).__name__})")
        self.inds = inds
        self.children = None if children is None else tuple(children)
        self.domains = dict(domains) if domains else {}
        self.name = name or self._default_name()
        if len(set(inds)) != len(inds):
            raise FactorError(f"factor {self.name}: repeated index in {inds}")
        if self.children is not None:
            missing = [c for c in self.children if c not in inds]
            if missing:
                raise FactorError(f"factor {self.name}: children {missing} are not among its indices {inds}")
        if isinstance(data, np.ndarray) and 0 in data.strides:
            # A broadcast view holds far fewer numbers than its copy needs.
            check_memory(8 * math.prod(data.shape), f"factor {self.name}: a table of shape {data.shape}",
                         "use a smaller table (or a factor over fewer variables)")
        try:
            # C order always: a table's memory layout decides numpy's and BLAS's
            # summation order, so a pickled copy (sent to a worker) must not differ.
            array = np.array(data, dtype=float, order="C")
        except OverflowError:
            raise FactorError(f"factor {self.name}: table holds a number too large for a float") from None
        except (TypeError, ValueError) as exc:
            raise FactorError(f"factor {self.name}: table is not a numeric array ({exc})") from None
        if array.ndim != len(inds):
            raise FactorError(
                f"factor {self.name}: table has {array.ndim} axes but {len(inds)} indices {inds}"
            )
        for axis, ind in enumerate(inds):
            var = self.domains.get(base_name(ind))
            if var is not None and array.shape[axis] != var.size:
                raise FactorError(
                    f"factor {self.name}: axis {ind!r} has length {array.shape[axis]} "
                    f"but variable {var.name!r} has {var.size} values"
                )
        if not np.all(np.isfinite(array)):
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
            raise FactorError(f"factor {self.name}: non-finite entry {array[bad]} at {self._describe(bad)}")
        if self.children is not None:
            if np.any(array < 0):
                bad = tuple(int(i) for i in np.argwhere(array < 0)[0])
                raise FactorError(f"factor {self.name}: negative entry {array[bad]} at {self._describe(bad)}")
            array = self._check_sums(array, normalize, tol)
        array.setflags(write=False)
        self.data = array

    @classmethod
    def unchecked(cls, data: np.ndarray, inds: Iterable[str], children: Iterable[str] | None = None,
                  name: str | None = None, domains: Mapping[str, Variable] | None = None) -> "Factor":
        """A factor over ``data`` *without* validation: the one constructor for
        internal use, where the table is valid by construction (the M-step's
        normalised counts, a renamed or folded factor).

        ``data`` must be a float array with one axis per index that nobody
        else writes to (it is made read-only); for a conditional factor it
        must already be nonnegative and sum to one over the children.

        Examples
        --------
        >>> import numpy as np
        >>> Factor.unchecked(np.array([0.25, 0.75]), ["s"], children=["s"]).name
        'P(s)'
        """
        new = cls.__new__(cls)
        data = np.asarray(data, order="C")  # see __init__: the layout decides round-off
        data.setflags(write=False)
        new.data = data
        new.inds = tuple(inds)
        new.children = None if children is None else tuple(children)
        new.domains = dict(domains) if domains else {}
        new.name = name or new._default_name()
        return new

    # -- construction helpers -------------------------------------------------
    def _default_name(self) -> str:
        if self.children is None:
            return "U(" + ",".join(self.inds) + ")"
        parents = [i for i in self.inds if i not in self.children]
        return "P(" + ",".join(self.children) + ("|" + ",".join(parents) if parents else "") + ")"

    def _describe(self, position) -> str:
        """Render an index tuple (full or parents only) with labels."""
        inds = self.inds if len(position) == len(self.inds) else self.parents
        parts = []
        for ind, value in zip(inds, position):
            var = self.domains.get(base_name(ind))
            label = var.labels[value] if var is not None and value < var.size else value
            parts.append(f"{ind}={label}")
        return ", ".join(parts) if parts else "(no parents)"

    def _check_sums(self, array: np.ndarray, normalize: bool, tol: float) -> np.ndarray:
        child_axes = tuple(self.inds.index(c) for c in self.children)
        parent_axes = [a for a in range(array.ndim) if a not in child_axes]
        sums = array.sum(axis=child_axes, keepdims=True)
        flat = sums.reshape([array.shape[a] for a in parent_axes]) if parent_axes else sums.reshape(())
        if normalize:
            if np.any(flat <= 0):
                bad = tuple(int(i) for i in np.argwhere(flat <= 0)[0]) if parent_axes else ()
                raise FactorError(
                    f"factor {self.name}: cannot normalise, distribution over ({','.join(self.children)}) "
                    f"sums to 0 at {self._describe(bad)}"
                )
            return array / sums
        off = np.abs(flat - 1.0) > tol
        if np.any(off):
            bad = tuple(int(i) for i in np.argwhere(off)[0]) if parent_axes else ()
            found = float(flat[bad]) if parent_axes else float(flat)
            raise FactorError(
                f"factor {self.name}: distribution over ({','.join(self.children)}) sums to {found:.12g} "
                f"(not 1) at {self._describe(bad)}"
            )
        return array

    # -- queries ----------------------------------------------------------------
    @property
    def shape(self) -> tuple:
        return self.data.shape

    @property
    def is_conditional(self) -> bool:
        return self.children is not None

    @property
    def parents(self) -> tuple:
        """Indices that are not children (all indices of a utility factor)."""
        if self.children is None:
            return self.inds
        return tuple(i for i in self.inds if i not in self.children)

    def size_of(self, ind: str) -> int:
        """Length of axis ``ind``."""
        return self.data.shape[self.inds.index(ind)]

    def transpose(self, inds: Iterable[str]) -> np.ndarray:
        """The table with axes in the order ``inds`` (a permutation of ``self.inds``)."""
        inds = tuple(inds)
        return np.transpose(self.data, [self.inds.index(i) for i in inds])

    def rename(self, mapping: Mapping[str, str], name: str | None = None,
               domains: Mapping[str, Variable] | None = None) -> "Factor":
        """Copy with indices renamed by ``mapping`` (unmapped indices kept).

        ``domains`` replaces the variables by base name (default: this
        factor's, renamed).

        Examples
        --------
        >>> f = Factor([[0.9, 0.1], [0.2, 0.8]], ["s", "s'"], children=["s'"])
        >>> f.rename({"s": "x", "s'": "x'"}).name
        "P(s'|s)"
        >>> f.rename({"s": "x", "s'": "x'"}, name="T").inds
        ('x', "x'")
        """
        if domains is None:
            domains = {base_name(mapping.get(k, k)): v for k, v in self.domains.items()}
        children = None if self.children is None else tuple(mapping.get(c, c) for c in self.children)
        return Factor.unchecked(self.data, [mapping.get(i, i) for i in self.inds], children, name or self.name,
                                domains)

    # -- algebra ----------------------------------------------------------------
    def _axes(self, inds, what: str) -> tuple:
        inds = tuple(inds)
        missing = [i for i in inds if i not in self.inds]
        if missing:
            raise FactorError(f"factor {self.name}: cannot {what} {missing}: not among its indices {self.inds}")
        return tuple(self.inds.index(i) for i in inds)

    def marginalize(self, inds: Iterable[str], name: str | None = None) -> "Factor":
        """Sum out ``inds``.

        A conditional factor may only lose children (the rest stay a
        conditional distribution); summing out a parent would not give a
        distribution and is refused, as is summing out every child.
        A utility factor may lose any index.

        Examples
        --------
        >>> g = Factor([[[0.25, 0.25], [0.125, 0.375]]], ["z", "a", "b"], children=["a", "b"])
        >>> g.marginalize(["b"]).data.tolist(), g.marginalize(["b"]).children
        ([[0.5, 0.5]], ('a',))
        """
        inds = tuple(inds)
        axes = self._axes(inds, "sum out")
        children = self.children
        if children is not None:
            parents = [i for i in inds if i not in children]
            if parents:
                raise FactorError(f"factor {self.name}: cannot sum out parents {parents} of a conditional factor")
            children = tuple(c for c in children if c not in inds)
            if not children:
                raise FactorError(f"factor {self.name}: summing out {list(inds)} would leave no child")
        kept = [i for i in self.inds if i not in inds]
        with np.errstate(over="ignore"):
            data = self.data.sum(axis=axes)
        _finite(data, f"factor {self.name}: summing out {list(inds)}")
        return Factor.unchecked(data, kept, children, name, self.domains)

    def restrict(self, assignment: Mapping[str, int], name: str | None = None) -> "Factor":
        """Fix some indices to values (integers or labels) and drop their axes.

        A conditional factor may only have parents fixed (fixing a child
        would not leave a distribution).

        Examples
        --------
        >>> f = Factor([[0.9, 0.1], [0.2, 0.8]], ["s", "s'"], children=["s'"])
        >>> f.restrict({"s": 1}).data.tolist(), f.restrict({"s": 1}).inds
        ([0.2, 0.8], ("s'",))
        """
        axes = self._axes(assignment, "fix")
        if self.children is not None:
            fixed_children = [i for i in assignment if i in self.children]
            if fixed_children:
                raise FactorError(f"factor {self.name}: cannot fix children {fixed_children} of a conditional factor")
        position = [slice(None)] * len(self.inds)
        for ind, axis in zip(assignment, axes):
            value = assignment[ind]
            var = self.domains.get(base_name(ind))
            integral = isinstance(value, numbers.Integral) and not isinstance(value, bool)
            if not integral and not (isinstance(value, str) and var is not None):
                kind = "an integer or one of its labels" if var is not None else "an integer"
                raise FactorError(f"factor {self.name}: value {value!r} of {ind!r} is not {kind}")
            index = var.index(value) if var is not None else int(value)
            if not 0 <= index < self.data.shape[axis]:
                raise FactorError(f"factor {self.name}: value {value!r} of {ind!r} out of range "
                                  f"0..{self.data.shape[axis] - 1}")
            position[axis] = index
        kept = [i for i in self.inds if i not in assignment]
        return Factor.unchecked(np.array(self.data[tuple(position)]), kept, self.children, name, self.domains)

    def drop_constant(self, inds: Iterable[str] | None = None, name: str | None = None) -> "Factor":
        """Drop the axes among ``inds`` (default: all parents) along which the
        table is exactly constant; children are never dropped.

        Examples
        --------
        >>> f = Factor([[0.5, 0.5], [0.5, 0.5]], ["s", "o'"], children=["o'"])
        >>> f.drop_constant().inds
        ("o'",)
        """
        candidates = self.parents if inds is None else tuple(inds)
        self._axes(candidates, "drop")
        if self.children is not None:
            bad = [i for i in candidates if i in self.children]
            if bad:
                raise FactorError(f"factor {self.name}: cannot drop children {bad}")
        table, kept = self.data, list(self.inds)
        for ind in candidates:
            axis = kept.index(ind)
            first = np.take(table, [0], axis=axis)
            if np.array_equal(table, np.broadcast_to(first, table.shape)):
                table = np.take(table, 0, axis=axis)
                kept.pop(axis)
        if len(kept) == len(self.inds):
            return self if name is None else self.rename({}, name=name)
        return Factor.unchecked(np.array(table), kept, self.children, name or self.name, self.domains)

    def product(self, *others: "Factor", name: str | None = None) -> "Factor":
        """The product of this factor and ``others`` over the union of their indices.

        Conditional factors with disjoint children whose child-parent links
        form no cycle multiply into one conditional over all their children
        (``P(x|y) P(y|z) = P(x,y|z)``); with any utility factor the product is
        a utility factor.

        Examples
        --------
        >>> a = Factor([0.25, 0.75], ["y"], children=["y"])
        >>> b = Factor([[1.0, 0.0], [0.5, 0.5]], ["y", "x"], children=["x"])
        >>> p = a.product(b)
        >>> p.inds, p.children, p.data.tolist()
        (('y', 'x'), ('y', 'x'), [[0.25, 0.0], [0.375, 0.375]])
        """
        factors = (self, *others)
        sizes: dict = {}
        for f in factors:
            for ind, n in zip(f.inds, f.shape):
                if sizes.setdefault(ind, n) != n:
                    raise FactorError(f"product of {', '.join(g.name for g in factors)}: index {ind!r} has length "
                                      f"{sizes[ind]} in one factor and {n} in {f.name}")
        inds = tuple(dict.fromkeys(i for f in factors for i in f.inds))
        check_memory(8 * math.prod(sizes[i] for i in inds), f"the product of {', '.join(f.name for f in factors)} "
                     f"(over {len(inds)} indices: {' x '.join(str(sizes[i]) for i in inds)})",
                     "multiply factors over fewer variables")
        children = None
        if all(f.children is not None for f in factors):
            children = tuple(c for f in factors for c in f.children)
            if len(set(children)) != len(children):
                raise FactorError(f"product of {', '.join(f.name for f in factors)}: a child is defined twice")
            _check_no_cycle(factors)
        symbols = {i: oe.get_symbol(k) for k, i in enumerate(inds)}
        equation = ",".join("".join(symbols[i] for i in f.inds) for f in factors) + "->" + "".join(
            symbols[i] for i in inds)
        with np.errstate(over="ignore"):
            data = oe.contract(equation, *[f.data for f in factors], optimize="greedy")
        _finite(data, f"the product of {', '.join(f.name for f in factors)}")
        domains = {}
        for f in factors:
            domains.update(f.domains)
        return Factor.unchecked(np.asarray(data, dtype=float), inds, children,
                                name or "*".join(f.name for f in factors), domains)

    def aligned(self, target: Iterable[str]) -> np.ndarray:
        """The table as a view broadcastable over the axes ``target`` (a
        superset of this factor's indices, in any order).

        Examples
        --------
        >>> f = Factor([1.0, 2.0], ["a"])
        >>> f.aligned(["s", "a"]).shape
        (1, 2)
        """
        return align(self.data, self.inds, target)

    def __repr__(self) -> str:
        return f"Factor({self.name}, inds={self.inds}, shape={self.shape})"


def _finite(data, what: str) -> None:
    """A :class:`FactorError` where ``data`` holds what is not a finite number (an overflow)."""
    if not np.all(np.isfinite(data)):
        raise FactorError(f"{what} overflows: entries beyond the largest float")


def align(array: np.ndarray, inds, target) -> np.ndarray:
    """Broadcastable view of ``array`` (axes ``inds``) on the axes ``target``.

    Examples
    --------
    >>> align(np.arange(6.0).reshape(2, 3), ["a", "b"], ["b", "c", "a"]).shape
    (3, 1, 2)
    """
    inds, target = tuple(inds), tuple(target)
    missing = [i for i in inds if i not in target]
    if missing:
        raise ValueError(f"indices {missing} are not among the target axes {target}")
    moved = np.transpose(array, [inds.index(i) for i in target if i in inds])
    return moved.reshape([array.shape[inds.index(i)] if i in inds else 1 for i in target])


def _check_no_cycle(factors) -> None:
    """Refuse a product of conditionals whose child -> parent links form a cycle."""
    g = nx.DiGraph()
    for f in factors:
        for c in f.children:
            for p in f.parents:
                g.add_edge(p, c)
    try:
        cycle = nx.find_cycle(g)
    except nx.NetworkXNoCycle:
        return
    raise FactorError("product of " + ", ".join(f.name for f in factors) + ": cyclic conditionals "
                      + " -> ".join(u for u, _ in cycle))
