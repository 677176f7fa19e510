"""What determines a solve's result, and how it is run: the single source of defaults and checks.

:class:`Settings` holds everything that determines the result (controller
sizes, restarts, seed, iteration cap, tolerance, floor, engine, discount);
:class:`Execution` how it is run (workers, scheduler, checkpoints), which
never changes the result.  ``dp.solve``, the command line and checkpoints
all build them here, so each default and each range check exists once.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np

from ..inference.plan import METHODS
from .accelerate import ACCELERATORS


#: The algorithms a solve runs per restart (see :class:`Settings`).
ALGORITHMS = ("em", "improve", "pipeline")

#: The restarts of a solve given a time limit and no number of restarts: as many as the time allows.
TIME_LIMIT_RESTARTS = 10_000


class SettingsError(ValueError):
    """A solver setting is out of range; the message names it and the valid range."""


def _int(name: str, value, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise SettingsError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise SettingsError(f"{name} must be >= {minimum}, got {value}")
    return value


def _real(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise SettingsError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise SettingsError(f"{name} must be finite, got {value}")
    return value


def check_nodes(nodes):
    """Controller sizes: a positive integer for every agent, or one per agent.

    Examples
    --------
    >>> check_nodes(3), check_nodes([2, 3])
    (3, (2, 3))
    >>> check_nodes(2.5)
    Traceback (most recent call last):
    ...
    decpomdp.em.settings.SettingsError: nodes must be an integer, got 2.5
    """
    if isinstance(nodes, (list, tuple, np.ndarray)):
        if len(nodes) == 0:
            raise SettingsError("nodes: an empty list of controller sizes")
        return tuple(_int("nodes", n, 1) for n in nodes)
    return _int("nodes", nodes, 1)


def check_cluster_names(clusters):
    """The factored engine's clusters as ``None``, ``"joint"`` or a tuple of tuples of names
    (their names are checked against a model when the engine is planned).

    Examples
    --------
    >>> check_cluster_names([["h1", "1"], ["h2"]])
    (('h1', '1'), ('h2',))
    >>> check_cluster_names([["h1"], []])
    Traceback (most recent call last):
    ...
    decpomdp.em.settings.SettingsError: clusters: cluster 2 is empty
    """
    if clusters is None or clusters == "joint":
        return clusters
    if isinstance(clusters, str) or not isinstance(clusters, (list, tuple)):
        raise SettingsError(f"clusters must be None, 'joint' or a list of lists of names, got {clusters!r}")
    out = []
    for k, cluster in enumerate(clusters, start=1):
        if isinstance(cluster, str) or not isinstance(cluster, (list, tuple)):
            raise SettingsError(f"clusters: cluster {k} must be a list of names, got {cluster!r}")
        if not cluster:
            raise SettingsError(f"clusters: cluster {k} is empty")
        bad = [n for n in cluster if not isinstance(n, str)]
        if bad:
            raise SettingsError(f"clusters: cluster {k} holds {bad[0]!r}, not a name")
        out.append(tuple(cluster))
    if not out:
        raise SettingsError("clusters: an empty list (None gives the default clusters)")
    return tuple(out)


@dataclass(frozen=True)
class Settings:
    """What determines a solve's result (checked when built; a checkpoint stores them).

    Parameters
    ----------
    nodes : int or tuple of int
        Controller nodes per agent (one size for all, or one per agent), >= 1.
    restarts : int
        Random starting policies, >= 1.
    seed : int or None
        Restart ``k`` draws its start from the ``k``-th child of
        ``numpy.random.SeedSequence(seed)``; ``None`` draws fresh entropy
        (:meth:`resolved` records it).
    max_iter : int
        Iterations per restart, >= 0.
    tol : float
        Relative likelihood change that ends a run (negative: never).
    floor : float
        In [0, 1): mixes every distribution with the uniform one,
        ``(p + floor) / (1 + k floor)``, so zeros can come back; 0 is off.
    method : str
        The engine (``"auto"`` or a name, see :func:`decpomdp.inference.plan`).
    discount : float or None
        Overrides the model's discount; in (0, 1).
    algorithm : str
        ``"em"``: EM alone (the paper's algorithm, accelerated as
        ``accelerate`` says); ``"improve"``: each restart's EM result is then
        polished by deterministic improvement sweeps (:mod:`decpomdp.em.improve`),
        never to a lower value; ``"pipeline"``: the restarts take turns among
        MBDP periodic starts, Mealy, open-loop and random Moore starts, each
        with EM and sweeps where they are cheap (:mod:`decpomdp.em.pipeline`);
        the default, as it reached every two-agent target of
        ``benchmarks/results/quality.md`` that plain EM missed.
    accelerate : str
        The accelerator of the EM map (:mod:`decpomdp.em.accelerate`):
        ``"squarem"`` (10-30 times fewer E-steps to the same likelihood on
        the benchmarks, ``benchmarks/results/convergence.md``) or ``"none"``,
        the paper's plain EM.
    clusters : None, "joint" or tuple of tuple of str
        The factored engine's clusters where the plan takes it (models too
        large for the exact engines, or ``method="factored"``): ``None`` for
        one per state variable with the nodes of the agents acting on it
        (:func:`decpomdp.inference.factored.check_clusters`; names are checked
        against the model when the engine is planned).
    episodes : int
        Monte Carlo episodes that estimate the best policy's value, >= 0,
        where the reported value is an approximation (the factored engine's);
        0: none.  Exact values are never simulated.

    Examples
    --------
    >>> Settings(nodes=2, restarts=3).max_iter
    5000
    >>> Settings(floor=-0.5)
    Traceback (most recent call last):
    ...
    decpomdp.em.settings.SettingsError: floor must be in [0, 1), got -0.5
    >>> Settings.from_dict(Settings(nodes=(2, 3)).to_dict()).nodes
    (2, 3)
    """

    nodes: object = 3
    restarts: int = 10
    seed: object = 0
    max_iter: int = 5000
    tol: float = 1e-8
    floor: float = 0.0
    method: str = "auto"
    discount: object = None
    accelerate: str = "squarem"
    algorithm: str = "pipeline"
    clusters: object = None
    episodes: int = 20000

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "clusters", check_cluster_names(self.clusters))
        set_(self, "episodes", _int("episodes", self.episodes, 0))
        set_(self, "nodes", check_nodes(self.nodes))
        set_(self, "restarts", _int("restarts", self.restarts, 1))
        if self.seed is not None:
            set_(self, "seed", _int("seed", self.seed, 0))
        set_(self, "max_iter", _int("max_iter", self.max_iter, 0))
        set_(self, "tol", _real("tol", self.tol))
        floor = _real("floor", self.floor)
        if not 0.0 <= floor < 1.0:
            raise SettingsError(f"floor must be in [0, 1), got {floor}")
        set_(self, "floor", floor)
        if self.method not in METHODS:
            raise SettingsError(f"method must be one of {', '.join(repr(m) for m in METHODS)}, got {self.method!r}")
        if self.algorithm not in ALGORITHMS:
            raise SettingsError(f"algorithm must be one of {', '.join(repr(a) for a in ALGORITHMS)}, "
                                f"got {self.algorithm!r}")
        if self.accelerate not in ACCELERATORS:
            raise SettingsError(f"accelerate must be one of {', '.join(repr(a) for a in ACCELERATORS)}, "
                                f"got {self.accelerate!r}")
        if self.discount is not None:
            gamma = _real("discount", self.discount)
            if not 0.0 < gamma < 1.0:
                raise SettingsError(f"discount must be in (0, 1), got {gamma}")
            set_(self, "discount", gamma)

    @classmethod
    def fields(cls) -> tuple:
        """The settings' names."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def default(cls, name: str):
        """The default of setting ``name``."""
        return next(f.default for f in dataclasses.fields(cls) if f.name == name)

    def replace(self, **changes) -> "Settings":
        """A copy with some settings changed (checked again)."""
        return dataclasses.replace(self, **changes)

    def resolved(self, model) -> "Settings":
        """With the seed drawn (when ``None``) and the discount made explicit (the model's)."""
        seed = int(np.random.SeedSequence().entropy) if self.seed is None else self.seed
        discount = model.discount if self.discount is None else self.discount
        return self.replace(seed=seed, discount=discount)

    def to_dict(self) -> dict:
        doc = dataclasses.asdict(self)
        doc["nodes"] = self.nodes if isinstance(self.nodes, int) else list(self.nodes)
        if isinstance(self.clusters, tuple):
            doc["clusters"] = [list(c) for c in self.clusters]
        return doc

    @classmethod
    def from_dict(cls, doc) -> "Settings":
        """Settings back from :meth:`to_dict` (checked; unknown keys refused)."""
        if not isinstance(doc, dict):
            raise SettingsError(f"settings must be an object, got {type(doc).__name__}")
        unknown = sorted(set(doc) - set(cls.fields()))
        if unknown:
            raise SettingsError(f"unknown settings {unknown}; known: {list(cls.fields())}")
        # Files written before accelerated EM existed ran plain EM alone (and
        # before the factored engine, no value was simulated).
        return cls(**{"accelerate": "none", "algorithm": "em", "episodes": 0, **doc})

    def differences(self, other: "Settings") -> list:
        """``[(name, mine, other's)]`` for every setting that differs."""
        a, b = self.to_dict(), other.to_dict()
        return [(k, a[k], b[k]) for k in a if a[k] != b[k]]


@dataclass(frozen=True)
class Execution:
    """How a solve is run; never changes its result.

    Parameters
    ----------
    workers : int
        Local processes for the restarts (1: sequentially, here).
    scheduler : str or distributed.Client or None
        A Dask distributed cluster to run the restarts on.
    checkpoint : path, Checkpointer or None
        Where to save the solve's state.
    checkpoint_every : int
        Iterations between checkpoints, >= 1 (sequential solves; with
        workers the checkpoint is written as restarts finish).
    time_limit : float or None
        Seconds for the whole solve: at the limit every run stops at its
        next step and no restart begins; the best policy so far is the result.

    Examples
    --------
    >>> Execution(workers=0)
    Traceback (most recent call last):
    ...
    decpomdp.em.settings.SettingsError: workers must be >= 1, got 0
    """

    workers: int = 1
    scheduler: object = None
    checkpoint: object = None
    checkpoint_every: int = 100
    time_limit: object = None

    def __post_init__(self):
        object.__setattr__(self, "workers", _int("workers", self.workers, 1))
        object.__setattr__(self, "checkpoint_every", _int("checkpoint_every", self.checkpoint_every, 1))
        if self.time_limit is not None:
            limit = _real("time_limit", self.time_limit)
            if limit <= 0:
                raise SettingsError(f"time_limit must be > 0 seconds, got {limit}")
            object.__setattr__(self, "time_limit", limit)

    @property
    def parallel(self) -> bool:
        return self.workers > 1 or self.scheduler is not None
