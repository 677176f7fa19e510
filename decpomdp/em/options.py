"""What one EM run needs to know: iteration cap, tolerance, floor, accelerator, engine and discount.

:class:`EMOptions` is the part of a solve's :class:`~decpomdp.solver.Settings`
that EM reads; the solver's settings take their defaults and their checks
from here, so each exists once.  The small checkers and
:class:`SettingsError` serve both.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

from ..inference.plan import METHODS, EngineChoice
from .accelerate import ACCELERATORS


class SettingsError(ValueError):
    """A solver setting is out of range; the message names it and the valid range."""


def check_int(name: str, value, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int, refused unless it is an integer in ``[minimum, maximum]``.

    Examples
    --------
    >>> check_int("restarts", 3, 1)
    3
    >>> check_int("restarts", True)
    Traceback (most recent call last):
    ...
    decpomdp.em.options.SettingsError: restarts must be an integer, got True
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise SettingsError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise SettingsError(f"{name} must be >= {minimum}, got {value}")
    if maximum is not None and value > maximum:
        raise SettingsError(f"{name} must be <= {maximum:,}, got {value:,}")
    return value


def check_real(name: str, value) -> float:
    """``value`` as a finite float, refused otherwise.

    Examples
    --------
    >>> check_real("tol", float("nan"))
    Traceback (most recent call last):
    ...
    decpomdp.em.options.SettingsError: tol must be finite, got nan
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise SettingsError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise SettingsError(f"{name} must be finite, got {value}")
    return value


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
    decpomdp.em.options.SettingsError: clusters: cluster 2 is empty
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
class EMOptions:
    """The options of one EM run (checked when built).

    Parameters
    ----------
    max_iter : int
        Iterations per run, >= 0 (at most ``max_iter + 1`` E-steps).
    tol : float
        Relative likelihood change that ends a run (negative: never).
    floor : float
        In [0, 1): mixes every distribution with the uniform one,
        ``(p + floor) / (1 + k floor)``, so zeros can come back; 0 is off.
    method : str
        The engine (``"auto"`` or a name, see :func:`decpomdp.inference.plan`).
    clusters : None, "joint" or tuple of tuple of str
        The factored engine's clusters where the plan takes it.
    accelerate : str
        The accelerator of the EM map (:mod:`decpomdp.em.accelerate`):
        ``"squarem"`` or ``"none"``, the paper's plain EM.
    discount : float or None
        Overrides the model's discount; in (0, 1).

    Examples
    --------
    >>> EMOptions().max_iter, EMOptions(method="series").engines.method
    (5000, 'series')
    >>> EMOptions(floor=1.0)
    Traceback (most recent call last):
    ...
    decpomdp.em.options.SettingsError: floor must be in [0, 1), got 1.0
    """

    max_iter: int = 5000
    tol: float = 1e-8
    floor: float = 0.0
    method: str = "auto"
    clusters: object = None
    accelerate: str = "squarem"
    discount: object = None

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "max_iter", check_int("max_iter", self.max_iter, 0))
        set_(self, "tol", check_real("tol", self.tol))
        floor = check_real("floor", self.floor)
        if not 0.0 <= floor < 1.0:
            raise SettingsError(f"floor must be in [0, 1), got {floor}")
        set_(self, "floor", floor)
        if self.method not in METHODS:
            raise SettingsError(f"method must be one of {', '.join(repr(m) for m in METHODS)}, got {self.method!r}")
        set_(self, "clusters", check_cluster_names(self.clusters))
        if self.accelerate not in ACCELERATORS:
            raise SettingsError(f"accelerate must be one of {', '.join(repr(a) for a in ACCELERATORS)}, "
                                f"got {self.accelerate!r}")
        if self.discount is not None:
            gamma = check_real("discount", self.discount)
            if not 0.0 < gamma < 1.0:
                raise SettingsError(f"discount must be in (0, 1), got {gamma}")
            set_(self, "discount", gamma)

    @classmethod
    def names(cls) -> tuple:
        """The options' names."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def of(cls, settings=None, **changes) -> "EMOptions":
        """The EM options of ``settings`` (any object with these attributes, such as a solver's
        :class:`~decpomdp.solver.Settings`; None: the defaults), with ``changes`` over them."""
        base = {} if settings is None else {n: getattr(settings, n) for n in cls.names()}
        return cls(**{**base, **changes})

    @property
    def engines(self) -> EngineChoice:
        """The engine choice every evaluation of the run goes through."""
        return EngineChoice(self.method, self.clusters)
