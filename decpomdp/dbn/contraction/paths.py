"""Contraction paths: the order in which a contraction's operands are combined, pair by pair.

A path is planned once per contraction (:class:`~decpomdp.dbn.contraction.executor.ContractionTree`
asks opt_einsum for it with one of these optimisers) and then executed at
every call.  The optimisers are our own because opt_einsum's break ties by
set order, which depends on the process's string-hash seed: another process
(a spawned worker, a resumed run) could plan, and round, differently.
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np
import opt_einsum as oe

#: Planning optimisers, chosen explicitly by operand count: up to
#: ``DP_MAX_OPERANDS`` the optimal path (:class:`RepeatableOptimal`, dynamic
#: programming over subsets, ``O(3^n)`` work), above that :class:`RepeatableGreedy`.
DP_MAX_OPERANDS = 10


def _masks(inputs, output, size_dict):
    """Index sets as bit masks (indices in sorted order) and a log-size function."""
    names = sorted({i for term in inputs for i in term} | set(output))
    bit = {name: 1 << k for k, name in enumerate(names)}
    logs = [math.log(size_dict[name]) for name in names]

    def mask(term):
        m = 0
        for i in term:
            m |= bit[i]
        return m

    known: dict = {}  # a path search asks for the same few masks again and again

    def log_size(m):
        total = known.get(m)
        if total is not None:
            return total
        total, k, rest = 0.0, 0, m
        while rest:
            if rest & 1:
                total += logs[k]
            rest >>= 1
            k += 1
        known[m] = total
        return total

    return [mask(t) for t in inputs], mask(output), log_size


class RepeatableOptimal(oe.paths.PathOptimizer):
    """The contraction path of least cost, by dynamic programming over subsets of operands.

    The cost of a path is opt_einsum's flop count summed over its pairwise
    steps (the step's index space, twice when it sums an index), and, like
    opt_einsum's ``"dp"``, outer products are only taken where no pair shares
    an index.  Subsets are visited in a fixed order and ties go to the first
    split found, so the path is the same in every process.  ``O(3^n)`` work:
    for at most :data:`DP_MAX_OPERANDS` operands.

    Examples
    --------
    >>> import opt_einsum as oe
    >>> path, info = oe.contract_path("ab,bc,cd->ad", (10, 2), (2, 10), (10, 2), shapes=True,
    ...                               optimize=RepeatableOptimal())
    >>> path  # (ab)(bc) would build a 10 x 10 table; bc with cd first keeps it 2 x 2
    [(1, 2), (0, 1)]
    """

    def __call__(self, inputs, output, size_dict, memory_limit=None):
        n = len(inputs)
        if n == 1:
            return [(0,)]
        masks, out, log_size = _masks(inputs, output, size_dict)
        full = (1 << n) - 1
        union = [0] * (1 << n)
        for S in range(1, 1 << n):
            low = S & -S
            union[S] = union[S ^ low] | masks[low.bit_length() - 1]
        # What a contracted subset keeps: indices the rest or the output still needs.
        kept = [union[S] & (out | union[full ^ S]) for S in range(1 << n)]
        cost = [0.0] * (1 << n)
        split = [0] * (1 << n)
        for S in sorted(range(1, 1 << n), key=lambda m: (bin(m).count("1"), m)):
            if S & (S - 1) == 0:
                continue
            low = S & -S
            best, choice = math.inf, 0
            outer = math.inf, 0  # the best split with an outer product, if nothing else joins S
            T = (S - 1) & S
            while T:
                if T & low:
                    R = S ^ T
                    a, b = kept[T], kept[R]
                    # opt_einsum's flop count: the step's index space, twice when it sums an index.
                    step = math.exp(log_size(a | b)) * (2 if (a | b) & ~kept[S] else 1)
                    c = cost[T] + cost[R] + step
                    if a & b:
                        if c < best:
                            best, choice = c, T
                    elif c < outer[0]:
                        outer = c, T
                T = (T - 1) & S
            if choice == 0:
                best, choice = outer
            cost[S], split[S] = best, choice
        # The tree as steps in post-order, then as positions in opt_einsum's shrinking list.
        order = []

        def visit(S):
            if S & (S - 1) == 0:
                return S
            T = split[S]
            visit(T)
            visit(S ^ T)
            order.append((T, S ^ T, S))
            return S

        visit(full)
        live = [1 << k for k in range(n)]
        path = []
        for a, b, s in order:
            i, j = sorted((live.index(a), live.index(b)))
            path.append((i, j))
            live = [m for k, m in enumerate(live) if k not in (i, j)] + [s]
        return path


class RepeatableGreedy(oe.paths.PathOptimizer):
    """Randomised greedy contraction paths that are the same in every process.

    Trial 0 is the greedy path (at each step, the pair of operands sharing an
    index whose contraction removes the most memory: ``size(result) - size(a)
    - size(b)``, smallest first, ties to the lowest positions); trials ``1 ..
    trials - 1`` perturb those costs with noise from ``numpy.random.default_rng(trial)``.
    The path of least total cost (index-space entries summed over the steps)
    wins.  Index sets are bit masks over the indices in sorted order, so no
    step depends on string hashing.

    Parameters
    ----------
    trials : int
    noise : float
        Relative standard deviation of the perturbation.

    Examples
    --------
    >>> import opt_einsum as oe
    >>> path, info = oe.contract_path("ab,bc,cd,de->ae", (2, 3), (3, 4), (4, 5), (5, 2), shapes=True,
    ...                               optimize=RepeatableGreedy())
    >>> len(path)
    3
    """

    def __init__(self, trials: int = 32, noise: float = 0.3):
        self.trials, self.noise = int(trials), float(noise)

    def __call__(self, inputs, output, size_dict, memory_limit=None):
        terms, out, log_size = _masks(inputs, output, size_dict)
        known: dict = {}

        def size(m):  # exp(log_size): the same float every time, computed once per mask
            value = known.get(m)
            if value is None:
                value = known[m] = math.exp(log_size(m))
            return value

        best, best_cost = None, math.inf
        for trial in range(max(self.trials, 1)):
            rng = None if trial == 0 else np.random.default_rng(trial)
            path, cost = self._trial(list(terms), out, size, rng)
            if cost < best_cost:
                best, best_cost = path, cost
        return best

    def _trial(self, live, out, size, rng):
        path, total = [], 0.0
        noise = self.noise
        normals, used = [], 0  # the generator's draws in batches: the same sequence as one by one
        while len(live) > 1:
            # Bits held by at least two and three operands: an index of the
            # pair is still needed if another operand holds it (or the output).
            seen = twice = thrice = 0
            for m in live:
                thrice |= twice & m
                twice |= seen & m
                seen |= m
            sizes = [size(m) for m in live]
            n = len(live)
            choice, choice_cost = None, math.inf
            for i in range(n):
                a, size_a = live[i], sizes[i]
                # The first pair is costed whatever it shares, after it only pairs sharing an index.
                partners = range(1, n) if i == 0 and not a & live[1] else [j for j in range(i + 1, n) if a & live[j]]
                for j in partners:
                    b = live[j]
                    if not a & b and choice is not None:
                        continue
                    keep = (a & b & thrice) | ((a ^ b) & twice) | ((a | b) & out)
                    cost = size(keep) - size_a - sizes[j]
                    if rng is not None:
                        if used == len(normals):
                            normals, used = rng.standard_normal(256).tolist(), 0
                        cost += abs(cost) * noise * normals[used]
                        used += 1
                    if cost < choice_cost:
                        choice, choice_cost = (i, j, keep), cost
            i, j, keep = choice
            total += size(live[i] | live[j])
            path.append((i, j))
            live = [m for k, m in enumerate(live) if k not in (i, j)] + [keep]
        return path, total


def choose_optimizer(n_operands: int):
    """The path optimiser used for a contraction of ``n_operands`` operands.

    Examples
    --------
    >>> type(choose_optimizer(5)).__name__, type(choose_optimizer(18)).__name__
    ('RepeatableOptimal', 'RepeatableGreedy')
    """
    return RepeatableOptimal() if n_operands <= DP_MAX_OPERANDS else RepeatableGreedy()


class SymbolMap:
    """Our own map from variable index names to einsum symbols.

    Examples
    --------
    >>> m = SymbolMap()
    >>> m.term(["s", "a0", "s'"]), m.term(["s'"])
    ('abc', 'c')
    """

    def __init__(self):
        self._symbols: dict = {}

    def __getitem__(self, name: str) -> str:
        if name not in self._symbols:
            self._symbols[name] = oe.get_symbol(len(self._symbols))
        return self._symbols[name]

    def term(self, inds: Iterable[str]) -> str:
        return "".join(self[i] for i in inds)
