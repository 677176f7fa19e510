"""Heavy dependencies loaded when first used, so that ``import decpomdp`` and ``decpomdp --help`` are quick.

scipy's sparse and linear-algebra modules and networkx take longer to import
than the rest of the package together, and many commands never need them
(``decpomdp info``, ``--help``, a solve of a small dense model).  A module
that uses one binds it at module level through :func:`lazy_module`::

    spla = lazy_module("scipy.sparse.linalg")   # nothing imported yet
    ...
    x, info = spla.bicgstab(A, b)                # imported here, once

This is the one pattern for the required dependencies of :data:`HEAVY`.
The optional extras of :data:`OPTIONAL` (plotting, progress bars, Dask) are
imported inside the function that needs them, where their ImportError
becomes the message naming the extra to install.
``tests/test_project_architecture.py`` checks both rules, and that ``import
decpomdp`` and ``import decpomdp.cli`` load none of these packages.
"""

from __future__ import annotations

import importlib
import sys

#: Required packages loaded only through :func:`lazy_module`.
HEAVY = ("scipy", "networkx")

#: Optional packages imported only inside the functions that use them.
OPTIONAL = ("matplotlib", "tqdm", "dask", "distributed", "cloudpickle")


class LazyModule:
    """A stand-in for a module that imports it on the first attribute access.

    Examples
    --------
    >>> m = lazy_module("json")
    >>> m.dumps([1, 2])
    '[1, 2]'
    >>> m
    <lazy module 'json' (loaded)>
    """

    __slots__ = ("_name", "_module")

    def __init__(self, name: str):
        self._name = name
        self._module = None

    def _load(self):
        if self._module is None:
            self._module = importlib.import_module(self._name)
        return self._module

    def __getattr__(self, attribute: str):
        return getattr(self._load(), attribute)

    def __setattr__(self, attribute: str, value) -> None:
        if attribute in LazyModule.__slots__:
            object.__setattr__(self, attribute, value)
        else:  # onto the module itself (what a test's monkeypatch means)
            setattr(self._load(), attribute, value)

    def __delattr__(self, attribute: str) -> None:
        delattr(self._load(), attribute)

    def __dir__(self):
        return dir(self._load())

    def __repr__(self) -> str:
        loaded = self._module is not None or self._name in sys.modules
        return f"<lazy module {self._name!r}{' (loaded)' if loaded else ''}>"


def lazy_module(name: str) -> LazyModule:
    """``name``, imported when one of its attributes is first used (see the module notes)."""
    return LazyModule(name)
