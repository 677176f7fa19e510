"""What determines a solve's result, and how it is run: the single source of defaults and checks.

:class:`Settings` holds everything that determines the result (controller
sizes, restarts, seed, the algorithm and EM's options,
:class:`~decpomdp.em.EMOptions`, whose defaults and checks it takes);
:class:`Execution` how it is run (workers, scheduler, checkpoints, time
limit), which never changes the result.  ``dp.solve``, the command line and
checkpoints all build them here, so each default and each range check
exists once.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..em.options import EMOptions, SettingsError, check_int, check_real
from .schedules import check_algorithm


#: The restarts of a solve given a time limit and no number of restarts: as many as the time allows.
TIME_LIMIT_RESTARTS = 10_000

#: Settings a resumed solve may change: they decide nothing its restarts compute (the episodes
#: of the final Monte Carlo estimate, whether the upper bounds are computed beside the value).
RESUME_FREE = ("episodes", "bounds")

_EM = EMOptions()

#: The settings files of earlier versions may lack, and what they meant: before accelerated EM
#: a solve ran plain EM alone; before the factored engine no value was simulated (nor clustered).
#: Before the upper bounds none were computed, but they decide nothing the restarts compute
#: (:data:`RESUME_FREE`): a resumed old checkpoint has them, as a new solve does.
_LEGACY = {"accelerate": "none", "algorithm": "em", "episodes": 0, "clusters": None, "bounds": True}


def check_nodes(nodes):
    """Controller sizes: a positive integer for every agent, or one per agent.

    Examples
    --------
    >>> check_nodes(3), check_nodes([2, 3])
    (3, (2, 3))
    >>> check_nodes(2.5)
    Traceback (most recent call last):
    ...
    decpomdp.em.options.SettingsError: nodes must be an integer, got 2.5
    """
    if isinstance(nodes, (list, tuple, np.ndarray)):
        if len(nodes) == 0:
            raise SettingsError("nodes: an empty list of controller sizes")
        return tuple(check_int("nodes", n, 1) for n in nodes)
    return check_int("nodes", nodes, 1)  # the agents' count is checked with the model (check_sizes)


def check_bool(name: str, value) -> bool:
    """``value`` as a bool, refused unless it is one (not 0 or 1, not a string, where ``"false"`` would be true).

    Examples
    --------
    >>> check_bool("bounds", False)
    False
    >>> check_bool("bounds", "no")
    Traceback (most recent call last):
    ...
    decpomdp.em.options.SettingsError: bounds must be True or False, got 'no'
    """
    if not isinstance(value, (bool, np.bool_)):
        raise SettingsError(f"{name} must be True or False, got {value!r}")
    return bool(value)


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
    max_iter, tol, floor, method, discount, accelerate, clusters
        EM's options (:class:`~decpomdp.em.EMOptions`, where each is
        explained); ``method`` and ``clusters`` choose the engine of every
        evaluation the solve makes.
    algorithm : str
        What runs each restart: a schedule or a planner by name
        (:func:`decpomdp.solver.algorithm_names`).  ``"em"``: EM alone (the
        paper's algorithm, accelerated as ``accelerate`` says); ``"improve"``:
        each restart's EM result then polished by deterministic improvement
        sweeps (:mod:`decpomdp.planners.improve`), never to a lower value;
        ``"pipeline"``: the restarts take turns among the planners of
        :mod:`decpomdp.solver.schedules` (MBDP periodic starts, Mealy,
        open-loop and random Moore starts, each with EM and sweeps where they
        are cheap), the default; any other registered planner
        (:func:`decpomdp.register_planner`) runs every restart.
    episodes : int
        Monte Carlo episodes that estimate the best policy's value, >= 0,
        where the reported value is an approximation (the factored engine's);
        0: none.  Exact values are never simulated.
    bounds : bool
        Compute upper bounds on the optimum beside the value
        (``SolveResult.bounds``, :class:`~decpomdp.solver.SolveResult`,
        :mod:`decpomdp.inference.bounds`), after the restarts, where the
        model's flat joint tables fit and within
        :data:`~decpomdp.solver.BOUNDS_WORK` products per iteration;
        they change nothing else.

    Examples
    --------
    >>> Settings(nodes=2, restarts=3).max_iter
    5000
    >>> Settings(floor=-0.5)
    Traceback (most recent call last):
    ...
    decpomdp.em.options.SettingsError: floor must be in [0, 1), got -0.5
    >>> Settings.from_dict(Settings(nodes=(2, 3)).to_dict()).nodes
    (2, 3)
    """

    nodes: object = 3
    restarts: int = 10
    seed: object = 0
    max_iter: int = _EM.max_iter
    tol: float = _EM.tol
    floor: float = _EM.floor
    method: str = _EM.method
    discount: object = _EM.discount
    accelerate: str = _EM.accelerate
    algorithm: str = "pipeline"
    clusters: object = _EM.clusters
    episodes: int = 20000
    bounds: bool = True

    def __post_init__(self):
        set_ = object.__setattr__
        em = EMOptions.of(self)  # EM's options: their checks live there
        for name in EMOptions.names():
            set_(self, name, getattr(em, name))
        set_(self, "episodes", check_int("episodes", self.episodes, 0))
        set_(self, "bounds", check_bool("bounds", self.bounds))
        set_(self, "nodes", check_nodes(self.nodes))
        set_(self, "restarts", check_int("restarts", self.restarts, 1))
        if self.seed is not None:
            set_(self, "seed", check_int("seed", self.seed, 0))
        set_(self, "algorithm", check_algorithm(self.algorithm))

    @classmethod
    def build(cls, time_limit: float | None = None, **fields) -> "Settings":
        """Settings from the fields given, where a time limit without a number of restarts
        means restarts until the time is up (:data:`TIME_LIMIT_RESTARTS` at most).

        Examples
        --------
        >>> Settings.build(time_limit=5).restarts, Settings.build().restarts
        (10000, 10)
        """
        if time_limit is not None and "restarts" not in fields:
            fields["restarts"] = TIME_LIMIT_RESTARTS
        return cls(**fields)

    @property
    def em(self) -> EMOptions:
        """EM's options."""
        return EMOptions.of(self)

    @property
    def engines(self):
        """The engine choice (``method``, ``clusters``) of every evaluation of the solve."""
        return self.em.engines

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
        missing = sorted(set(cls.fields()) - set(doc) - set(_LEGACY))
        if missing:
            raise SettingsError(f"missing settings {missing} (a file of this version names every setting but "
                                f"{', '.join(_LEGACY)}, which older files may lack)")
        return cls(**{**_LEGACY, **doc})

    def differences(self, other: "Settings", ignore=()) -> list:
        """``[(name, mine, other's)]`` for every setting that differs (but those in ``ignore``)."""
        a, b = self.to_dict(), other.to_dict()
        return [(k, a[k], b[k]) for k in a if a[k] != b[k] and k not in ignore]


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
    decpomdp.em.options.SettingsError: workers must be >= 1, got 0
    """

    workers: int = 1
    scheduler: object = None
    checkpoint: object = None
    checkpoint_every: int = 100
    time_limit: object = None

    def __post_init__(self):
        object.__setattr__(self, "workers", check_int("workers", self.workers, 1))
        object.__setattr__(self, "checkpoint_every", check_int("checkpoint_every", self.checkpoint_every, 1))
        if self.time_limit is not None:
            limit = check_real("time_limit", self.time_limit)
            if limit <= 0:
                raise SettingsError(f"time_limit must be > 0 seconds, got {limit}")
            object.__setattr__(self, "time_limit", limit)

    @property
    def parallel(self) -> bool:
        return self.workers > 1 or self.scheduler is not None
