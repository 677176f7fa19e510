"""Joint policies of N agents: one controller per agent, ties by shared objects, JSON files.

A :class:`JointPolicy` holds one controller per agent; passing the same
controller object for several agents ties their parameters.

The policy file (``decpomdp-fsc/1``) is a contract: its keys are extended,
never renamed.  ``{"format": "decpomdp-fsc/1", "discount": g, "agents":
[agent, ...]}``, plus, in result documents, the keys of
:data:`DOCUMENT_KEYS` (``model`` and ``digest`` name the model it was made
for: see :meth:`JointPolicy.load`).  An agent is one of

* a Moore FSC (:class:`~decpomdp.controllers.FSC`): ``{"nu": nu[n], "pi":
  pi[n][a], "lam": lam[n][o][n']}`` (``"type": "moore"`` may be given; it is
  not written, so these agents read as they always did);
* a Mealy controller (:class:`~decpomdp.controllers.Mealy`): ``{"type":
  "mealy", "nu": nu[n], "pi": pi[n][z][a], "lam": lam[n][z][n']}`` where
  ``z < O`` is the last observation and ``z = O`` the start (t = 0), so
  ``pi`` and ``lam`` have ``O + 1`` rows per node.  A reader that predates
  Mealy agents refuses them (``pi`` is nested one level deeper than it
  expects).

Reading checks every entry (a number, finite, rows of equal length) and names
the agent, the table and the position of the first that is not; a missing
table or an unknown ``type`` is an error, an unknown key inside an agent or at
the top level a :class:`PolicyWarning`.
"""

from __future__ import annotations

import math
import numbers
import sys
import warnings
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..files import atomic_write, check_memory, dumps, read_json
from ..models import check_model
from .controller import Controller, PolicyError
from .fsc import FSC
from .mealy import Mealy

FORMAT = "decpomdp-fsc/1"

#: The tables of an agent's object in a policy file (either type).
AGENT_KEYS = ("nu", "pi", "lam")

#: The values of an agent's ``"type"`` (absent: ``"moore"``) and the controller each reads as.
AGENT_TYPES = {"moore": FSC, "mealy": Mealy}

#: Top-level keys of a policy file or result document that readers know
#: (see :mod:`decpomdp.solver.document`); others are reported with a :class:`PolicyWarning`.
DOCUMENT_KEYS = frozenset({"format", "discount", "agents", "model", "digest", "value", "likelihood", "history",
                           "restarts", "runs", "nodes", "seed", "interrupted", "values", "engine", "estimate",
                           "estimate_note", "sizes", "tied", "bounds"})

#: Nesting depth of each table in the file, per agent type: ``nu[n]``, ``pi[n][a]``,
#: ``lam[n][o][n']`` (Moore); ``nu[n]``, ``pi[n][z][a]``, ``lam[n][z][n']`` (Mealy).
_DEPTHS = {"moore": {"nu": 1, "pi": 2, "lam": 3}, "mealy": {"nu": 1, "pi": 3, "lam": 3}}

#: How each agent type's tables are nested (in messages about the nesting).
_SHAPES = {"moore": "FSC tables must be nu[n], pi[n][a], lam[n][o][n']: ",
           "mealy": "Mealy tables must be nu[n], pi[n][z][a], lam[n][z][n'] (z: the last observation, or the "
                    "start): "}


class PolicyWarning(UserWarning):
    """A policy file that can be read but may not be what is meant: made for another
    model or discount, or with keys this version does not know."""


def _stacklevel() -> int:
    """The stack level of the first frame outside this module (where a warning is due)."""
    frame, level = sys._getframe(1), 1
    while frame is not None and frame.f_globals.get("__name__") == __name__:
        frame, level = frame.f_back, level + 1
    return level


def _real(value):
    """``value`` as a finite float, or ``None`` when it is not a number (booleans, strings, huge ints, NaN)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        return None
    try:
        x = float(value)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def _kind(value) -> str:
    if isinstance(value, bool):
        return f"{'true' if value else 'false'} (a boolean)"
    if value is None:
        return "null"
    if isinstance(value, str):
        return f"the string {value[:20] + '...' if len(value) > 20 else value!r}"
    if isinstance(value, Mapping):
        return "an object"
    if isinstance(value, list):
        return "a list"
    return repr(value)


def _table(value, name: str, where: str, kind: str = "moore") -> list:
    """Check the nested lists of table ``name`` of an agent of type ``kind``
    entry by entry: lists down to its depth, rows of equal length, finite
    numbers (not booleans or strings)."""
    depth = _DEPTHS[kind][name]
    lengths: list = []  # per level: (length, path where it was first seen)
    shapes = _SHAPES[kind]

    def walk(v, level, path):
        if level == depth:
            if isinstance(v, list):
                raise PolicyError(f"{where}{shapes}{path} is a list, expected a number")
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise PolicyError(f"{where}{path} is {_kind(v)}, not a number")
            try:
                x = float(v)
            except OverflowError:
                raise PolicyError(f"{where}{path} is too large for a float") from None
            if not math.isfinite(x):
                spelled = "NaN" if math.isnan(x) else "Infinity" if x > 0 else "-Infinity"  # as JSON readers write it
                raise PolicyError(f"{where}{path} is {spelled}, not a finite number")
            return
        if not isinstance(v, list):
            raise PolicyError(f"{where}{shapes}{path} is {_kind(v)}, expected a list")
        if len(lengths) <= level:
            lengths.append((len(v), path))
        elif len(v) != lengths[level][0]:
            raise PolicyError(f"{where}{path} has {len(v)} entries, expected {lengths[level][0]} "
                              f"(as {lengths[level][1]})")
        for k, x in enumerate(v):
            walk(x, level + 1, f"{path}[{k}]")

    walk(value, 0, name)
    return value


@dataclass(frozen=True)
class BoundPolicy:
    """A joint policy's factors under the model's variable names.

    Attributes
    ----------
    nodes : list of Variable
        All controller node variables (current-slice names).
    prior : list of Factor
        Factors defining the nodes at t = 0.
    step : list of Factor
        Factors of one step: actions given nodes, next nodes given nodes and
        next observations.
    owners : list of (int, str, str)
        For each factor of ``prior + step``: agent index, table name, slot
        ("prior" or "step").
    """

    nodes: tuple
    prior: tuple
    step: tuple
    owners: tuple


def _same_controller(a: Controller, b: Controller) -> bool:
    """One object, or the same kind with equal tables over the same indices."""
    if a is b:
        return True
    if type(a) is not type(b) or a.nodes != b.nodes or sorted(a.tables) != sorted(b.tables):
        return False
    return all(a.tables[k].inds == b.tables[k].inds and np.array_equal(a.tables[k].data, b.tables[k].data)
               for k in a.tables)


class JointPolicy:
    """One controller per agent.

    Parameters
    ----------
    controllers : sequence of Controller
        In the model's agent order.  The same object appearing for several
        agents means their parameters are tied.

    Notes
    -----
    The policy file (:meth:`save`, :meth:`load`; ``"format":
    "decpomdp-fsc/1"``) holds one object per agent in ``"agents"``:

    * :class:`FSC` (Moore): ``{"nu": nu[n], "pi": pi[n][a], "lam":
      lam[n][o][n']}`` with ``nu[n] = P(n)``, ``pi[n][a] = P(a | n)``,
      ``lam[n][o][n'] = P(n' | n, o)``; an optional ``"type": "moore"`` is
      read but never written.
    * :class:`~decpomdp.controllers.Mealy`: ``{"type": "mealy", "nu": nu[n],
      "pi": pi[n][z][a], "lam": lam[n][z][n']}`` with ``pi[n][z][a] = P(a |
      n, z)`` and ``lam[n][z][n'] = P(n' | n, z)``, where ``z = o < O`` is
      the last observation and ``z = O`` the start (t = 0): ``O + 1`` rows
      per node.

    Ties are not stored: each agent's tables are written out.  Other
    controllers cannot be written.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> pol = dp.random_policy(m, nodes=2, seed=0)
    >>> [c.size for c in pol.controllers]
    [2, 2]
    """

    def __init__(self, controllers: Sequence[Controller]):
        self.controllers = tuple(controllers)
        if not self.controllers:
            raise PolicyError("a joint policy needs at least one controller")

    @classmethod
    def tied(cls, controller: Controller, n_agents: int) -> "JointPolicy":
        """All agents share one controller (parameters tied)."""
        return cls([controller] * n_agents)

    @property
    def ties(self) -> list:
        """The classes of agents whose controllers are the same (one object, or equal tables of the
        same kind, as after a tied policy is saved and read back): sorted tuples of agent indices,
        in the order of their first agent.

        Examples
        --------
        >>> c = FSC.uniform(2, 3, 2)
        >>> JointPolicy([c, c, FSC.uniform(2, 3, 3)]).ties
        [(0, 1), (2,)]
        """
        classes: list = []
        for i, c in enumerate(self.controllers):
            for members in classes:
                if _same_controller(self.controllers[members[0]], c):
                    members.append(i)
                    break
            else:
                classes.append([i])
        return [tuple(m) for m in classes]

    @property
    def structure(self) -> tuple:
        """Per agent, its controller's :attr:`Controller.structure` (what
        compiled plans depend on; ties do not change it)."""
        return tuple(c.structure for c in self.controllers)

    def distinct(self) -> list:
        """The distinct controller objects with the agent indices using each."""
        groups: dict = {}
        for i, c in enumerate(self.controllers):
            groups.setdefault(id(c), (c, []))[1].append(i)
        return list(groups.values())

    def bind(self, model) -> BoundPolicy:
        """The policy's factors named after ``model``'s variables."""
        if len(self.controllers) != model.n_agents:
            raise PolicyError(
                f"policy has {len(self.controllers)} controllers, model {model.name} has {model.n_agents} agents"
            )
        nodes, prior, step, prior_owners, step_owners = [], [], [], [], []
        for i, (c, agent) in enumerate(zip(self.controllers, model.agents)):
            v, p, s = c.bind(i, agent)
            nodes += v
            prior += p
            step += s
            prior_owners += [(i, name, "prior") for name in c.prior]
            step_owners += [(i, name, "step") for name in c.step]
        return BoundPolicy(tuple(nodes), tuple(prior), tuple(step), tuple(prior_owners + step_owners))

    def replace(self, new_controllers: Mapping[int, Controller]) -> "JointPolicy":
        """Swap controllers by object identity: ``{id(old): new}``; ties are kept."""
        return JointPolicy([new_controllers.get(id(c), c) for c in self.controllers])

    # -- JSON --------------------------------------------------------------------
    def to_dict(self, discount: float | None = None, **extra) -> dict:
        """The ``decpomdp-fsc/1`` document (FSC and Mealy controllers; see the module notes).

        Examples
        --------
        >>> from decpomdp.controllers import Mealy
        >>> moore, mealy = JointPolicy([FSC.uniform(1, 2, 1), Mealy.uniform(1, 2, 1)]).to_dict()["agents"]
        >>> moore
        {'nu': [1.0], 'pi': [[0.5, 0.5]], 'lam': [[[1.0]]]}
        >>> mealy
        {'type': 'mealy', 'nu': [1.0], 'pi': [[[0.5, 0.5], [0.5, 0.5]]], 'lam': [[[1.0], [1.0]]]}
        """
        agents = []
        for c in self.controllers:
            if isinstance(c, FSC):
                agents.append({"nu": c.nu.tolist(), "pi": c.pi.tolist(), "lam": c.lam.tolist()})
            elif isinstance(c, Mealy):
                agents.append({"type": "mealy", "nu": c.nu.tolist(), "pi": c.pi.tolist(), "lam": c.lam.tolist()})
            else:
                raise PolicyError(f"only FSC and Mealy controllers can be written as {FORMAT}; got {c!r}")
        doc = {"format": FORMAT}
        if discount is not None:
            doc["discount"] = float(discount)
        doc["agents"] = agents
        doc.update(extra)
        return doc

    def save(self, path, discount: float | None = None, **extra) -> None:
        """Write the policy as ``decpomdp-fsc/1`` JSON; ``extra`` keys are added.

        Floats are written with ``repr`` precision, so loading gives the
        identical tables.  The file is replaced atomically, and never where
        :func:`decpomdp.files.check_output` refuses it (a directory, a device, ...).
        """
        atomic_write(path, dumps(self.to_dict(discount, **extra), indent=1) + "\n", "policy file")

    @classmethod
    def from_dict(cls, doc: Mapping, source: str = "policy") -> "JointPolicy":
        """Parse a ``decpomdp-fsc/1`` document (see :meth:`save` and the module notes).

        Raises
        ------
        PolicyError
            Naming ``source``, the agent, the table and the position of what is wrong.

        Warns
        -----
        PolicyWarning
            For top-level keys that are not in :data:`DOCUMENT_KEYS` and keys of
            an agent other than type, nu, pi and lam (they are ignored).

        Examples
        --------
        >>> doc = {"format": FORMAT, "agents": [{"nu": [1], "pi": [[1, "0"]], "lam": [[[1]]]}]}
        >>> JointPolicy.from_dict(doc, "p.json")
        Traceback (most recent call last):
        ...
        decpomdp.controllers.controller.PolicyError: p.json: agent 0: pi[0][1] is the string '0', not a number
        """
        if not isinstance(doc, Mapping) or doc.get("format") != FORMAT:
            found = doc.get("format") if isinstance(doc, Mapping) else type(doc).__name__
            raise PolicyError(f"{source}: expected \"format\": \"{FORMAT}\", found {found!r}")
        agents = doc.get("agents")
        if not isinstance(agents, list) or not agents:
            raise PolicyError(f"{source}: \"agents\" must be a non-empty list")
        discount = doc.get("discount")
        if discount is not None and not 0.0 < (_real(discount) or 0.0) <= 1.0:
            raise PolicyError(f"{source}: \"discount\" must be a number in (0, 1], found {_kind(discount)}")
        controllers, notes = [], []
        unknown = [k for k in doc if k not in DOCUMENT_KEYS]
        if unknown:
            notes.append(f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(repr(k) for k in unknown)} "
                         "(ignored)")
        for i, a in enumerate(agents):
            if not isinstance(a, Mapping):
                raise PolicyError(f"{source}: agent {i} must be an object with keys nu, pi, lam; found {_kind(a)}")
            kind = a.get("type", "moore")
            if not isinstance(kind, str) or kind not in AGENT_TYPES:
                known = " or ".join(repr(k) for k in AGENT_TYPES)
                raise PolicyError(f"{source}: agent {i}: \"type\" is {_kind(kind)}, expected {known}")
            unknown = [k for k in a if k not in AGENT_KEYS and k != "type"]
            if unknown:
                has = "an agent has nu, pi and lam" if kind == "moore" else "a Mealy agent has type, nu, pi and lam"
                notes.append(f"agent {i}: unknown key{'s' if len(unknown) > 1 else ''} "
                             f"{', '.join(repr(k) for k in unknown)} (ignored; {has})")
            missing = [k for k in AGENT_KEYS if k not in a]
            if missing:
                raise PolicyError(f"{source}: agent {i} lacks key {missing[0]!r}")
            tables = [_table(a[k], k, f"{source}: agent {i}: ", kind) for k in AGENT_KEYS]
            try:
                controllers.append(AGENT_TYPES[kind](*tables))
            except (ValueError, TypeError) as exc:
                raise PolicyError(f"{source}: agent {i}: {exc}") from None
        for note in notes:
            warnings.warn(f"{source}: {note}", PolicyWarning, stacklevel=_stacklevel())
        return cls(controllers)

    @classmethod
    def load_document(cls, path) -> tuple:
        """``(policy, document)`` from a policy file: the policy and the JSON object it was read from."""
        try:
            doc = read_json(path, "policy file")
        except ValueError as exc:
            raise PolicyError(str(exc)) from None
        return cls.from_dict(doc, source=str(path)), doc

    @classmethod
    def load(cls, path, model=None) -> "JointPolicy":
        """Read a policy written by :meth:`save` (or by another tool in that schema).

        Parameters
        ----------
        path : str or Path
        model : DecPOMDP, optional
            The model the policy is to be used with: when the file names
            another one (its ``digest``, see :meth:`DecPOMDP.digest`) or
            another discount, a :class:`PolicyWarning` says so.

        Examples
        --------
        >>> import os, tempfile, warnings
        >>> import decpomdp as dp
        >>> m = dp.models.dectiger()
        >>> path = os.path.join(tempfile.mkdtemp(), "p.json")
        >>> dp.random_policy(m, 2, seed=0).save(path, discount=0.5, model="dectiger", digest=m.digest())
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     _ = JointPolicy.load(path, model=m)
        >>> [str(w.message).split(": ", 1)[1] for w in caught]
        ['saved with discount 0.5, the model has discount 0.9 (which evaluation uses)']
        """
        policy, doc = cls.load_document(path)
        if model is not None:
            notes = file_notes(doc, model, str(path))
            if notes["model"]:
                warnings.warn(notes["model"], PolicyWarning, stacklevel=2)
            if notes["discount"] is not None:
                warnings.warn(f"{path}: saved with discount {notes['discount']:g}, the model has discount "
                              f"{model.discount:g} (which evaluation uses)", PolicyWarning, stacklevel=2)
        return policy

    def __repr__(self) -> str:
        return f"JointPolicy({list(self.controllers)})"


def file_notes(doc: Mapping, model, source: str = "policy") -> dict:
    """What a policy document says about the model it was made for, where that differs from ``model``.

    Returns
    -------
    dict
        ``"model"``: a message when the document's ``digest`` is not the
        model's (nor that of the model at the document's discount), else
        ``None``; ``"discount"``: the document's discount where it differs
        from the model's, else ``None``.  Documents without these keys
        (written by other tools) give ``None``.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> doc = dp.random_policy(m, 1, seed=0).to_dict(0.5, model="dectiger", digest=m.digest())
    >>> file_notes(doc, m)
    {'model': None, 'discount': 0.5}
    """
    discount = _real(doc.get("discount"))
    digest = doc.get("digest")
    message = None
    if isinstance(digest, str) and digest != model.digest():
        same = False
        if discount is not None and discount != model.discount:
            try:
                same = model.with_discount(discount).digest() == digest
            except ValueError:
                same = False
        if not same:
            name = doc.get("model")
            made_for = f"model {name!r}" if isinstance(name, str) else "another model"
            message = (f"{source} was made for {made_for} (digest {digest[:12]}), not for {model.name} "
                       f"(digest {model.digest()[:12]})")
    return {"model": message, "discount": discount if discount is not None and discount != model.discount else None}


def check_policy(policy, who: str) -> "JointPolicy":
    """``policy`` if it is a :class:`JointPolicy`, else a :class:`TypeError` saying what ``who`` (a
    function's name) was given and where a policy comes from.

    Examples
    --------
    >>> check_policy(None, "evaluate")
    Traceback (most recent call last):
    ...
    TypeError: evaluate: policy must be a JointPolicy (dp.random_policy, dp.JointPolicy.load, dp.solve(...).policy), got NoneType
    """
    if isinstance(policy, JointPolicy):
        return policy
    raise TypeError(f"{who}: policy must be a JointPolicy (dp.random_policy, dp.JointPolicy.load, "
                    f"dp.solve(...).policy), got {type(policy).__name__}")


def check_sizes(nodes, agents: int) -> list:
    """Controller sizes, one per agent, from ``nodes`` (one size for all, or one per agent): each an
    integer >= 1, else a :class:`PolicyError` naming what is wrong.

    Examples
    --------
    >>> check_sizes(3, 2), check_sizes([2, 3], 2)
    ([3, 3], [2, 3])
    >>> check_sizes(2.5, 2)
    Traceback (most recent call last):
    ...
    decpomdp.controllers.controller.PolicyError: nodes must be an integer >= 1 (or one per agent), got 2.5
    """
    sizes = list(nodes) if isinstance(nodes, (list, tuple, np.ndarray)) else [nodes] * agents
    for n in sizes:
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Integral) or n < 1:
            raise PolicyError(f"nodes must be an integer >= 1 (or one per agent), got {n!r}")
    if len(sizes) != agents:
        raise PolicyError(f"{len(sizes)} controller sizes for {agents} agents")
    return [int(n) for n in sizes]


def generator(seed, who: str = "seed") -> np.random.Generator:
    """A numpy generator from ``seed``: None (fresh entropy), an integer >= 0, a
    :class:`numpy.random.SeedSequence` or a generator (used as it is); else a :class:`ValueError`.

    Examples
    --------
    >>> generator(-1)
    Traceback (most recent call last):
    ...
    ValueError: seed must be None, an integer >= 0, a SeedSequence or a numpy Generator, got -1
    """
    if isinstance(seed, np.random.Generator):
        return seed
    integral = isinstance(seed, numbers.Integral) and not isinstance(seed, (bool, np.bool_))
    if seed is None or (integral and seed >= 0) or isinstance(seed, np.random.SeedSequence):
        return np.random.default_rng(seed)
    raise ValueError(f"{who} must be None, an integer >= 0, a SeedSequence or a numpy Generator, got {seed!r}")


def random_policy(model, nodes=2, seed=None, kind: str = "moore") -> JointPolicy:
    """A random controller per agent (uniform entries, normalised rows) from a numpy Generator seed.

    Parameters
    ----------
    model : DecPOMDP
    nodes : int or sequence of int
        Controller size, the same for all agents or one per agent.
    seed : int, numpy.random.Generator or None
    kind : {"moore", "mealy"}
        :class:`FSC` (the paper's Moore controller, the default) or
        :class:`~decpomdp.controllers.Mealy` controllers.

    Examples
    --------
    >>> import decpomdp as dp
    >>> pol = dp.random_policy(dp.models.dectiger(), nodes=[1, 3], seed=1)
    >>> [c.size for c in pol.controllers]
    [1, 3]
    >>> [type(c).__name__ for c in dp.random_policy(dp.models.dectiger(), 2, seed=1, kind="mealy").controllers]
    ['Mealy', 'Mealy']
    """
    check_model(model, "random_policy")
    if not isinstance(kind, str) or kind not in AGENT_TYPES:
        raise PolicyError(f"controller kind must be {' or '.join(repr(k) for k in AGENT_TYPES)}, not {kind!r}")
    rng = generator(seed)
    sizes = check_sizes(nodes, model.n_agents)

    def tables(n, a):  # nu, pi and lam (Mealy: O + 1 rows of pi and lam per node)
        n, A, O = int(n), a.action.size, a.observation.size
        return n * (1 + A + O * n) if kind == "moore" else n * (1 + (O + 1) * (A + n))

    # Every agent's tables, and the draws behind them.
    entries = sum(tables(n, a) for n, a in zip(sizes, model.agents))
    check_memory(16 * entries, f"random controllers of {', '.join(str(int(n)) for n in sizes)} nodes",
                 "use fewer controller nodes")
    make = AGENT_TYPES[kind].random
    return JointPolicy([make(int(n), a.action.size, a.observation.size, rng) for n, a in zip(sizes, model.agents)])
