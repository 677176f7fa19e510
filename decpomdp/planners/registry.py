"""Planners by name: the built-in ones, those registered by :func:`register_planner`, and those
installed by other packages under the ``decpomdp.planners`` entry-point group.

An installed package makes a planner available to ``decpomdp solve
--algorithm NAME`` by declaring, in its ``pyproject.toml``::

    [project.entry-points."decpomdp.planners"]
    my-search = "my_package.planners:my_search"

Entry points are listed without importing them; one is loaded when it is
first asked for by name.
"""

from __future__ import annotations

import importlib.metadata
import re

from .base import PlannerError

#: The entry-point group other packages declare planners in.
ENTRY_POINT_GROUP = "decpomdp.planners"

#: A planner's name: letters, digits, '-', '_' and '.', starting with a letter.
NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.\-]*$")

#: The built-in planners in the order they are listed.
BUILTIN_ORDER = ("em", "improve", "mealy", "periodic", "open-loop", "baseline")

_BUILTIN: dict = {}
_REGISTERED: dict = {}
_LOADED: dict = {}  # entry points loaded so far
#: Names the solver's schedules take (:mod:`decpomdp.solver.schedules` adds them).
_RESERVED: set = set()


def _check_name(name) -> str:
    if not isinstance(name, str) or not NAME.match(name):
        raise PlannerError(f"a planner's name must be letters, digits, '-', '_' or '.', starting with a letter; "
                           f"got {name!r}")
    return name


def builtin(name: str):
    """Class or function decorator: register a built-in planner (an instance of the class, or the
    function) under ``name``."""
    def add(obj):
        _BUILTIN[name] = obj() if isinstance(obj, type) else obj
        return obj
    return add


def _entry_points() -> dict:
    found: dict = {}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)
    return found


def register_planner(name: str, planner, *, replace: bool = False) -> None:
    """Make ``planner`` available to :func:`decpomdp.solve` as ``algorithm=name``.

    Parameters
    ----------
    name : str
        Letters, digits, ``-``, ``_``, ``.``; not a built-in planner's or schedule's name.
    planner : callable
        ``planner(context)`` returning a :class:`~decpomdp.JointPolicy`, an
        iterable of them, or a :class:`~decpomdp.runs.RunResult` (see
        :mod:`decpomdp.planners.base`).  With ``workers > 1`` it is sent to
        the worker processes, so it must be importable there (defined at
        the top level of a module or script, not a lambda).
    replace : bool
        Allow replacing a planner registered earlier under ``name``.

    Examples
    --------
    >>> import decpomdp as dp
    >>> def listen(context):
    ...     return dp.JointPolicy([dp.FSC.deterministic([0], [[0, 0]], 3)] * 2)
    >>> register_planner("always-listen", listen)
    >>> round(dp.solve(dp.models.dectiger(), algorithm="always-listen", restarts=1).value, 6)
    -20.0
    >>> register_planner("em", listen)
    Traceback (most recent call last):
    ...
    decpomdp.planners.base.PlannerError: 'em' is a built-in planner or schedule; choose another name
    >>> unregister_planner("always-listen")
    """
    _check_name(name)
    if name in _BUILTIN or name in _RESERVED:
        raise PlannerError(f"{name!r} is a built-in planner or schedule; choose another name")
    if not callable(planner):
        raise PlannerError(f"planner {name!r}: {planner!r} is not callable (a planner is called with a context)")
    if name in _REGISTERED and _REGISTERED[name] is not planner and not replace:
        raise PlannerError(f"a planner {name!r} is registered already; pass replace=True to replace it")
    _REGISTERED[name] = planner


def unregister_planner(name: str) -> None:
    """Remove a planner added by :func:`register_planner` (built-ins and entry points stay)."""
    if name not in _REGISTERED:
        raise PlannerError(f"no planner {name!r} was registered with register_planner")
    del _REGISTERED[name]


def reserve(name: str) -> None:
    """Keep ``name`` for a built-in schedule."""
    _RESERVED.add(name)


def planner_names() -> list:
    """Every planner's name: built-in, registered, then installed (entry points), sorted within each.

    Examples
    --------
    >>> {"em", "improve", "periodic", "mealy", "open-loop"} <= set(planner_names())
    True
    """
    names = sorted(_BUILTIN, key=lambda n: (BUILTIN_ORDER.index(n) if n in BUILTIN_ORDER else len(BUILTIN_ORDER), n))
    names += sorted(set(_REGISTERED) - set(_BUILTIN))
    names += sorted(set(_entry_points()) - set(names))
    return names


def get_planner(name: str):
    """The planner called ``name``: registered, built-in or installed.

    Raises
    ------
    PlannerError
        No such planner (the message lists the known names), or an entry
        point that cannot be loaded.
    """
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in _BUILTIN:
        return _BUILTIN[name]
    if name in _LOADED:
        return _LOADED[name]
    ep = _entry_points().get(name)
    if ep is None:
        known = planner_names() + sorted(_RESERVED)
        raise PlannerError(f"unknown planner or algorithm {name!r}; known: {', '.join(sorted(set(known)))} "
                           "(register one with decpomdp.register_planner, or install a package declaring it under "
                           f"the {ENTRY_POINT_GROUP!r} entry points)")
    try:
        planner = ep.load()
    except Exception as exc:
        raise PlannerError(f"planner {name!r}: its entry point {ep.value!r} cannot be loaded: "
                           f"{type(exc).__name__}: {exc}") from exc
    if not callable(planner):
        raise PlannerError(f"planner {name!r}: entry point {ep.value!r} is {planner!r}, not callable")
    _LOADED[name] = planner
    return planner
