"""Two-slice dynamic Bayesian networks built from named factors."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping


from .factors import Factor
from .variables import Variable, base_name, is_next, next_name
from ..lazy import lazy_module

nx = lazy_module("networkx")


class NetworkError(ValueError):
    """The structure of a two-slice network is invalid; the message says where."""


@dataclass(frozen=True)
class TwoSliceDBN:
    """A two-slice DBN: prior factors for t = 0 and transition factors t -> t+1.

    Parameters
    ----------
    variables : mapping of str to Variable
        Every variable by name.
    prior : list of Factor
        Conditional factors over current-slice names defining the chance
        variables at t = 0.
    transition : list of Factor
        Conditional factors whose children are next-slice names; parents may be
        current-slice or next-slice names.
    decisions : iterable of str
        Variables set by the agents' policies (actions); they are parents only.

    Examples
    --------
    >>> from decpomdp.dbn import Variable, Factor
    >>> s, a = Variable("s", 2), Variable("a", 2)
    >>> net = TwoSliceDBN({"s": s, "a": a},
    ...     prior=[Factor([0.5, 0.5], ["s"], children=["s"])],
    ...     transition=[Factor([[[1, 0], [0, 1]], [[0, 1], [1, 0]]], ["a", "s", "s'"], children=["s'"])],
    ...     decisions=["a"])
    >>> sorted(net.graph().edges())
    [('a', "s'"), ('s', "s'")]
    """

    variables: Mapping[str, Variable]
    prior: tuple
    transition: tuple
    decisions: frozenset = field(default_factory=frozenset)

    def __init__(self, variables, prior: Iterable[Factor], transition: Iterable[Factor], decisions=()):
        object.__setattr__(self, "variables", dict(variables))
        object.__setattr__(self, "prior", tuple(prior))
        object.__setattr__(self, "transition", tuple(transition))
        object.__setattr__(self, "decisions", frozenset(decisions))
        check_network(self)

    @property
    def carried(self) -> tuple:
        """Variables defined at t = 0 and again at t + 1 (the Markov state)."""
        defined_prior = {c for f in self.prior for c in f.children}
        defined_next = {base_name(c) for f in self.transition for c in f.children}
        return tuple(v for v in self.variables if v in defined_prior and v in defined_next)

    def graph(self) -> nx.DiGraph:
        """The structure as a directed graph over index names (``"s"``, ``"s'"``).

        Edges go from each parent of a factor to each of its children and carry
        the factor's name as attribute ``factor``.
        """
        g = nx.DiGraph()
        for slice_name, factors in (("prior", self.prior), ("transition", self.transition)):
            for f in factors:
                for child in f.children:
                    g.add_node(child, slice=1 if is_next(child) else 0)
                    for parent in f.parents:
                        g.add_node(parent, slice=1 if is_next(parent) else 0)
                        g.add_edge(parent, child, factor=f.name, part=slice_name)
        return g


def check_network(net: TwoSliceDBN) -> None:
    """Validate a two-slice network; raise :class:`NetworkError` naming the problem.

    Checks that every index refers to a declared variable, that each chance
    variable is defined by exactly one factor per part, that decision
    variables are never children, that transition factors define next-slice
    variables only, and that each slice is acyclic.
    """
    variables = net.variables
    for part, factors in (("prior", net.prior), ("transition", net.transition)):
        defined: dict = {}
        for f in factors:
            if not f.is_conditional:
                raise NetworkError(f"{part} factor {f.name} is not conditional (no children marked)")
            for ind in f.inds:
                if base_name(ind) not in variables:
                    raise NetworkError(f"{part} factor {f.name}: index {ind!r} is not a declared variable")
                var = variables[base_name(ind)]
                if f.size_of(ind) != var.size:
                    raise NetworkError(
                        f"{part} factor {f.name}: axis {ind!r} has length {f.size_of(ind)}, "
                        f"variable {var.name!r} has {var.size} values"
                    )
            for child in f.children:
                if base_name(child) in net.decisions:
                    raise NetworkError(f"{part} factor {f.name}: decision variable {child!r} cannot be a child")
                if part == "prior" and is_next(child):
                    raise NetworkError(f"prior factor {f.name}: child {child!r} is a next-slice name")
                if part == "transition" and not is_next(child):
                    raise NetworkError(
                        f"transition factor {f.name}: child {child!r} must be a next-slice name "
                        f"({next_name(child)!r})"
                    )
                if child in defined:
                    raise NetworkError(
                        f"variable {child!r} is defined twice in the {part}: by {defined[child]} and by {f.name}"
                    )
                defined[child] = f.name
        if part == "prior":
            prior_defined = set(defined)
        else:
            next_defined = {base_name(c) for c in defined}
    for f in net.prior:
        for p in f.parents:
            if is_next(p):
                raise NetworkError(f"prior factor {f.name}: parent {p!r} is a next-slice name")
            if p not in prior_defined and p not in net.decisions:
                raise NetworkError(f"prior factor {f.name}: parent {p!r} is not defined at t = 0")
    for f in net.transition:
        for p in f.parents:
            if is_next(p):
                if base_name(p) not in next_defined:
                    raise NetworkError(f"transition factor {f.name}: parent {p!r} is not defined in the next slice")
            elif p not in prior_defined and p not in net.decisions:
                raise NetworkError(
                    f"transition factor {f.name}: parent {p!r} is neither a state variable defined at t = 0 "
                    f"nor a decision"
                )
    for v in prior_defined:
        if v not in next_defined:
            raise NetworkError(f"state variable {v!r} has an initial factor but no transition factor for {next_name(v)!r}")
    check_acyclic(net.prior, "prior")
    check_acyclic(net.transition, "transition")


def check_acyclic(factors: Iterable[Factor], part: str) -> None:
    """Raise :class:`NetworkError` naming a cycle among the children and their
    same-slice parents of ``factors``."""
    g = nx.DiGraph()
    for f in factors:
        for child in f.children:
            for parent in f.parents:
                if is_next(parent) == is_next(child):
                    g.add_edge(parent, child)
    try:
        cycle = nx.find_cycle(g)
    except nx.NetworkXNoCycle:
        return
    names = [u for u, _ in cycle] + [cycle[0][0]]
    raise NetworkError(f"cycle within a slice in the {part}: " + " -> ".join(names))
