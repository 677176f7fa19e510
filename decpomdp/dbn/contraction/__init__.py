"""Compile-once contraction plans over named indices.

Every message step, evaluation operator and expected count in this library is
a :class:`Contraction` (or, for expected counts, a :class:`Gradient`) whose
operands are named-index factors.  The contraction path is planned once, with
an explicit optimiser (:mod:`~decpomdp.dbn.contraction.paths`), when the
object is built; model factors that never change are constants, folded ahead
of time wherever the plan combines them.  Calling only executes the plan's
pairwise steps (:mod:`~decpomdp.dbn.contraction.executor`): each is a direct
``numpy.einsum`` with a precomputed equation or, for large matrix products,
``numpy.tensordot`` (BLAS).  opt_einsum's own expression object re-parses and
re-checks its steps on every call, which dominated EM on small models;
``engine="opt_einsum"`` keeps that expression as the reference the tests
compare with.  ``python benchmarks/contraction_choices.py`` measures the
executor against it and the thresholds the modules name.

Modules: :mod:`~decpomdp.dbn.contraction.paths` (the path optimisers),
:mod:`~decpomdp.dbn.contraction.executor` (pairwise steps, the planned tree,
constant folding), :mod:`~decpomdp.dbn.contraction.compiled` (the public
:class:`Contraction`, :class:`Gradient` and their references).
"""

from .compiled import Contraction, Gradient, leave_one_out, slot_for
from .executor import BLAS_MIN_SIZE, FOLD_LIMIT, ContractionTree, Slot, cheapest_tree, step_function
from .paths import DP_MAX_OPERANDS, RepeatableGreedy, RepeatableOptimal, SymbolMap, choose_optimizer

__all__ = [
    "BLAS_MIN_SIZE",
    "DP_MAX_OPERANDS",
    "FOLD_LIMIT",
    "Contraction",
    "ContractionTree",
    "Gradient",
    "RepeatableGreedy",
    "RepeatableOptimal",
    "Slot",
    "SymbolMap",
    "cheapest_tree",
    "choose_optimizer",
    "leave_one_out",
    "slot_for",
    "step_function",
]
