"""The DEC-POMDP model type: agents, factored state, factors, rewards, discount."""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from ..dbn import Factor, FactorError, TwoSliceDBN, Variable, base_name, is_next
from .cache import STORE


class ModelError(ValueError):
    """A model is inconsistent; the message names the factor or variable."""


def check_model(model, who: str) -> "DecPOMDP":
    """``model`` if it is a :class:`DecPOMDP`, else a :class:`TypeError` saying what ``who`` (a
    function's name) was given and where a model comes from.

    Examples
    --------
    >>> check_model("dectiger", "solve")
    Traceback (most recent call last):
    ...
    TypeError: solve: model must be a DecPOMDP, got str 'dectiger' (dp.models.get('dectiger') gives the model it names)
    """
    if isinstance(model, DecPOMDP):
        return model
    hint = f" (dp.models.get({model!r}) gives the model it names)" if isinstance(model, str) else ""
    raise TypeError(f"{who}: model must be a DecPOMDP, got {type(model).__name__} {_short(model)}{hint}")


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


@dataclass(frozen=True)
class Agent:
    """One agent: its name, its action variable and its observation variable.

    Examples
    --------
    >>> Agent("1", Variable("a1", ["listen", "open"]), Variable("o1", ["left", "right"])).action.size
    2
    """

    name: str
    action: Variable
    observation: Variable


@dataclass(frozen=True, eq=False)
class DecPOMDP:
    """A DEC-POMDP declared as factors over named variables.

    Parameters
    ----------
    agents : sequence of Agent
        One per agent, in order; one agent makes a POMDP.
    states : sequence of Variable
        The state variables (one for a flat model).
    initial : sequence of Factor
        Conditional factors over current-slice state names: the distribution b0.
    transitions : sequence of Factor
        Conditional factors defining every next-slice state variable from
        current-slice states, actions and other next-slice states.
    observations : sequence of Factor
        Conditional factors defining the next-slice observation variables
        (per agent, or joint with several children).
    rewards : sequence of Factor
        Utility factors (no children) over current-slice state and action
        variables; the reward is their sum.
    discount : float
        In (0, 1) for the infinite-horizon criterion (1 is allowed to be stored,
        as files often say so, but evaluation needs < 1).
    name : str
        Human-readable name.

    Raises
    ------
    ModelError
        An inconsistent declaration; also rewards whose rescaling into
        [0, 1] would overflow: a factor whose range ``max - min`` is not a
        finite float, summed ranges that are not, or (for a discount below 1)
        values ``|R| / (1 - discount)`` beyond the largest float.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> m.n_agents, [v.size for v in m.states], m.discount
    (2, [2], 0.9)
    """

    agents: tuple
    states: tuple
    initial: tuple
    transitions: tuple
    observations: tuple
    rewards: tuple
    discount: float = 0.9
    name: str = "decpomdp"

    def __init__(
        self,
        agents: Sequence[Agent],
        states: Sequence[Variable],
        initial: Iterable[Factor],
        transitions: Iterable[Factor],
        observations: Iterable[Factor],
        rewards: Iterable[Factor],
        discount: float = 0.9,
        name: str = "decpomdp",
    ):
        set_ = object.__setattr__
        set_(self, "agents", tuple(agents))
        set_(self, "states", tuple(states))
        set_(self, "initial", tuple(initial))
        set_(self, "transitions", tuple(transitions))
        set_(self, "observations", tuple(observations))
        set_(self, "rewards", tuple(rewards))
        set_(self, "discount", float(discount))
        set_(self, "name", name)
        self._validate()

    # -- validation -------------------------------------------------------------
    def _validate(self) -> None:
        if not self.agents:
            raise ModelError(f"model {self.name}: no agents")
        if not self.states:
            raise ModelError(f"model {self.name}: no state variables")
        # Arguments in the wrong order would otherwise fail later with an AttributeError.
        for role, items, kind in (("agents", self.agents, Agent), ("states", self.states, Variable)):
            for k, item in enumerate(items):
                if not isinstance(item, kind):
                    raise ModelError(f"model {self.name}: {role}[{k}] is a {type(item).__name__}, not "
                                     f"{'an' if kind is Agent else 'a'} {kind.__name__} (DecPOMDP(agents, states, initial, transitions, "
                                     "observations, rewards, discount))")
        for role in ("initial", "transitions", "observations", "rewards"):
            for k, item in enumerate(getattr(self, role)):
                if not isinstance(item, Factor):
                    raise ModelError(f"model {self.name}: {role}[{k}] is a {type(item).__name__}, not a Factor")
        if not 0.0 < self.discount <= 1.0:
            raise ModelError(f"model {self.name}: discount must be in (0, 1], got {self.discount}")
        names = [v.name for v in self.variables_list()]
        by_name = {v.name: v for v in self.variables_list()}
        dupes = {n for n, count in collections.Counter(names).items() if count > 1}
        if dupes:
            raise ModelError(f"model {self.name}: variable names used twice: {sorted(dupes)}")
        state_names = {v.name for v in self.states}
        obs_names = {a.observation.name for a in self.agents}
        for f in self.transitions:
            for c in f.children:
                if base_name(c) not in state_names:
                    raise ModelError(f"transition factor {f.name}: child {c!r} is not a state variable")
        for f in self.observations:
            for c in f.children:
                if not is_next(c) or base_name(c) not in obs_names:
                    raise ModelError(
                        f"observation factor {f.name}: child {c!r} is not a next-slice observation variable"
                    )
        action_names = {a.action.name for a in self.agents}
        for f in self.rewards:
            if f.is_conditional:
                raise ModelError(f"reward factor {f.name} must be a utility factor (no children)")
            for ind in f.inds:
                if ind not in state_names and ind not in action_names:
                    raise ModelError(
                        f"reward factor {f.name}: index {ind!r} is not a current-slice state or action variable"
                    )
                if f.size_of(ind) != by_name[ind].size:
                    raise ModelError(
                        f"reward factor {f.name}: axis {ind!r} has length {f.size_of(ind)}, "
                        f"variable has {by_name[ind].size} values"
                    )
        self._validate_reward_ranges()
        defined_obs = {base_name(c) for f in self.observations for c in f.children}
        for a in self.agents:
            if a.observation.name not in defined_obs:
                raise ModelError(f"model {self.name}: no observation factor defines {a.observation.next!r}")
        try:
            object.__setattr__(self, "_dbn", self._build_dbn())
        except (ValueError, FactorError) as exc:
            raise ModelError(f"model {self.name}: {exc}") from exc

    def _validate_reward_ranges(self) -> None:
        """Refuse rewards whose rescaling ``(R - Rmin) / (Rmax - Rmin)`` or whose values
        ``V = (span L + Rmin) / (1 - discount)`` overflow (see :mod:`decpomdp.inference.scale`)."""
        ranges = []
        for f in self.rewards:
            if f.data.size == 0:
                continue
            lo, hi = float(f.data.min()), float(f.data.max())
            if not math.isfinite(hi - lo):
                raise ModelError(f"reward factor {f.name}: range [{lo:g}, {hi:g}] is wider than the largest float; "
                                 "rescaling the rewards into [0, 1] would overflow (rescale the rewards)")
            ranges.append((f.name, lo, hi))
        if not ranges:
            return
        names = ", ".join(name for name, _, _ in ranges)
        label = f"reward factor{'s' if len(ranges) > 1 else ''} {names}"
        rmin = sum(lo for _, lo, _ in ranges)
        span = sum(hi - lo for _, lo, hi in ranges)
        if not (math.isfinite(rmin) and math.isfinite(span) and math.isfinite(rmin + span)):
            raise ModelError(f"{label}: the summed reward ranges overflow the largest float (min {rmin:g}, "
                             f"range {span:g}); rescale the rewards")
        largest = max(abs(rmin), abs(rmin + span))
        if self.discount < 1.0 and largest > 0:
            magnitude = math.log10(largest) - math.log10(1.0 - self.discount)
            if magnitude >= math.log10(1.7976931348623157e308):
                exponent = math.floor(magnitude)
                raise ModelError(f"{label}: values reach |R| / (1 - discount) = {largest:g} / (1 - "
                                 f"{self.discount:g}) = about {10 ** (magnitude - exponent):.3g}e+{exponent}, "
                                 "beyond the largest float: the values would overflow (rescale the rewards)")

    def digest(self) -> str:
        """A content digest of the model: SHA-256 (hex) of its variables and their sizes,
        every factor's indices, children and table, and the discount.

        Two models have the same digest exactly when they define the same
        problem with the same variable names and order; names of factors,
        labels and the model's name do not enter.  Policy files and
        checkpoints store it to recognise the model they were made for.

        Examples
        --------
        >>> import decpomdp as dp
        >>> m = dp.models.dectiger()
        >>> len(m.digest()), m.digest() == dp.models.dectiger().digest()
        (64, True)
        >>> m.digest() == m.with_discount(0.95).digest()
        False
        """
        cached = self.__dict__.get("_digest")
        if cached is not None:
            return cached
        h = hashlib.sha256()

        def add(item):
            h.update(json.dumps(item).encode())
            h.update(b"\0")

        add(["decpomdp-model-digest/1", [[v.name, v.size] for v in self.variables_list()],
             [[a.name, a.action.name, a.observation.name] for a in self.agents]])
        for group in ("initial", "transitions", "observations", "rewards"):
            factors = getattr(self, group)
            add([group, len(factors)])
            for f in factors:
                add([list(f.inds), None if f.children is None else list(f.children), list(f.shape)])
                h.update(np.ascontiguousarray(f.data, dtype="<f8").tobytes())
        add(["discount", float(self.discount).hex()])
        value = h.hexdigest()
        object.__setattr__(self, "_digest", value)
        return value

    def _build_dbn(self) -> TwoSliceDBN:
        return TwoSliceDBN(
            {v.name: v for v in self.variables_list()},
            prior=self.initial,
            transition=self.transitions + self.observations,
            decisions=[a.action.name for a in self.agents],
        )

    # -- structure ----------------------------------------------------------------
    @property
    def n_agents(self) -> int:
        return len(self.agents)

    @property
    def dbn(self) -> TwoSliceDBN:
        """The model's two-slice DBN (actions as decision variables)."""
        return self._dbn

    def variables_list(self) -> list:
        """All variables: states, then each agent's action and observation."""
        out = list(self.states)
        for a in self.agents:
            out += [a.action, a.observation]
        return out

    def variable(self, name: str) -> Variable:
        """The variable called ``name`` (primes ignored)."""
        name = base_name(name)
        for v in self.variables_list():
            if v.name == name:
                return v
        raise KeyError(f"model {self.name} has no variable {name!r}")

    @property
    def n_states(self) -> int:
        """Number of joint states (product of state-variable sizes)."""
        return math.prod(v.size for v in self.states)  # a Python int: numpy's int64 wraps to 0 at 4**32

    def reward_ranges(self) -> list:
        """``(min, max)`` of each reward factor."""
        return [(float(f.data.min()), float(f.data.max())) for f in self.rewards]

    def reward_range(self) -> tuple:
        """``(min, max)`` of the total reward over states and joint actions.

        Exact when there is one reward factor; for several factors it is the
        sum of the per-factor bounds (a valid, possibly loose, range).
        """
        ranges = self.reward_ranges()
        return (sum(r[0] for r in ranges), sum(r[1] for r in ranges))

    def __getstate__(self) -> dict:
        # Derived objects (see decpomdp.models.cache) hold compiled plans
        # (closures); a copy sent to a worker process rebuilds its own.
        state = dict(self.__dict__)
        state.pop(STORE, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def with_discount(self, discount: float) -> "DecPOMDP":
        """A copy with another discount factor.

        Examples
        --------
        >>> import decpomdp as dp
        >>> dp.models.dectiger().with_discount(0.95).discount
        0.95
        """
        return dataclasses.replace(self, discount=discount)

    def __repr__(self) -> str:
        sizes = "x".join(str(v.size) for v in self.states)
        return f"DecPOMDP({self.name!r}, agents={self.n_agents}, states={sizes}, discount={self.discount})"
