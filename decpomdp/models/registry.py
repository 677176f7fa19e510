"""Built-in models by name, and model specs: ``"dectiger:3"``, ``"sensors-5P"``, a file path.

A spec is a built-in name, optionally followed by ``:K`` where the built-in
has a size (agents, sensors, grid side: each built-in says which), or the
path of a model file.  The command line resolves its MODEL argument here.

A sized built-in is estimated before it is built (:attr:`Builtin.memory`, the
builder's peak allocation as a function of ``K``, measured and rounded up)
and refused above the memory limit (:func:`decpomdp.files.check_memory`), so
``meeting:10`` or ``dectiger:1000000000`` fail at once with the estimate.
"""

from __future__ import annotations

import errno
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np


from .builtins import (LAYOUTS, broadcast_channel, chain, dectiger, firefighting, grid, layout, meeting_grid,
                       random_coupled, random_layout, random_ndpomdp, recycling_robots, recycling_team, sensor_network)
from .io import load
from .model import DecPOMDP, ModelError
from ..files import ResourceError, check_memory
from ..lazy import lazy_module

nx = lazy_module("networkx")


@dataclass(frozen=True)
class Builtin:
    """A built-in model.

    Attributes
    ----------
    name : str            the spec's name part
    build : callable      ``build()`` for a fixed model, ``build(K)`` for a sized one
    summary : str         one line for ``decpomdp info --list``
    size : str or None    what ``K`` in ``name:K`` counts (``None``: the model has no size)
    default : int or None ``K`` when the spec gives none
    minimum : int         smallest ``K`` accepted
    memory : callable or None  ``memory(K)``: bytes the build allocates at most (an estimate)
    axes : callable or None    ``axes(K)``: the most axes one of its tables has
    family : bool         whether ``K`` counts the agents and the models of every ``K`` cast their
                          agents in the same roles, in order along the model (the first and the
                          last at the ends): what :func:`family_member` and the ``transfer``
                          planner rely on
    """

    name: str
    build: Callable
    summary: str
    size: str | None = None
    default: int | None = None
    minimum: int = 1
    memory: Callable | None = None
    axes: Callable | None = None
    family: bool = False

    def __call__(self, size: int | None = None) -> DecPOMDP:
        if self.size is None:
            if size is not None:
                raise ModelError(f"built-in model {self.name!r} has no size; use {self.name!r} without ':{size}'")
            return self.build()
        k = self.default if size is None else size
        if k < self.minimum:
            raise ModelError(f"built-in model {self.name!r}: {self.size} must be >= {self.minimum}, got {k}")
        self.check(k)
        return self.build(k)

    def check(self, k: int) -> None:
        """Refuse, before building it, the model of size ``k`` whose tables numpy cannot hold
        (:class:`ModelError`) or whose build would pass the memory limit
        (:class:`~decpomdp.files.ResourceError`).

        Examples
        --------
        >>> BUILTINS["meeting"].check(10)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        decpomdp.files.ResourceError: the built-in model meeting:10 (the grid side 10) would need about 55.9 GiB, ...; use a smaller grid side (meeting:K)
        """
        smaller = f"use a smaller {self.size.removeprefix('the ')} ({self.name}:K)"
        if self.axes is not None and self.axes(k) > MAX_AXES:
            raise ModelError(f"built-in model {self.name}:{k}: {self.size} {k} needs tables of {self.axes(k):,} "
                             f"axes; numpy arrays have at most {MAX_AXES}: {smaller}")
        if self.memory is not None:
            check_memory(self.memory(k), f"the built-in model {self.name}:{k} ({self.size} {k:,})", smaller)


def _max_axes() -> int:
    """The most axes a numpy array may have (32 before numpy 2, 64 from it)."""
    try:
        np.empty((1,) * 64)
    except ValueError:
        return 32
    return 64


#: The most axes a numpy array may have.
MAX_AXES = _max_axes()

# Peak bytes of the builders (tracemalloc), rounded up: dense tables for Dec-Tiger (3^K joint
# actions) and meeting (|S|^2 = K^8 entries per joint action); the factored families hold
# about K^2 bytes of Python objects (each factor's variables), plus per agent.
_TIGER = lambda k: 600 * 3 ** k  # noqa: E731
_MEETING = lambda k: 600 * k ** 8  # noqa: E731
_QUADRATIC = lambda k: 500 * k * k + 20_000 * k  # noqa: E731


def _sensor_layout(key: str) -> Builtin:
    source = LAYOUTS[key]["source"].split(" (")[0]
    return Builtin(f"sensors-{key}", lambda: sensor_network(layout(key), name=f"sensors-{key}"),
                   f"Sensor-network target tracking on the {key} layout ({source}).")


_ENTRIES = [
    Builtin("dectiger", lambda k: dectiger(k), "Dec-Tiger with K agents (dectiger:K, default 2: the published one).",
            "the number of agents", 2, memory=_TIGER, axes=lambda k: k + 2, family=True),
    Builtin("broadcast", broadcast_channel, "The two-agent broadcast channel problem (4 states)."),
    Builtin("recycling", recycling_robots, "The two-robot recycling problem (4 states)."),
    Builtin("meeting", lambda k: meeting_grid(k), "Two robots meeting on a K x K grid (meeting:K, default 2).",
            "the grid side", 2, 2, memory=_MEETING),
    Builtin("firefighting", lambda k: firefighting(k),
            "Fire fighting: K agents between K + 1 houses (firefighting:K, default 2).", "the number of agents", 2,
            memory=_QUADRATIC, family=True),
    *[_sensor_layout(key) for key in LAYOUTS],
    Builtin("sensors-chain", lambda k: sensor_network(chain(k)),
            "Sensor-network target tracking on a chain of K sensors (sensors-chain:K, default 4).",
            "the number of sensors", 4, 2, memory=lambda k: 10_000 * k, family=True),
    Builtin("sensors-grid", lambda k: sensor_network(grid(k)),
            "Sensor-network target tracking on a K x K grid of sensors (sensors-grid:K, default 2).",
            "the grid side", 2, 2, memory=lambda k: 20_000 * k * k),
    Builtin("sensors-random", lambda k: sensor_network(random_layout(k, seed=0)),
            "Sensor-network target tracking on a random connected graph of K sensors (sensors-random:K, seed 0).",
            "the number of sensors", 6, 2, memory=_QUADRATIC),
    Builtin("random-ndpomdp", lambda k: random_ndpomdp(nx.path_graph(k), seed=0),
            "Random ND-POMDP on a chain of K agents, seed 0 (random-ndpomdp:K, default 3).",
            "the number of agents", 3, 2, memory=_QUADRATIC),
    Builtin("recycling-team", lambda k: recycling_team(k),
            "K recycling robots on a line, coupled by crowding, a shared charger and rescues "
            "(recycling-team:K, default 3).", "the number of robots", 3, 2, memory=_QUADRATIC, family=True),
    Builtin("random-coupled", lambda k: random_coupled(nx.path_graph(k), seed=0),
            "Random factored model on a chain of K agents, local states coupled to the neighbours', seed 0 "
            "(random-coupled:K, default 3).", "the number of agents", 3, 2, memory=_QUADRATIC),
]

#: Built-in models by name.
BUILTINS = {entry.name: entry for entry in _ENTRIES}


def names() -> list:
    """The built-in models' names, sorted.

    Examples
    --------
    >>> "dectiger" in names() and "sensors-5P" in names()
    True
    """
    return sorted(BUILTINS)


def _signature(model) -> tuple:
    """What identifies a model among a family's members: its name, its state variables and its
    agents' names and alphabets."""
    return (model.name, tuple((v.name, tuple(v.labels)) for v in model.states),
            tuple((a.name, tuple(a.action.labels), tuple(a.observation.labels)) for a in model.agents))


def family_of(model) -> "Builtin | None":
    """The built-in family (:attr:`Builtin.family`) whose member with ``model.n_agents`` agents
    ``model`` is, by its name, state variables and agents' alphabets (whatever its discount);
    None where there is none (a model of a file, a built-in without a family).

    Examples
    --------
    >>> family_of(get("firefighting:10")).name, family_of(get("broadcast"))
    ('firefighting', None)
    """
    for entry in BUILTINS.values():
        # A family's models are named after it (tested): only those are built and compared.
        if not entry.family or model.n_agents < entry.minimum or not model.name.startswith(entry.name):
            continue
        try:
            entry.check(model.n_agents)
        except (ModelError, ResourceError):  # too large to build: not a member that was built
            continue
        member = entry.build(model.n_agents)
        if _signature(member) == _signature(model):
            return entry
    return None


def family_member(model, agents: int) -> DecPOMDP | None:
    """The member with ``agents`` agents of ``model``'s built-in family (:func:`family_of`), at
    ``model``'s discount; None where ``model`` has no family or the family has no such member.

    Examples
    --------
    >>> family_member(get("firefighting:10"), 4).name
    'firefighting-4-5-3'
    >>> family_member(get("dectiger:3"), 2).n_agents, family_member(get("broadcast"), 3)
    (2, None)
    """
    entry = family_of(model)
    if entry is None or agents < entry.minimum:
        return None
    member = entry(agents)
    return member if member.discount == model.discount else member.with_discount(model.discount)


def _unknown(spec: str) -> ModelError:
    return ModelError(f"{spec}: neither a built-in model ({', '.join(names())}) nor an existing file")


def get(spec, discount: float | None = None, **load_options) -> DecPOMDP:
    """The model a spec names: a built-in (``"dectiger"``, ``"dectiger:3"``) or a model file.

    Parameters
    ----------
    spec : str or Path
        A built-in name, ``name:K`` for a built-in with a size (see
        :data:`BUILTINS`), or the path of a ``.dpomdp``, ``.dpomdp.gz`` or
        ``.ndpomdp`` file.  An existing file wins over a built-in name.
    discount : float, optional
        Overrides the model's discount.
    **load_options
        Passed to :func:`decpomdp.load` for a file.

    Raises
    ------
    ModelError
        An unknown name, a size given to a model without one, or a size
        that is not an integer in range.

    Examples
    --------
    >>> get("dectiger:3").n_agents
    3
    >>> get("broadcast:3")
    Traceback (most recent call last):
    ...
    decpomdp.models.model.ModelError: built-in model 'broadcast' has no size; use 'broadcast' without ':3'
    """
    if not isinstance(spec, (str, os.PathLike)):
        raise ModelError(f"a model spec is a built-in name or a file path, got {type(spec).__name__} {spec!r}")
    text = str(spec) if isinstance(spec, str) else os.fspath(spec)
    if not text.strip():
        raise ModelError("an empty model spec: give a built-in name (decpomdp info --list) or a model file")
    path = Path(text)
    if path.is_symlink() and not path.exists():
        try:
            os.stat(path)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise ModelError(f"{text}: a symbolic link that loops (it never reaches a file)") from None
        raise ModelError(f"{text}: a symbolic link to {os.readlink(path)}, which does not exist")
    if path.is_dir():
        raise ModelError(f"{text}: is a directory, not a model file")
    if path.exists():
        return load(path, discount=discount, **load_options)
    name, colon, arg = text.partition(":")
    entry = BUILTINS.get(name)
    if entry is None:
        raise _unknown(text)
    if load_options:
        raise ModelError(f"{text}: loader options {sorted(load_options)} apply to model files only")
    size = None
    if colon:
        try:
            size = int(arg)
        except ValueError:
            raise ModelError(f"{text}: the size after ':' must be an integer"
                             + (f" ({entry.size})" if entry.size else "") + f", got {arg!r}") from None
    model = entry(size)
    return model if discount is None else model.with_discount(discount)
