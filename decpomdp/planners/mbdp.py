"""A finite-horizon start for EM: memory-bounded point-based search (MBDP) into periodic controllers.

Seuken & Zilberstein's MBDP (IJCAI 2007) builds, bottom up, at most
``width`` deterministic policy trees per agent per step, keeping of each
step's exhaustive backup the trees best for a few belief points.  Here the
trees of horizons ``H, ..., H-M+1`` become the layers of a periodic
controller (Pajarinen & Peltonen, NIPS 2011) whose last layer loops to layer
0, and rounds of point-based improvement follow.  Everything runs on the
flat joint tables of :func:`decpomdp.models.joint_tables`, for any number of
agents; :func:`mbdp_search` says what it returns.

* **The backup** is exhaustive but implicit: an agent's ``|A_i| *
  width^|O_i|`` candidate trees are never listed.  At a belief point and a
  joint action, the children maps of all agents but one are enumerated (up
  to ``max_maps`` combinations) and the remaining agent's child per
  observation is a best response, so the best joint tree is found exactly;
  above the bound, alternating best responses from the myopic maps and
  :data:`RESTARTS` random ones.
* **Belief points** of the trees of depth ``t`` are the state distribution
  at ``t`` under the joint MDP policy, then distributions along sampled
  trajectories of :data:`HEURISTICS` (QMDP, the MDP policy, random joint
  actions and, in the rounds, the current controller) at depths
  ``t + j M``, conditioned on the joint actions only: a distribution given
  observations no single agent holds makes trees open doors too early.
* **Kept trees**: the best joint tree at each point adds its agents' trees,
  then the second best at each point, and so on (up to ``RANKS * width``)
  until every agent has ``width``; the ranks give the sets the variety one
  belief cannot (at Dec-Tiger's uniform belief, listening then opening on
  one side is second best, and the optimal horizon-3 policy is made of such
  trees).
* **Closing the loop**: each last-layer node moves, per observation, to the
  layer-0 node best from the belief point it was selected at, jointly with
  the other agents' nodes selected there.
* **Rounds** rebuild the layers, last to first, as backups of the next layer
  with the periodic controller's values (iterated layer backups to
  :data:`EVALUATION_TOL`), the current controller among the heuristics; the
  exact value of every controller met is computed and the best returned, so
  rounds never lower the value.  Start nodes: layer 0's best joint node at ``b0``.

``python benchmarks/quality.py`` measures the starts this search gives the
pipeline (``benchmarks/results/quality.md``).
"""

from __future__ import annotations

import functools
import itertools
import numbers
import time
from dataclasses import dataclass

import numpy as np

from ..controllers import JointPolicy, periodic_from_choices
from ..files import check_memory
from ..models import joint_tables
from ..inference.bounds import mdp_action_values
from ..inference.scale import discount_of
from ..lazy import lazy_module

sp = lazy_module("scipy.sparse")

#: Enumerate the children maps of all agents but one exactly up to this many combinations.
DEFAULT_MAX_MAPS = 4096

#: Rounds of point-based improvement on the periodic controller (the search keeps the best
#: controller it meets, so a round never lowers the value).
DEFAULT_ROUNDS = 2

#: Random starts of the alternating best responses (besides the myopic one).
RESTARTS = 4

#: Joint trees ranked per belief point: up to this many times the width.
RANKS = 4

#: The belief points of layer m (trees of depth m) lie at depths m + j M, j < ROUND_DEPTHS.
ROUND_DEPTHS = 4

#: The most agents the search handles (einsum letters: two per agent).
MAX_AGENTS = 12

#: Trajectories sampled per heuristic and depth, per belief point wanted.
TRAJECTORIES = 2

#: Heuristics for the belief points.
HEURISTICS = ("qmdp", "mdp", "random", "policy")

#: Relative tolerance of the periodic evaluation (iterated layer backups).
EVALUATION_TOL = 1e-13


@dataclass(frozen=True)
class TreeLayer:
    """``width`` deterministic trees (or controller nodes) per agent.

    Attributes
    ----------
    actions : tuple of numpy.ndarray
        Per agent, the root action of each tree, shape ``(width,)``.
    successors : tuple of numpy.ndarray
        Per agent, ``successors[i][k, o]``: the child of tree ``k`` on
        observation ``o``, an index into the next layer.
    values : numpy.ndarray, shape ``(width,) * N + (S,)``
        The value of each joint tree at each state.
    """

    actions: tuple
    successors: tuple
    values: np.ndarray


@dataclass(frozen=True)
class MbdpResult:
    """What :func:`mbdp_search` found.

    Attributes
    ----------
    policy : JointPolicy
        One periodic FSC per agent (``layers * width`` nodes).
    value : float
        Its exact value ``V(b0)`` (as :func:`decpomdp.evaluate` gives it, to the
        evaluation tolerance :data:`EVALUATION_TOL`).
    finite_value : float
        The value at ``b0`` of the best joint tree of horizon ``horizon``.
    trees : tuple of TreeLayer
        ``trees[h - 1]``: the kept trees of horizon ``h`` (successors index
        ``trees[h - 2]``), values by backward induction.
    layers : tuple of TreeLayer
        The returned controller's layers; successors index the next layer
        (the last one layer 0); values are the periodic controller's.
    start : tuple of int
        Per agent, the start node within layer 0.
    history : tuple of float
        The exact value after closing the loop and after each round.
    seconds : float
    loop : tuple of (numpy.ndarray, int, tuple)
        How the returned controller's last layer closes its loop: for each
        belief point it does so at, ``(belief, joint action, children)``,
        ``children[i][o]`` the layer-0 node agent ``i`` moves to on
        observation ``o``: the best children at that belief for that joint
        action, layer 0's tree values (``trees`` at horizon ``H``, or the
        round's periodic values) as the continuation.
    """

    policy: JointPolicy
    value: float
    finite_value: float
    trees: tuple
    layers: tuple
    start: tuple
    history: tuple
    seconds: float
    loop: tuple = ()


def _count(value, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"mbdp: {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


class _Flat:
    """The flat joint model and the index tables the search uses."""

    def __init__(self, model, gamma: float, width: int, memory_limit):
        self.n = model.n_agents
        if self.n > MAX_AGENTS:
            raise ValueError(f"mbdp: {model.name} has {self.n} agents; the search handles at most {MAX_AGENTS}")
        self.A = [a.action.size for a in model.agents]
        self.O = [a.observation.size for a in model.agents]
        S, JA, JO = int(model.n_states), int(np.prod(self.A)), int(np.prod(self.O))
        Q = width ** self.n
        sizes = f"|S| = {S}, {JA} joint actions, {JO} joint observations, {self.n} agents, width {width}"
        advice = "MBDP needs a flat joint model of moderate size; start EM from a random periodic controller " \
                 "(decpomdp.controllers.periodic_fsc) instead"
        check_memory(8 * (2 * S * JA * S + 2 * JA * S * JO + 2 * S * JA + S),
                     f"the joint tables of {model.name} ({sizes})", advice, memory_limit)
        # The per-layer gathered tables (joint trees x states x states / observations) and a
        # backup's values of children (joint actions x joint observations x joint trees).
        check_memory(8 * Q * (S * (S + 2 * JO + 2) + JA * JO),
                     f"the joint-tree tables of {model.name} ({width}^{self.n} = {Q} joint trees, {sizes})",
                     "use a smaller width", memory_limit)
        self.b0, T, self.Obs, self.R = joint_tables(model)
        self.Tt = np.ascontiguousarray(T.transpose(1, 0, 2))  # (JA, S, S')
        self.ObsT = np.ascontiguousarray(self.Obs.transpose(0, 2, 1))  # (JA, JO, S')
        self.S, self.JA, self.JO, self.gamma, self.memory_limit = S, JA, JO, gamma, memory_limit
        self.act_of = np.array(np.unravel_index(np.arange(JA), self.A))  # (N, JA)
        self.obs_of = np.array(np.unravel_index(np.arange(JO), self.O))  # (N, JO)
        self.model_name = model.name


# -- the MDP heuristic --------------------------------------------------------------------------------------------
def _mdp_q(flat: _Flat) -> np.ndarray:
    """The joint MDP's optimal action values ``Q(s, a)`` (the QMDP and MDP heuristics' values)."""
    return mdp_action_values(flat.R, flat.Tt, flat.gamma)[0]


# -- belief points ------------------------------------------------------------------------------------------------
def _marginal(flat: _Flat, mdp: np.ndarray, depth: int) -> np.ndarray:
    b = flat.b0
    P = flat.Tt[mdp.argmax(axis=1), np.arange(flat.S), :]  # (S, S'): the chain under the MDP policy
    for _ in range(depth):
        b = b @ P
    return b


def _sample(flat: _Flat, rng, heuristic: str, n: int, depths, mdp, controller=None) -> list:
    """State distributions at ``depths`` along ``n`` trajectories of ``heuristic``, given the joint
    actions only (a distribution conditioned on observations no single agent holds makes trees
    open doors too early)."""
    S = flat.S
    b = np.broadcast_to(flat.b0, (n, S)).copy()
    s = (rng.random(n)[:, None] > np.cumsum(flat.b0)[None, :]).sum(axis=1).clip(0, S - 1)
    if controller is not None:
        acts, succ, start, M = controller
        node = np.tile(np.asarray(start), (n, 1))  # (n, N) nodes within the current layer
    out = []
    depths = sorted(set(depths))
    for t in range(max(depths) + 1):
        if t in depths:
            out.append(b.copy())
        if t == max(depths):
            break
        if heuristic == "mdp":
            a = mdp.argmax(axis=1)[s]
        elif heuristic == "qmdp":
            a = (b @ mdp).argmax(axis=1)
        elif heuristic == "random":
            a = rng.integers(flat.JA, size=n)
        else:
            m = t % M
            a = np.ravel_multi_index([acts[m][i][node[:, i]] for i in range(flat.n)], flat.A)
        nxt = flat.Tt[a, s, :]  # (n, S')
        s = (rng.random(n)[:, None] > np.cumsum(nxt, axis=1)).sum(axis=1).clip(0, S - 1)
        po = flat.Obs[a, s, :]  # (n, JO)
        o = (rng.random(n)[:, None] > np.cumsum(po, axis=1)).sum(axis=1).clip(0, flat.JO - 1)
        prior = np.empty_like(b)
        for x in np.unique(a):  # one product per joint action taken
            rows = a == x
            prior[rows] = b[rows] @ flat.Tt[x]
        b = prior / prior.sum(axis=1, keepdims=True)
        if controller is not None:
            m = t % M
            node = np.stack([succ[m][i][node[:, i], flat.obs_of[i][o]] for i in range(flat.n)], axis=1)
    return out


def _unique(points, limit: int) -> np.ndarray:
    kept: list = []
    for p in points:
        if not any(np.abs(p - q).max() < 1e-9 for q in kept):
            kept.append(p)
        if len(kept) == limit:
            break
    return np.array(kept)


def _belief_points(flat, rng, count, heuristics, mdp, depths, controller=None) -> np.ndarray:
    """``count`` belief points (fewer if duplicates): the MDP marginal at the first depth, then
    samples of each (heuristic, depth) in turn."""
    points = [_marginal(flat, mdp, depths[0])]
    usable = [h for h in heuristics if h != "policy" or controller is not None]
    by_heuristic = [_sample(flat, rng, h, TRAJECTORIES * count, depths, mdp, controller) for h in usable]
    groups = [by_heuristic[k][j] for j in range(len(depths)) for k in range(len(usable))]
    for k in range(TRAJECTORIES * count):
        points += [g[k] for g in groups]
    return _unique(points, count)


# -- the implicit exhaustive backup -------------------------------------------------------------------------------
_MAPS: dict = {}


def _all_maps(k: int, o: int) -> np.ndarray:
    """All ``k ** o`` maps from ``o`` observations to ``k`` children, one-hot: ``(k**o, o, k)``."""
    key = (k, o)
    if key not in _MAPS:
        maps = np.array(list(itertools.product(range(k), repeat=o)), dtype=np.intp).reshape(-1, o)
        _MAPS[key] = np.eye(k)[maps]
    return _MAPS[key]


def _letters(n: int):
    """Per agent, its (observation, child) einsum letters; 'a', 'b' and capitals are batch letters."""
    base = "cdefghijklmnopqrstuvwxyz"
    return [(base[2 * i], base[2 * i + 1]) for i in range(n)]


class _Backup:
    """The best joint tree for belief points, over the next layer's trees with values ``Vn``."""

    def __init__(self, flat: _Flat, Vn: np.ndarray, rng, max_maps: int):
        self.flat, self.rng, self.max_maps = flat, rng, max_maps
        self.K = list(Vn.shape[:-1])
        self.Vn = Vn.reshape(-1, flat.S)  # (Q', S)
        n = flat.n
        self.letters = _letters(n)
        # Rotations: each agent whose partners' maps can be enumerated within max_maps is
        # once the free agent (its children chosen per observation as a best response).
        self.rotations = []
        for free in range(n):
            others = [j for j in range(n) if j != free]
            combos = 1
            for j in others:
                combos *= self.K[j] ** flat.O[j]
            if combos <= max_maps:
                check_memory(8 * combos * flat.O[free] * self.K[free] * 2,
                             f"the children maps of {flat.model_name} ({combos} combinations)",
                             "lower max_maps", flat.memory_limit)
                self.rotations.append((free, others, [_all_maps(self.K[j], flat.O[j]) for j in others]))
        self.exact = bool(self.rotations)
        order = [ax for i in range(n) for ax in (1 + i, 1 + n + i)]
        self.order = [0] + order  # (JA, O_1, K_1, ..., O_N, K_N)

    def interleaved(self, b: np.ndarray) -> tuple:
        """``r[a]`` and ``W[a, o_1, k_1, ..., o_N, k_N]`` for belief ``b``."""
        f = self.flat
        bT = b @ f.Tt  # (JA, S')
        X = bT[:, None, :] * f.ObsT  # (JA, JO, S')
        W = f.gamma * (X @ self.Vn.T)  # (JA, JO, Q')
        W = W.reshape([f.JA] + f.O + self.K).transpose(self.order)
        return b @ f.R, W

    def best(self, b: np.ndarray, actions=None, top: int = 1) -> list:
        """The ``top`` best joint trees at ``b``, best first: ``(value, joint action, maps per agent)``
        (``actions``: the joint actions allowed, all by default).  The exact backup ranks the
        choices of the enumerated agents' maps (with the free agent's best response to each);
        the alternating best responses rank their distinct local optima."""
        r, W = self.interleaved(b)
        candidates = list(range(self.flat.JA)) if actions is None else [int(a) for a in actions]
        found = []
        if self.exact:
            seen = set()
            for rotation in self.rotations:
                for a in candidates:
                    for v, maps in self._exact(W[a], top, *rotation):
                        key = (a,) + tuple(tuple(int(y) for y in m) for m in maps)
                        if key not in seen:
                            seen.add(key)
                            found.append((r[a] + v, a, maps))
        else:
            cand = np.asarray(candidates, dtype=np.intp)
            totals, maps = self._ascent(W[cand])  # (B, R), per agent (B, R, O_i)
            seen = set()
            for x in np.argsort(-(totals + r[cand][:, None]), axis=None, kind="stable"):
                k, j = np.unravel_index(x, totals.shape)
                key = (int(cand[k]),) + tuple(tuple(int(y) for y in m[k, j]) for m in maps)
                if key not in seen:
                    seen.add(key)
                    found.append((r[cand[k]] + totals[k, j], int(cand[k]), [m[k, j] for m in maps]))
                if len(found) == top:
                    break
        found.sort(key=lambda c: -c[0])  # stable: ties keep the lower joint action
        return [(float(v), a, maps) for v, a, maps in found[:top]]

    def _exact(self, Wa: np.ndarray, top: int, free: int, others: list, onehot: list) -> list:
        f, n = self.flat, self.flat.n
        G = Wa
        names = [x for i in range(n) for x in (("o", i), ("k", i))]  # G's axes; enumerated agents become ("p", j)
        for j, E in zip(others, onehot):
            G = np.tensordot(G, E, axes=([names.index(("o", j)), names.index(("k", j))], [1, 2]))
            names = [x for x in names if x not in (("o", j), ("k", j))] + [("p", j)]
        G = G.transpose([names.index(("p", j)) for j in others] + [names.index(("o", free)), names.index(("k", free))])
        # G: (P_others..., O_free, K_free)
        Of, Kf = f.O[free], self.K[free]
        G = G.reshape(-1, Of, Kf)
        totals = G.max(axis=2).sum(axis=1)
        order = np.argsort(-totals, kind="stable")[:top]
        out = []
        for p in order:
            maps = [None] * n
            maps[free] = G[p].argmax(axis=1)
            if others:
                idx = np.unravel_index(int(p), [self.K[j] ** f.O[j] for j in others])
                for j, E, q in zip(others, onehot, idx):
                    maps[j] = E[q].argmax(axis=1)
            out.append((float(totals[p]), maps))
        return out

    def _ascent(self, W: np.ndarray) -> tuple:
        """Alternating best responses, batched over joint actions ``W.shape[0]`` and restarts:
        the values ``(B, R)`` and the maps per agent ``(B, R, O_i)``."""
        f, n, L = self.flat, self.flat.n, self.letters
        B, R = W.shape[0], RESTARTS + 1
        maps = [self.rng.integers(self.K[i], size=(B, R, f.O[i])) for i in range(n)]
        axes = "".join(o + k for o, k in L)
        for i in range(n):  # restart 0: the myopic maps (the others uniform)
            o, k = L[i]
            maps[i][:, 0] = np.einsum(f"b{axes}->b{o}{k}", W).argmax(axis=2)
        onehot = [np.eye(self.K[i])[m] for i, m in enumerate(maps)]  # (B, R, O_i, K_i)
        for _ in range(100):
            changed = False
            for i in range(n):
                o, k = L[i]
                terms = [f"b{axes}"] + [f"ba{L[j][0]}{L[j][1]}" for j in range(n) if j != i]
                ops = [W] + [onehot[j] for j in range(n) if j != i]
                G = np.einsum(",".join(terms) + f"->ba{o}{k}", *ops, optimize="greedy")
                new = G.argmax(axis=3)
                if (new != maps[i]).any():
                    changed = True
                    maps[i] = new
                    onehot[i] = np.eye(self.K[i])[new]
            if not changed:
                break
        terms = [f"b{axes}"] + [f"ba{o}{k}" for o, k in L]
        totals = np.einsum(",".join(terms) + "->ba", W, *onehot, optimize="greedy")  # (B, R)
        return totals, maps


# -- layers -------------------------------------------------------------------------------------------------------
class _Gathered:
    """A layer's tables gathered per joint tree, for repeated backups with new continuation values."""

    def __init__(self, flat: _Flat, actions, successors, next_widths):
        n = flat.n
        widths = [len(a) for a in actions]
        grid = np.indices(widths).reshape(n, -1)  # (N, Q): each agent's tree in each joint tree
        ja = np.ravel_multi_index([actions[i][grid[i]] for i in range(n)], flat.A)  # (Q,)
        self.child = np.ravel_multi_index(
            [successors[i][grid[i][:, None], flat.obs_of[i][None, :]] for i in range(n)], next_widths)  # (Q, JO)
        self.R = flat.R[:, ja].T  # (Q, S)
        self.T = flat.Tt[ja]  # (Q, S, S')
        self.O = flat.Obs[ja]  # (Q, S', JO)
        self.shape = tuple(widths) + (flat.S,)
        self.gamma = flat.gamma
        self.children = int(np.prod(next_widths))  # joint nodes of the next layer

    @functools.cached_property
    def into_children(self):
        """The sparse ``(Q', Q x JO)`` 0/1 matrix summing rows over (joint node, joint observation)
        into the joint node each leads to: ``into_children @ F.reshape(Q * JO, -1)`` adds the
        rows in (node, observation) order, as ``numpy.add.at(out, child, F)`` does, much faster."""
        edges = self.child.size
        return sp.csr_matrix((np.ones(edges), (self.child.ravel(), np.arange(edges))), shape=(self.children, edges))

    @functools.cached_property
    def to_children(self):
        """``C[q, s', q']``: the probability of observations leading joint node ``q`` to ``q'`` from
        state ``s'`` (the observation table summed over the observations into each child), where
        children are fewer than joint observations, so that a backup touches fewer entries; else None."""
        Q, JO = self.child.shape
        rows = self.children
        if rows > JO:
            return None
        check_memory(8 * Q * JO * rows, f"the map of {Q:,} joint nodes' {JO:,} joint observations to {rows:,} children",
                     "use narrower layers")
        lead = np.zeros((Q, JO, rows))
        lead[np.arange(Q)[:, None], np.arange(JO)[None, :], self.child] = 1.0
        return np.einsum("qso,qop->qsp", self.O, lead)

    def values(self, Vn: np.ndarray) -> np.ndarray:
        S = self.R.shape[1]
        C = self.to_children
        if C is not None:
            inner = np.einsum("qsp,ps->qs", C, Vn.reshape(-1, S))  # (Q, S')
        else:
            G = Vn.reshape(-1, S)[self.child]  # (Q, JO, S')
            inner = (self.O * G.transpose(0, 2, 1)).sum(axis=2)  # (Q, S')
        return (self.R + self.gamma * (self.T @ inner[:, :, None])[:, :, 0]).reshape(self.shape)


def _select(flat, backup: _Backup, beliefs, width: int):
    """Per agent, up to ``width`` distinct trees best for the belief points, in their order;
    and per agent and tree, the belief point and the joint action it was selected at.

    First the best joint tree at each point; then, while an agent has fewer than
    ``width`` trees, the second best at each point, the third, ... (see the module notes)."""
    n = flat.n
    chosen = [[] for _ in range(n)]
    origin = [[] for _ in range(n)]
    ranked = [backup.best(b, top=RANKS * width) for b in beliefs]
    for rank in range(RANKS * width):
        for p, candidates in enumerate(ranked):
            if rank >= len(candidates):
                continue
            _, ja, maps = candidates[rank]
            for i in range(n):
                key = (int(flat.act_of[i][ja]), tuple(int(x) for x in maps[i]))
                if key not in chosen[i] and len(chosen[i]) < width:
                    chosen[i].append(key)
                    origin[i].append((p, ja))
            if all(len(c) == width for c in chosen):
                break
        else:
            continue
        break
    for i in range(n):  # pad by repeating the first trees
        for k in range(width - len(chosen[i])):
            chosen[i].append(chosen[i][k])
            origin[i].append(origin[i][k])
    actions = tuple(np.array([a for a, _ in c], dtype=np.intp) for c in chosen)
    successors = tuple(np.array([m for _, m in c], dtype=np.intp).reshape(width, flat.O[i])
                       for i, c in enumerate(chosen))
    return actions, successors, origin


def _rewire(flat, backup: _Backup, beliefs, layer_actions, layer_successors, origin):
    """Close the loop: new successors for each node, at the belief point it was selected at,
    with the joint action selected there kept (see the module notes)."""
    n = flat.n
    succ = [s.copy() for s in layer_successors]
    solved: dict = {}
    for i in range(n):
        for k, (p, ja) in enumerate(origin[i]):
            if (p, ja) not in solved:
                solved[(p, ja)] = backup.best(beliefs[p], actions=[ja])[0][2]
            succ[i][k] = solved[(p, ja)][i]
    loop = tuple((beliefs[p], int(ja), tuple(np.array(m) for m in maps)) for (p, ja), maps in solved.items())
    return tuple(layer_actions), tuple(succ), loop


class _Periodic:
    """Exact values of a deterministic periodic joint controller by iterated layer backups."""

    def __init__(self, flat: _Flat, actions, successors):
        M, self.flat = len(actions), flat
        widths = [len(a) for a in actions[0]]
        self.layers = [_Gathered(flat, actions[m], successors[m], widths) for m in range(M)]

    def values(self, V0=None) -> list:
        """Per layer, the values ``(width,) * N + (S,)``, with an error of at most
        ``EVALUATION_TOL * max|R| / (1 - g)``: a sweep of the M layers contracts by
        ``c = g^M``, so a change ``d`` leaves an error of at most ``d c / (1 - c)``."""
        f, M = self.flat, len(self.layers)
        span = float(np.abs(f.R).max()) / (1.0 - f.gamma) or 1.0
        c = f.gamma ** M
        V = [np.zeros(self.layers[0].shape) for _ in range(M)] if V0 is None else [v.copy() for v in V0]
        for _ in range(100000):
            old = V[0]
            for m in reversed(range(M)):
                V[m] = self.layers[m].values(V[(m + 1) % M])
            if np.abs(V[0] - old).max() * c / (1.0 - c) <= EVALUATION_TOL * span:
                break
        return V


def _start(flat, V0: np.ndarray) -> tuple:
    at_b0 = V0 @ flat.b0
    idx = np.unravel_index(int(np.argmax(at_b0)), at_b0.shape)
    return tuple(int(x) for x in idx), float(at_b0[idx])


def mbdp_search(model, layers: int, width: int, *, horizon: int | None = None, belief_points: int | None = None,
                rounds: int = DEFAULT_ROUNDS, heuristics=HEURISTICS, epsilon: float = 0.0, seed=0,
                max_maps: int = DEFAULT_MAX_MAPS, discount=None, memory_limit=None, clock=None) -> MbdpResult:
    """MBDP trees of horizon ``horizon`` turned into periodic controllers (see the module notes).

    Parameters
    ----------
    model : DecPOMDP
        Any model whose flat joint tables fit the memory limit.
    layers, width : int
        The periodic controllers' period ``M`` and nodes per layer (at most
        ``width`` trees per agent and step).
    horizon : int, optional
        The trees' horizon ``H >= layers`` (default ``layers``); layer ``m``
        holds the trees of horizon ``H - m``.
    belief_points : int, optional
        Belief points per step (default ``3 * width + 2``).
    rounds : int
        Rounds of point-based improvement of the periodic controller (default
        :data:`DEFAULT_ROUNDS`; 0: the MBDP trees with the loop closed, as they are).
    heuristics : sequence of str
        Among ``"qmdp"``, ``"mdp"``, ``"random"``, ``"policy"`` (the last in the rounds only).
    epsilon : float in [0, 1)
        Mix the returned tables with the uniform ones within the periodic
        structure (:func:`decpomdp.controllers.periodic_from_choices`); 0 returns
        deterministic controllers (a fixed point of EM).
    seed : int or numpy.random.Generator
        The search is a function of the seed.
    max_maps : int
        The exact backup's bound (see the module notes).
    discount : float, optional
        Overrides the model's; must lie in (0, 1).
    memory_limit : optional
        As :func:`decpomdp.files.check_memory`.
    clock : decpomdp.runs.Clock, optional
        No round begins after its deadline (the best controller so far is
        returned; the trees and the first loop always run).

    Returns
    -------
    MbdpResult

    Raises
    ------
    ValueError
        For parameters out of range or more than :data:`MAX_AGENTS` agents;
        :class:`~decpomdp.files.ResourceError` (a ``ValueError``) when the joint
        tables or the joint-tree tables would exceed the memory limit, naming the
        sizes; :class:`~decpomdp.inference.EvaluationError` for a discount outside (0, 1).

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = mbdp_search(dp.models.dectiger(), layers=3, width=2, rounds=0, seed=0)
    >>> len(r.trees), [c.size for c in r.policy.controllers], r.history[0] == r.value
    (3, [6, 6], True)
    >>> abs(r.value - dp.evaluate(dp.models.dectiger(), r.policy)) < 1e-8
    True
    """
    t0 = time.perf_counter()
    M, K = _count(layers, "layers"), _count(width, "width")
    H = M if horizon is None else _count(horizon, "horizon")
    if H < M:
        raise ValueError(f"mbdp: the horizon ({H}) must be at least the number of layers ({M})")
    P = 3 * K + 2 if belief_points is None else _count(belief_points, "belief_points")
    rounds = _count(rounds, "rounds", 0)
    max_maps = _count(max_maps, "max_maps")
    heuristics = tuple(heuristics)
    unknown = [h for h in heuristics if h not in HEURISTICS]
    if unknown or not [h for h in heuristics if h != "policy"]:
        raise ValueError(f"mbdp: heuristics must be among {HEURISTICS}, with one other than 'policy'; got {heuristics}")
    if not (isinstance(epsilon, numbers.Real) and 0.0 <= float(epsilon) < 1.0):
        raise ValueError(f"mbdp: epsilon must be a number in [0, 1), got {epsilon!r}")
    gamma = discount_of(model, discount)
    rng = np.random.default_rng(seed)
    flat = _Flat(model, gamma, K, memory_limit)
    n = flat.n
    mdp = _mdp_q(flat)

    # Bottom up: trees of horizon 1..H, the trees of horizon h chosen at depth H - h.
    Vn = np.zeros((1,) * n + (flat.S,))
    trees, beliefs_at = [], {}
    for h in range(1, H + 1):
        # The trees of depth t serve at t, t + M, t + 2M, ... in the periodic controller.
        beliefs = _belief_points(flat, rng, P, [x for x in heuristics if x != "policy"], mdp,
                                 [H - h + j * M for j in range(ROUND_DEPTHS)])
        backup = _Backup(flat, Vn, rng, max_maps)
        acts, succ, origin = _select(flat, backup, beliefs, K)
        Vn = _Gathered(flat, acts, succ, Vn.shape[:-1]).values(Vn)
        trees.append(TreeLayer(acts, succ, Vn))
        beliefs_at[h] = (beliefs, origin)
    _, finite_value = _start(flat, trees[-1].values)

    # The periodic controller: layer m <- horizon H - m; the last layer loops to layer 0.
    acts = [trees[H - 1 - m].actions for m in range(M)]
    succ = [trees[H - 1 - m].successors for m in range(M)]
    last = H - M + 1
    beliefs, origin = beliefs_at[last]
    acts[M - 1], succ[M - 1], loop = _rewire(flat, _Backup(flat, trees[H - 1].values, rng, max_maps), beliefs,
                                             acts[M - 1], succ[M - 1], origin)
    V = _Periodic(flat, acts, succ).values()
    start, value = _start(flat, V[0])
    best = (value, list(acts), list(succ), list(V), start, loop)
    history = [value]

    for _ in range(rounds):
        if clock is not None and clock.late():
            break
        # Each round starts from the best controller so far (a failed round is a new try).
        _, acts, succ, V, start, _ = best
        acts, succ, V = list(acts), list(succ), list(V)
        controller = (tuple(acts), tuple(succ), start, M) if "policy" in heuristics else None
        for m in reversed(range(M)):
            beliefs = _belief_points(flat, rng, P, heuristics, mdp, [m + j * M for j in range(ROUND_DEPTHS)],
                                     controller)
            backup = _Backup(flat, V[(m + 1) % M], rng, max_maps)
            acts[m], succ[m], origin = _select(flat, backup, beliefs, K)
            V[m] = _Gathered(flat, acts[m], succ[m], V[(m + 1) % M].shape[:-1]).values(V[(m + 1) % M])
            if m == M - 1:
                last_beliefs, last_origin = beliefs, origin
        # Layer 0 changed under the last layer's successors: close the loop again.
        acts[M - 1], succ[M - 1], loop = _rewire(flat, _Backup(flat, V[0], rng, max_maps), last_beliefs,
                                                 acts[M - 1], succ[M - 1], last_origin)
        V = _Periodic(flat, acts, succ).values(V)
        start, value = _start(flat, V[0])
        history.append(value)
        if value > best[0]:
            best = (value, list(acts), list(succ), list(V), start, loop)

    value, acts, succ, V, start, loop = best
    policy = JointPolicy([
        periodic_from_choices(np.stack([acts[m][i] for m in range(M)]), np.stack([succ[m][i] for m in range(M)]),
                              flat.A[i], start=start[i], epsilon=float(epsilon))
        for i in range(n)
    ])
    layers_out = tuple(TreeLayer(tuple(acts[m]), tuple(succ[m]), V[m]) for m in range(M))
    return MbdpResult(policy, float(value), float(finite_value), tuple(trees), layers_out, start, tuple(history),
                      time.perf_counter() - t0, loop)


def mbdp_start(model, layers: int, width: int, **options) -> JointPolicy:
    """A joint policy of periodic FSCs from MBDP trees, to start EM from (see :func:`mbdp_search`).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> start = mbdp_start(m, layers=3, width=2, seed=0)
    >>> from decpomdp.controllers import check_periodic
    >>> [check_periodic(c, width=2) for c in start.controllers]
    [3, 3]
    >>> dp.evaluate(m, start) > -20  # better than always listening
    True
    """
    return mbdp_search(model, layers, width, **options).policy
