"""A periodic start without joint trees: one agent's layer at a time, backed up at belief points
over (state, the other agents' nodes).

MBDP (:mod:`decpomdp.planners.mbdp`) ranks joint trees at belief points over states, so its
backups grow with ``width ** agents`` and the pipeline narrows its layers above two agents.
Here the other agents' nodes are part of the belief instead, and each backup is one agent's
best response to them (as in JESP), so a backup costs what one agent's choices cost:

* **Start**: the MBDP controller at the width MBDP affords (``width ** agents`` at most
  ``MAX_JOINT_TREES`` of :mod:`decpomdp.planners.periodic`), each layer padded to ``width`` nodes by
  repeating its nodes (unreached copies: the value is unchanged).
* **Belief points** are the controller's own: for agent ``i`` and layer ``m``, every edge into
  the layer (agent ``i``'s node ``j`` of layer ``m - 1`` and its observation ``o_i``; for layer
  0 also the start) carries the discounted occupancy over (state, the others' nodes of layer
  ``m``) that enters by it (:func:`edge_beliefs`).
* **The backup** at a belief is agent ``i``'s best node against the others' nodes of layer ``m``
  held fixed: for each action, the best successor per observation among layer ``m + 1``'s nodes
  with the controller's values: ``|A_i|`` contractions, no enumeration of
  the others' choices.
* **Selection**: ``width`` of the candidates (the best node at every edge's belief, and the
  layer's current nodes) chosen greedily to maximise the edges' occupancy-weighted values, and
  every edge of layer ``m - 1`` redirected to the chosen node best at its belief.  The new
  controller is evaluated exactly (iterated layer backups) and kept only where its value rises.

Rounds go over the layers, last to first, and the agents, until a round raises nothing.  The
joint values (``width ** agents x |S|`` per layer) are still computed: this search is bounded by
that table, not by the enumeration of joint trees.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..controllers import JointPolicy, periodic_from_choices
from ..files import check_memory
from ..inference import reward_scale
from ..inference.scale import discount_of
from ..runs import RunResult
from .em_starts import ImprovePlanner, check_growth
from .improve import GAIN_TOL  # a change is kept where it raises the exact value by more than this
from .mbdp import _Flat, _Gathered, _Periodic, _start, mbdp_search
from .periodic import MAX_JOINT_TREES, as_found, mbdp_fits, width_of
from .registry import builtin

#: Rounds over every layer and agent at most (a round that raises nothing ends the search).
DEFAULT_ROUNDS = 10


@dataclass(frozen=True)
class PointPeriodicResult:
    """What :func:`point_periodic_search` found.

    Attributes
    ----------
    policy : JointPolicy
        Deterministic periodic FSCs, ``layers * width`` nodes each.
    value : float
        Its exact value ``V(b0)`` (to the evaluation tolerance of the layer backups).
    start_value : float
        The value of the (padded) MBDP start.
    start_width : int
        The MBDP start's width.
    history : tuple of float
        The value after each accepted change.
    seconds : float
    """

    policy: JointPolicy
    value: float
    start_value: float
    start_width: int
    history: tuple
    seconds: float


def _widened(acts, succ, width: int):
    """Each agent's layers padded to ``width`` nodes by repeating nodes (the copies are entered by no
    edge, so the controller's value is unchanged)."""
    out_a, out_s = [], []
    for layer_a, layer_s in zip(acts, succ):
        out_a.append([np.resize(a, width) for a in layer_a])
        out_s.append([np.resize(s, (width, s.shape[1])) for s in layer_s])
    return out_a, out_s


def _joint_index(widths, parts):
    return np.ravel_multi_index(parts, widths)


def occupancies(flat: _Flat, layers: list, start: tuple, tol: float = 1e-12) -> list:
    """Per layer ``m``, the discounted occupancy ``D_m[q, s]`` (joint node ``q`` of layer ``m``,
    flattened, and state ``s``): the expected discounted number of steps spent there, starting
    in ``start`` with the state drawn from ``b0``.  ``layers`` are the :class:`_Gathered`
    tables of each layer."""
    M = len(layers)
    Q, S = layers[0].R.shape
    widths = layers[0].shape[:-1]
    init = np.zeros((Q, S))
    init[_joint_index(widths, [[s] for s in start])[0]] = flat.b0
    D = [np.zeros((Q, S)) for _ in range(M)]
    D[0] = init.copy()
    for _ in range(100000):
        for m in range(M - 1):
            D[m + 1] = flat.gamma * _forward(layers[m], D[m])
        new0 = init + flat.gamma * _forward(layers[M - 1], D[M - 1])
        change = np.abs(new0 - D[0]).max()
        D[0] = new0
        if change <= tol:
            break
    return D


def _flows(g: _Gathered, D: np.ndarray) -> np.ndarray:
    """``F[q, o, s']``: the occupancy ``D`` of a layer moved one step, by joint observation."""
    Y = np.einsum("qs,qst->qt", D, g.T)  # (Q, S')
    return Y[:, None, :] * g.O.transpose(0, 2, 1)  # (Q, JO, S')


def _forward(g: _Gathered, D: np.ndarray) -> np.ndarray:
    C = g.to_children
    if C is not None:
        return np.einsum("qs,qsp->ps", np.einsum("qs,qst->qt", D, g.T), C)
    return g.into_children @ _flows(g, D).reshape(-1, D.shape[1])


def edge_beliefs(flat: _Flat, layers: list, D: list, agent: int, m: int, start: tuple):
    """The edges into layer ``m`` of ``agent``'s controller, each with the discounted occupancy
    that enters by it: ``(edges, mass, beliefs)``.  ``edges[e]`` is ``(j, o)`` (from node ``j``
    of layer ``m - 1`` on observation ``o``; ``(-1, -1)`` for the start into layer 0), ``mass[e]``
    its total and ``beliefs[e]`` its normalised distribution over (the others' nodes of layer
    ``m``, flattened, and the state), shape ``(E, Q_others, S)``."""
    M = len(layers)
    prev = (m - 1) % M
    g = layers[prev]
    widths = g.shape[:-1]
    n = len(widths)
    others = [j for j in range(n) if j != agent]
    Q, S = g.R.shape
    grid = np.indices(widths).reshape(n, -1)  # (N, Q)
    F = flat.gamma * _flows(g, D[prev])  # (Q, JO, S')
    child = np.array(np.unravel_index(g.child, widths))  # (N, Q, JO): the next joint node per agent
    rest = [widths[j] for j in others]
    q_rest = np.ravel_multi_index([child[j] for j in others], rest) if others else np.zeros_like(g.child)
    Wi, Oi = widths[agent], flat.O[agent]
    E = np.zeros((Wi, Oi, int(np.prod(rest)) if rest else 1, S))
    j_of = np.broadcast_to(grid[agent][:, None], g.child.shape)
    o_of = np.broadcast_to(flat.obs_of[agent][None, :], g.child.shape)
    np.add.at(E, (j_of, o_of, q_rest), F)
    edges = [(j, o) for j in range(Wi) for o in range(Oi)]
    beliefs = E.reshape(Wi * Oi, -1, S)
    if m == 0:  # the start enters layer 0 too
        first = np.zeros((1,) + beliefs.shape[1:])
        idx = np.ravel_multi_index([[start[j]] for j in others], rest)[0] if others else 0
        first[0, idx] = flat.b0
        beliefs = np.concatenate([beliefs, first])
        edges.append((-1, -1))
    mass = beliefs.reshape(len(edges), -1).sum(axis=1)
    beliefs = beliefs / np.where(mass > 0, mass, 1.0)[:, None, None]
    return edges, mass, beliefs


class _AgentBackup:
    """One agent's choices at layer ``m`` against the others' nodes of that layer, with layer
    ``m + 1``'s joint values ``Vn``: each choice's value vector over (others' nodes, state)."""

    def __init__(self, flat: _Flat, acts_m, succ_m, Vn: np.ndarray, agent: int):
        self.flat, self.agent = flat, agent
        widths = [len(a) for a in acts_m]
        n = len(widths)
        self.others = [j for j in range(n) if j != agent]
        rest = [widths[j] for j in self.others]
        self.Qr = int(np.prod(rest)) if rest else 1
        grid = np.indices(rest).reshape(len(rest), -1) if rest else np.zeros((0, 1), dtype=np.intp)
        S, JO, Wn = flat.S, flat.JO, Vn.shape[agent]
        check_memory(8 * Wn * self.Qr * JO * S * 3, f"one agent's backup tables of {flat.model_name} "
                     f"({Wn} x {self.Qr} x {JO} x {S})", "use a smaller width", flat.memory_limit)
        self.S, self.Wn = S, Wn
        Vflat = Vn.reshape(-1, S)
        next_widths = Vn.shape[:-1]
        self.tables = []
        for a in range(flat.A[agent]):
            parts = []
            for j in range(n):
                if j == agent:
                    parts.append(np.full(self.Qr, a))
                else:
                    parts.append(acts_m[j][grid[self.others.index(j)]])
            ja = np.ravel_multi_index(parts, flat.A)  # (Qr,)
            T = flat.Tt[ja]  # (Qr, S, S')
            O = flat.Obs[ja]  # (Qr, S', JO)
            R = flat.R[:, ja].T  # (Qr, S)
            # The next joint node for agent i's successor k, the others' nodes and a joint observation.
            nxt = []
            for j in range(n):
                if j == agent:
                    nxt.append(np.arange(Wn)[:, None, None])
                else:
                    nxt.append(succ_m[j][grid[self.others.index(j)]][:, flat.obs_of[j]][None, :, :])
            child = np.ravel_multi_index(np.broadcast_arrays(*nxt), next_widths)  # (Wn, Qr, JO)
            Vg = Vflat[child]  # (Wn, Qr, JO, S')
            # Discounted continuation per (k, others, joint observation, state s), before the sum over o.
            cont = flat.gamma * np.einsum("qst,qto,kqot->kqos", T, O, Vg, optimize=True)  # (Wn, Qr, JO, S)
            per_obs = np.zeros((Wn, self.Qr, flat.O[agent], S))
            np.add.at(per_obs, (slice(None), slice(None), flat.obs_of[agent]), cont)
            self.tables.append((R, per_obs))  # per_obs[k, q, o_i, s]

    def best(self, beliefs: np.ndarray) -> list:
        """The best node (action, successor per observation) at each belief ``(B, Qr, S)``:
        ``[(value, action, successors)]``."""
        best = [(-np.inf, 0, None)] * len(beliefs)
        for a, (R, per_obs) in enumerate(self.tables):
            r = np.einsum("bqs,qs->b", beliefs, R)
            G = np.einsum("bqs,kqos->bok", beliefs, per_obs)  # (B, O_i, Wn)
            values = r + G.max(axis=2).sum(axis=1)
            maps = G.argmax(axis=2)
            best = [(v, a, mp) if v > cur[0] else cur for v, mp, cur in zip(values, maps, best)]
        return [(float(v), int(a), np.asarray(mp, dtype=np.intp)) for v, a, mp in best]

    def alpha(self, action: int, successors) -> np.ndarray:
        """The value vector over (others' nodes, state) of the node ``(action, successors)``."""
        R, per_obs = self.tables[action]
        o = np.arange(per_obs.shape[2])
        return R + per_obs[np.asarray(successors)[o], :, o, :].sum(axis=0)


def _select(values: np.ndarray, mass: np.ndarray, width: int) -> list:
    """Up to ``width`` columns of ``values[e, c]`` chosen greedily to maximise
    ``sum_e mass[e] * max_{c chosen} values[e, c]`` (the first: the best on its own)."""
    chosen: list = []
    current = np.full(values.shape[0], -np.inf)
    for _ in range(min(width, values.shape[1])):
        gains = (mass[:, None] * (np.maximum(current[:, None], values) - np.where(np.isfinite(current), current, 0)
                                  [:, None])).sum(axis=0)
        if chosen:
            gains[chosen] = -np.inf
        c = int(np.argmax(gains))
        if chosen and gains[c] <= 0:
            break
        chosen.append(c)
        current = np.maximum(current, values[:, c])
    return chosen


def _improve_layer(flat, acts, succ, layers, V, start, agent: int, m: int, width: int):
    """Agent ``agent``'s layer ``m`` rebuilt from its edges' beliefs and layer ``m - 1``'s edges
    redirected (see the module notes), ``layers`` the current controller's gathered tables: new
    ``(acts, succ)`` lists."""
    M = len(acts)
    D = occupancies(flat, layers, start)
    edges, mass, beliefs = edge_beliefs(flat, layers, D, agent, m, start)
    live = mass > 1e-14 * max(float(mass.max()), 1e-300)
    backup = _AgentBackup(flat, acts[m], succ[m], V[(m + 1) % M], agent)
    candidates = {}
    for k in range(width):  # the current nodes stay candidates
        candidates.setdefault((int(acts[m][agent][k]), tuple(int(x) for x in succ[m][agent][k])), None)
    for _, a, mp in backup.best(beliefs[live]):
        candidates.setdefault((a, tuple(int(x) for x in mp)), None)
    keys = list(candidates)
    alphas = np.stack([backup.alpha(a, mp) for a, mp in keys])  # (C, Qr, S)
    values = np.einsum("eqs,cqs->ec", beliefs, alphas)
    chosen = _select(values[live], mass[live], width)
    chosen += [chosen[k % len(chosen)] for k in range(width - len(chosen))]  # unreached copies
    new_a = np.array([keys[c][0] for c in chosen], dtype=np.intp)
    new_s = np.array([keys[c][1] for c in chosen], dtype=np.intp).reshape(width, -1)
    redirect = np.array([int(np.argmax(values[e, chosen])) for e in range(len(edges))], dtype=np.intp)
    acts = [list(layer) for layer in acts]
    succ = [list(layer) for layer in succ]
    acts[m][agent], succ[m][agent] = new_a, new_s
    prev = (m - 1) % M
    moved = succ[prev][agent].copy()
    for e, (j, o) in enumerate(edges):
        if j >= 0:
            moved[j, o] = redirect[e]
    succ[prev][agent] = moved
    return acts, succ


def point_periodic_search(model, layers: int, width: int, *, rounds: int = DEFAULT_ROUNDS, seed=0,
                          discount=None, memory_limit=None, clock=None, start_rounds: int = 2) -> PointPeriodicResult:
    """Periodic controllers of ``layers`` layers of ``width`` nodes per agent, from an MBDP start
    improved one agent's layer at a time (see the module notes).

    Parameters
    ----------
    model : DecPOMDP
        Any model whose flat joint tables fit the memory limit.
    layers : int
        The period ``M >= 2``.
    width : int
        Nodes per layer; the joint values of ``width ** agents`` nodes per layer must fit.
    rounds : int
        Rounds over every layer and agent at most (:data:`DEFAULT_ROUNDS`).
    seed : int or numpy.random.Generator
        The MBDP start's seed.
    discount : float, optional
    memory_limit : optional
        As :func:`decpomdp.files.check_memory`.
    clock : decpomdp.runs.Clock, optional
        No change begins after its deadline.
    start_rounds : int
        The MBDP start's rounds.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.get("dectiger:3")
    >>> r = point_periodic_search(m, 3, 5, rounds=1)  # 5 ** 3 = 125 joint nodes per layer
    >>> r.start_width, r.value >= r.start_value, [c.size for c in r.policy.controllers]
    (4, True, [15, 15, 15])
    >>> abs(r.value - dp.evaluate(m, r.policy)) < 1e-8
    True
    """
    t0 = time.perf_counter()
    for name, value, least in (("layers", layers, 2), ("width", width, 1), ("rounds", rounds, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
            raise ValueError(f"point_periodic_search: {name} must be an integer >= {least}, got {value!r}")
    gamma = discount_of(model, discount)
    n = model.n_agents
    w0 = width
    while w0 > 1 and w0 ** n > MAX_JOINT_TREES:  # the MBDP start's width, as the periodic planner's
        w0 -= 1
    search = mbdp_search(model, layers, w0, seed=seed, discount=gamma, rounds=start_rounds,
                         memory_limit=memory_limit, clock=clock)
    flat = _Flat(model, gamma, width, memory_limit)
    acts = [list(layer.actions) for layer in search.layers]
    succ = [list(layer.successors) for layer in search.layers]
    acts, succ = _widened(acts, succ, width)
    periodic = _Periodic(flat, acts, succ)
    V = periodic.values()
    start, value = _start(flat, V[0])
    start_value = value
    history = [value]
    for _ in range(rounds):
        improved = False
        for m in reversed(range(layers)):
            for agent in range(n):
                if clock is not None and clock.late():
                    break
                new_acts, new_succ = _improve_layer(flat, acts, succ, periodic.layers, V, start, agent, m, width)
                candidate = _Periodic(flat, new_acts, new_succ)
                new_V = candidate.values(V)
                new_start, new_value = _start(flat, new_V[0])
                if new_value > value + GAIN_TOL * max(1.0, abs(value)):
                    acts, succ, V, start, value = new_acts, new_succ, new_V, new_start, new_value
                    periodic = candidate
                    history.append(value)
                    improved = True
        if not improved or (clock is not None and clock.late()):
            break
    policy = JointPolicy([
        periodic_from_choices(np.stack([acts[m][i] for m in range(layers)]),
                              np.stack([succ[m][i] for m in range(layers)]), flat.A[i], start=start[i])
        for i in range(n)
    ])
    return PointPeriodicResult(policy, float(value), float(start_value), w0, tuple(history),
                               time.perf_counter() - t0)


#: The point-based periodic start's joint values per layer, ``width ** agents x |S|`` entries (and
#: its tables of ``width ** agents x |S| x |S|`` per layer), at most this: its width is cut to fit.
POINT_ENTRIES = 2 * 10 ** 7


@builtin("point-periodic")
@dataclass(frozen=True)
class PointPeriodicPlanner:
    """A periodic controller of ``layers`` layers of ``W + extra`` nodes (``W`` the largest of
    ``Settings.nodes``) by point-based backups of one agent's layer at a time
    (:func:`~decpomdp.planners.point_periodic_search`): not narrowed for the number
    of agents as the MBDP start is, only where its joint tables would pass ``POINT_ENTRIES``.
    The controller is the result (deterministic, evaluated exactly by its layers); a model whose
    flat joint tables do not fit gets the ``improve`` planner instead (growing by ``grow`` nodes).
    ``start_rounds`` are the MBDP start's rounds (with those of the periodic planner,
    :data:`~decpomdp.planners.periodic.PERIODIC_ROUNDS`, and the same seed and width, the start
    is that planner's MBDP controller, so the result is never below it).

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), algorithm="point-periodic", nodes=3, restarts=1)
    >>> round(r.value, 2), r.runs[0].planner, r.history[-1].phase
    (13.45, 'point-periodic', 'point-periodic')
    """

    layers: int = 3
    extra: int = 1
    grow: int = 0
    start_rounds: int = 2
    name = "point-periodic"

    def __post_init__(self):
        check_growth(self.grow, self.name)
        if isinstance(self.start_rounds, bool) or not isinstance(self.start_rounds, int) or self.start_rounds < 0:
            raise ValueError(f"{self.name} planner: start_rounds must be an integer >= 0, got {self.start_rounds!r}")

    def width_for(self, model, settings) -> int:
        """``W + extra``, narrower where the joint tables would pass ``POINT_ENTRIES``."""
        width = width_of(settings.nodes) + self.extra
        states = int(model.n_states)
        while width > 1 and width ** model.n_agents * states * (states + 1) > POINT_ENTRIES:
            width -= 1
        return width

    def describe(self, model, settings) -> str:
        """What a restart of this planner starts from and does (the solve's restart lines)."""
        return (f"a periodic controller of {self.layers} layers of {self.width_for(model, settings)} nodes by "
                "point-based backups of one agent's layer at a time, from an MBDP start")

    def sizes_note(self, model, settings) -> str | None:
        """Why its controllers' sizes are not ``Settings.nodes``."""
        width = self.width_for(model, settings)
        return f"a periodic controller has layers x width nodes, here {self.layers} x {width} = {self.layers * width}"

    def __call__(self, context) -> RunResult:
        model = context.model
        if not mbdp_fits(model):
            return ImprovePlanner(grow=self.grow)(context.fresh())
        try:
            search = point_periodic_search(model, self.layers, self.width_for(model, context.settings),
                                           seed=context.rng, discount=context.discount, clock=context.clock,
                                           start_rounds=self.start_rounds)
        except ValueError:  # the flat joint tables do not fit the memory (ResourceError)
            return ImprovePlanner(grow=self.grow)(context.fresh())
        return as_found(context, search, reward_scale(model, context.discount), self.name, self.name)


__all__ = ["POINT_ENTRIES", "PointPeriodicPlanner", "PointPeriodicResult", "edge_beliefs", "occupancies",
           "point_periodic_search"]
