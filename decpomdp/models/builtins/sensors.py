"""Sensor-network target tracking on any graph, the standard ND-POMDP benchmark.

Nair, Varakantham, Tambe & Yokoo (AAAI 2005) introduced the domain; Kumar &
Zilberstein (AAMAS 2009) and Kumar, Zilberstein & Toussaint (IJCAI 2011)
scaled it to the 5P, 7H, 11-helix, 15-3D and 20D configurations.  Sensors are
the nodes of a graph; between two neighbouring sensors lies a *cell* (one per
edge).  Targets move among cells.  Each sensor scans one adjacent cell per
step (or idles); a target is tracked when **both** sensors of its cell scan it
in the same step, and every scan costs.  Observations are local and noisy.

The model is declared with its locality visible:

* one state variable per target (``t0, t1, ...``): "elsewhere" (optional,
  value 0) or one of the cells of its territory, moving by its own chain,
  independent of the actions;
* per sensor, ``P(o_i' | a_i, t_k' for the targets that can enter a cell it
  can scan)``;
* one reward factor per edge (cell) over its two sensors' actions and the
  targets that can occupy it; the scan cost of a sensor is charged to the
  cell it scans, so no other reward factors are needed.

Constants and their sources
---------------------------
``p_detect = 0.8``, ``p_false = 0.1``
    SDM'Studio's expanded benchmark files (FORMAT.md section 7): a sensor
    scanning a cell sees "target" w.p. 0.8 when a target is there, 0.1
    otherwise; a sensor that is off sees "no target" w.p. 1.
``p_stay = 0.3``, cycle motion, an "elsewhere" value
    The same files' 7H, 11, 15-mod and 15-3D chains: each target cycles
    elsewhere -> cell 1 -> ... -> cell k -> elsewhere, staying w.p. 0.3 and
    advancing w.p. 0.7 (the 4- and 5-agent files use arbitrary matrices;
    pass ``chains`` to reproduce them).
``target_reward = 80``
    SDM'Studio's compact 5P/11H/15-3d/20D files list ``T:80 0`` per target,
    read (FORMAT.md section 9, "not backed by code") as 80 when the target's
    cell is jointly scanned and 0 otherwise.  The expanded files pay 45/35,
    63/49 or 90/70 per target; :func:`layout` graphs carry those values in
    ``graph.graph["target_rewards"]`` and they are used when
    ``target_reward`` is ``None``.
``scan_cost = 1``
    **Our choice.**  The papers charge for scanning (as recalled, not checked
    against their text here); the compact files list ``Penalty:-1`` and
    ``Recharge:-1`` without defining them, and the expanded files charge
    nothing (their unmatched reward is 0).  ``scan_cost=0`` matches the
    expanded files.
``idle = True``
    Nair et al.'s sensors can turn off; the expanded files give an "off"
    action only to sensors with one neighbour (``idle="leaves"``).
``start = None``
    Uniform over each target's values (our choice; the files start from one
    state).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ...dbn import Factor, Variable, base_name
from ..model import Agent, DecPOMDP
from ...lazy import lazy_module

nx = lazy_module("networkx")

NO_TARGET, TARGET = 0, 1
OBSERVATIONS = ("no-target", "target")
ELSEWHERE = "elsewhere"

# ---------------------------------------------------------------------------------
# literature layouts

#: The benchmark configurations as the SDM'Studio expanded files draw them
#: (their ``Network`` matrices; node = agent index) with each target's
#: territory in the order its chain visits the cells, and the per-target
#: rewards of those files.  20D has no expanded file: its edges and targets
#: are the compact file's (``e0 .. e29``, targets in the cycle order of their
#: moves).  We could not compare them with the papers' figures; the shapes
#: fit the names (5P a "P", 7H an "H", 20D a dodecahedron), the compact 5P
#: and 11H files draw isomorphic graphs, but the compact 15-3d file draws a
#: different tree than example15-3D (FORMAT.md section 9): ours is the one
#: that comes with complete tables.
LAYOUTS = {
    "5P": dict(
        edges=[(0, 1), (1, 2), (1, 4), (2, 3), (3, 4)],
        targets=[[(0, 1), (1, 4), (3, 4)], [(1, 2), (2, 3)]],
        target_rewards=[45.0, 35.0],
        source="example5P_3-1.ndpomdp (a 4-cycle 1-2-3-4 with sensor 0 attached to 1: the 'P')",
    ),
    "7H": dict(
        edges=[(0, 2), (1, 4), (2, 3), (2, 5), (3, 4), (4, 6)],
        targets=[[(3, 4), (4, 6)], [(0, 2), (2, 3), (2, 5)]],
        target_rewards=[35.0, 45.0],
        source="example7H_3-1.ndpomdp (uprights 0-2-5 and 1-4-6 joined by the bar 2-3-4: the 'H')",
    ),
    "11-helix": dict(
        edges=[(0, 4), (1, 4), (1, 5), (2, 5), (2, 6), (3, 6), (4, 7), (4, 8), (5, 8), (5, 9), (6, 9), (6, 10)],
        targets=[
            [(2, 5), (5, 9), (6, 9), (2, 6), (3, 6), (6, 10)],
            [(4, 7), (0, 4), (1, 4), (4, 8), (5, 8), (1, 5)],
        ],
        target_rewards=[49.0, 63.0],
        source="example11_3-1.ndpomdp (hubs 4, 5, 6 between rows 0-3 and 7-10)",
    ),
    "15-3D": dict(
        edges=[
            (0, 3), (1, 3), (2, 6), (3, 7), (4, 8), (5, 6), (6, 7), (6, 10), (7, 8), (7, 11), (8, 9), (8, 12),
            (11, 13), (11, 14),
        ],
        targets=[
            [(11, 13), (11, 14), (8, 12), (8, 9), (4, 8)],
            [(1, 3), (0, 3), (3, 7), (7, 8), (7, 11), (6, 7), (2, 6), (5, 6), (6, 10)],
        ],
        target_rewards=[70.0, 90.0],
        source="example15-3D_3-1.ndpomdp (a tree: the compact 15-3d file draws a different, non-isomorphic tree)",
    ),
    "20D": dict(
        edges=[
            (0, 1), (1, 2), (2, 3), (3, 4), (4, 0), (1, 5), (2, 13), (3, 11), (4, 9), (0, 7), (5, 14), (14, 13),
            (12, 13), (11, 12), (10, 11), (9, 10), (8, 9), (7, 8), (6, 7), (6, 16), (14, 15), (12, 19), (10, 18),
            (8, 17), (15, 16), (15, 19), (18, 19), (17, 18), (16, 17), (5, 6),
        ],
        # compact 20D's T0..T5 as edge indices, in the order the moves visit them
        targets=[[0, 1, 5, 10, 29], [9, 18, 17], [3, 8, 16], [14, 15, 22, 27, 26], [25, 24, 28], [2, 6, 11, 12]],
        target_rewards=[80.0] * 6,
        source="20D.ndpomdp, compact format (the dodecahedron: 20 sensors, 30 cells, 6 targets)",
    ),
}
ALIASES = {"11H": "11-helix", "11-HELIX": "11-helix", "15-3d": "15-3D", "5p": "5P", "7h": "7H", "20d": "20D"}


def layout(name: str, *args, **kwargs) -> nx.Graph:
    """A sensor layout as a networkx graph.

    Parameters
    ----------
    name : str
        ``"5P"``, ``"7H"``, ``"11-helix"`` (or ``"11H"``), ``"15-3D"``, ``"20D"``
        for the literature configurations (see :data:`LAYOUTS` for where each
        comes from), or ``"chain"``, ``"grid"``, ``"random"`` with the arguments
        of :func:`chain`, :func:`grid`, :func:`random_layout`.

    Returns
    -------
    networkx.Graph
        Nodes ``0 .. n-1``.  Literature layouts also carry ``graph["targets"]``
        (each target's cells, in visiting order), ``graph["target_rewards"]``
        and ``graph["source"]``, which :func:`sensor_network` uses by default.

    Examples
    --------
    >>> g = layout("7H")
    >>> g.number_of_nodes(), g.number_of_edges(), sorted(d for _, d in g.degree())
    (7, 6, [1, 1, 1, 1, 2, 3, 3])
    >>> layout("chain", 4).number_of_edges()
    3
    """
    builders = {"chain": chain, "grid": grid, "random": random_layout}
    if name in builders:
        return builders[name](*args, **kwargs)
    key = ALIASES.get(name, name)
    if key not in LAYOUTS:
        raise ValueError(f"unknown layout {name!r}; known: {sorted(LAYOUTS) + sorted(builders)}")
    if args or kwargs:
        raise ValueError(f"layout {name!r} takes no size arguments")
    spec = LAYOUTS[key]
    g = nx.Graph(name=key, source=spec["source"], target_rewards=list(spec["target_rewards"]))
    g.add_nodes_from(range(1 + max(max(e) for e in spec["edges"])))
    g.add_edges_from(spec["edges"])
    targets = spec["targets"]
    if isinstance(targets[0][0], int):  # edge indices (20D)
        targets = [[spec["edges"][k] for k in t] for t in targets]
    g.graph["targets"] = [list(t) for t in targets]
    return g


def chain(n: int) -> nx.Graph:
    """``n`` sensors in a row: ``0 - 1 - ... - n-1``.

    Examples
    --------
    >>> list(chain(3).edges())
    [(0, 1), (1, 2)]
    """
    if n < 1:
        raise ValueError(f"a chain needs at least one sensor, got {n}")
    g = nx.path_graph(n)
    g.graph["name"] = f"chain{n}"
    return g


def grid(rows: int, cols: int | None = None) -> nx.Graph:
    """A ``rows x cols`` grid of sensors (square when ``cols`` is omitted),
    nodes numbered row by row.

    Examples
    --------
    >>> g = grid(2, 3)
    >>> g.number_of_nodes(), g.number_of_edges()
    (6, 7)
    """
    cols = rows if cols is None else cols
    if rows < 1 or cols < 1:
        raise ValueError(f"a grid needs positive sides, got {rows} x {cols}")
    g = nx.convert_node_labels_to_integers(nx.grid_2d_graph(rows, cols), ordering="sorted")
    g.graph["name"] = f"grid{rows}x{cols}"
    return g


def random_layout(n: int, seed: int = 0, extra_edges: float = 0.5) -> nx.Graph:
    """A connected random graph on ``n`` sensors, deterministic for ``seed``.

    A random spanning tree (each sensor ``k > 0`` attached to a uniformly
    chosen earlier one) plus ``round(extra_edges * n)`` further distinct edges
    drawn uniformly among the missing ones.

    Examples
    --------
    >>> g = random_layout(8, seed=1)
    >>> nx.is_connected(g), g.number_of_edges()
    (True, 11)
    >>> sorted(g.edges()) == sorted(random_layout(8, seed=1).edges())
    True
    """
    if n < 1:
        raise ValueError(f"a layout needs at least one sensor, got {n}")
    rng = np.random.default_rng(seed)
    g = nx.Graph(name=f"random{n}-s{seed}")
    g.add_nodes_from(range(n))
    for k in range(1, n):
        g.add_edge(int(rng.integers(k)), k)
    missing = [(u, v) for u in range(n) for v in range(u + 1, n) if not g.has_edge(u, v)]
    extra = min(len(missing), int(round(extra_edges * n)))
    for idx in sorted(rng.choice(len(missing), size=extra, replace=False).tolist()) if extra else []:
        g.add_edge(*missing[idx])
    return g


def partition_cells(graph: nx.Graph, cells_per_target: int = 3) -> list:
    """Default territories: the edges in depth-first order from the first
    node, cut into consecutive groups of ``cells_per_target`` (so most groups
    are connected paths).

    Examples
    --------
    >>> partition_cells(chain(5), 2)
    [[(0, 1), (1, 2)], [(2, 3), (3, 4)]]
    """
    if cells_per_target < 1:
        raise ValueError(f"cells_per_target must be at least 1, got {cells_per_target}")
    order, seen, reached = [], set(), set()
    for start in graph.nodes:
        if start in reached:
            continue  # its component's edges are in order already (linear time, not one search per node)
        reached.add(start)
        for u, v in nx.edge_dfs(graph, start):
            reached.update((u, v))
            key = frozenset((u, v))
            if key not in seen:
                seen.add(key)
                order.append((u, v))
    return [order[k:k + cells_per_target] for k in range(0, len(order), cells_per_target)]


# ---------------------------------------------------------------------------------
# the model


def _cycle_chain(m: int, p_stay: float) -> np.ndarray:
    P = np.zeros((m, m))
    for j in range(m):
        P[j, j] += p_stay
        P[j, (j + 1) % m] += 1.0 - p_stay
    return P


def _walk_chain(cells: list, elsewhere: bool, p_stay: float) -> np.ndarray:
    """Stay w.p. ``p_stay``, else move uniformly to an adjacent value: a cell
    sharing a sensor with this one, or (with ``elsewhere``) out of view; from
    elsewhere to any cell."""
    values = ([None] if elsewhere else []) + cells
    m = len(values)
    P = np.zeros((m, m))
    for j, a in enumerate(values):
        moves = [k for k, b in enumerate(values) if k != j and (a is None or b is None or set(a) & set(b))]
        P[j, j] = p_stay if moves else 1.0
        for k in moves:
            P[j, k] = (1.0 - p_stay) / len(moves)
    return P


def sensor_network(
    graph: nx.Graph,
    targets=None,
    *,
    target_reward=None,
    scan_cost: float = 1.0,
    p_detect: float = 0.8,
    p_false: float = 0.1,
    p_stay: float = 0.3,
    motion: str = "cycle",
    chains: Sequence | None = None,
    elsewhere: bool = True,
    idle=True,
    start=None,
    cells_per_target: int = 3,
    discount: float = 0.9,
    name: str | None = None,
) -> DecPOMDP:
    """Sensor-network target tracking on ``graph`` as a factored ND-POMDP.

    Parameters
    ----------
    graph : networkx.Graph
        Sensors are its nodes (agent ``k`` is the ``k``-th node), cells its edges.
    targets : list of lists of edges, optional
        Each target's territory, in visiting order.  Default:
        ``graph.graph["targets"]`` if present (the :func:`layout` benchmarks),
        else :func:`partition_cells` with ``cells_per_target``.
    target_reward : float or sequence of float, optional
        Paid per target whose cell both its sensors scan.  Default:
        ``graph.graph["target_rewards"]`` if present, else 80.
    scan_cost : float
        Charged for every scan (idling is free).
    p_detect, p_false : float
        ``P(o = target)`` when scanning a cell with / without a target.
    p_stay : float
        Probability that a target stays put.
    motion : {"cycle", "walk"}
        ``"cycle"``: elsewhere -> cells in territory order -> elsewhere, as in
        the benchmark files; ``"walk"``: to a uniformly chosen adjacent cell.
    chains : sequence of (m, m) arrays, optional
        Explicit transition matrices per target (override ``motion``).
    elsewhere : bool
        Give each target an out-of-view value 0.
    idle : bool or "leaves"
        Which sensors have an idle action: all, none, or those with at most one
        neighbour (as in the expanded files).
    start : sequence, optional
        Per target, its initial value (index or label); default uniform.
    discount : float
    name : str, optional

    Returns
    -------
    DecPOMDP
        Agents named after the nodes, with actions ``idle`` / ``scan u-v`` and
        observations ``no-target`` / ``target``.

    Examples
    --------
    >>> m = sensor_network(chain(3), targets=[[(0, 1), (1, 2)]])
    >>> [v.size for v in m.states], [a.action.labels for a in m.agents][1]
    ([3], ('idle', 'scan 0-1', 'scan 1-2'))
    >>> [f.inds for f in m.rewards]
    [('t0', 'a0', 'a1'), ('t0', 'a1', 'a2')]
    """
    nodes = list(graph.nodes)
    if not nodes:
        raise ValueError("the sensor graph has no nodes")
    index = {v: k for k, v in enumerate(nodes)}
    label = {v: str(v) for v in nodes}

    def cell_of(edge):
        u, v = edge
        if u not in index or v not in index or not graph.has_edge(u, v):
            raise ValueError(f"{edge!r} is not an edge of the sensor graph")
        return (u, v) if index[u] < index[v] else (v, u)

    cells = [cell_of(e) for e in graph.edges]
    cell_name = {c: f"{label[c[0]]}-{label[c[1]]}" for c in cells}
    if targets is None:
        targets = graph.graph.get("targets")
        if targets is None:
            targets = partition_cells(graph, cells_per_target)
    territories = []
    for k, t in enumerate(targets):
        terr = [cell_of(e) for e in t]
        if not terr:
            raise ValueError(f"target {k} has an empty territory")
        if len(set(terr)) != len(terr):
            raise ValueError(f"target {k} lists a cell twice: {t!r}")
        territories.append(terr)
    nt = len(territories)
    if target_reward is None:
        target_reward = graph.graph.get("target_rewards", 80.0)
    rewards_t = [float(target_reward)] * nt if np.isscalar(target_reward) else [float(r) for r in target_reward]
    if len(rewards_t) != nt:
        raise ValueError(f"{len(rewards_t)} target rewards for {nt} targets")
    for p, what in ((p_detect, "p_detect"), (p_false, "p_false"), (p_stay, "p_stay")):
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"{what} must be a probability, got {p}")

    # Variables.
    tvars = [
        Variable(f"t{k}", ([ELSEWHERE] if elsewhere else []) + [cell_name[c] for c in terr])
        for k, terr in enumerate(territories)
    ]
    offset = 1 if elsewhere else 0
    incident = {v: [cell_of((v, w)) for w in sorted(graph.neighbors(v), key=index.get)] for v in nodes}
    if idle not in (True, False, "leaves"):
        raise ValueError(f"idle must be True, False or 'leaves', got {idle!r}")
    scans = {}  # node -> list of cells (None = idle), in action order
    for v in nodes:
        has_idle = idle is True or (idle == "leaves" and len(incident[v]) <= 1)
        scans[v] = ([None] if has_idle else []) + incident[v]
        if not scans[v]:
            raise ValueError(f"sensor {label[v]} has no neighbour and no idle action (idle={idle!r})")
    agents = [
        Agent(
            label[v],
            Variable(f"a{label[v]}", ["idle" if c is None else f"scan {cell_name[c]}" for c in scans[v]]),
            Variable(f"o{label[v]}", OBSERVATIONS),
        )
        for v in nodes
    ]
    agent_of = dict(zip(nodes, agents))
    domains = {t.name: t for t in tvars}
    for ag in agents:
        domains[ag.action.name] = ag.action
        domains[ag.observation.name] = ag.observation

    def value_of(k, c):
        return offset + territories[k].index(c)

    def domains_of(inds):
        # Each factor gets the variables it uses only: the full dict, copied by every
        # factor, would make building quadratic in the number of sensors.
        return {base_name(i): domains[base_name(i)] for i in inds}

    # Initial distribution and target motion.
    initial = []
    for k, t in enumerate(tvars):
        if start is None:
            b = np.full(t.size, 1.0 / t.size)
        else:
            b = np.zeros(t.size)
            b[t.index(start[k])] = 1.0
        initial.append(Factor(b, [t.name], children=[t.name], name=f"b0({t.name})", domains=domains_of([t.name])))
    if chains is not None and len(chains) != nt:
        raise ValueError(f"{len(chains)} chains for {nt} targets")
    transitions = []
    for k, t in enumerate(tvars):
        if chains is not None:
            P = np.asarray(chains[k], dtype=float)
        elif motion == "cycle":
            P = _cycle_chain(t.size, p_stay)
        elif motion == "walk":
            P = _walk_chain(territories[k], elsewhere, p_stay)
        else:
            raise ValueError(f"motion must be 'cycle' or 'walk', got {motion!r}")
        transitions.append(Factor(P, [t.name, t.next], children=[t.next], name=f"P({t.next}|{t.name})",
                                  domains=domains_of([t.name])))

    covering = {c: [] for c in cells}  # the targets whose territory holds each cell, in target order
    for k, terr in enumerate(territories):
        for c in terr:
            covering[c].append(k)

    # Observations: only the targets that can be in a cell this sensor scans.
    observations = []
    for v in nodes:
        ag = agent_of[v]
        ks = sorted({k for c in scans[v] if c is not None for k in covering[c]})
        shape = [tvars[k].size for k in ks] + [ag.action.size, 2]
        Z = np.zeros(shape)
        for pos in np.ndindex(*shape[:-2]):
            for a, c in enumerate(scans[v]):
                if c is None:
                    Z[pos + (a, NO_TARGET)] = 1.0
                    continue
                present = any(pos[ks.index(k)] == value_of(k, c) for k in covering[c])
                p = p_detect if present else p_false
                Z[pos + (a, TARGET)] = p
                Z[pos + (a, NO_TARGET)] = 1.0 - p
        inds = [tvars[k].next for k in ks] + [ag.action.name, ag.observation.next]
        observations.append(Factor(Z, inds, children=[ag.observation.next], name=f"Z{ag.name}",
                                   domains=domains_of(inds)))

    # One reward factor per cell: tracked targets minus the scans of this cell.
    rewards = []
    for c in cells:
        u, w = c
        au, aw = agent_of[u], agent_of[w]
        ks = covering[c]
        shape = [tvars[k].size for k in ks] + [au.action.size, aw.action.size]
        R = np.zeros(shape)
        su = np.array([s == c for s in scans[u]], dtype=float)
        sw = np.array([s == c for s in scans[w]], dtype=float)
        R -= scan_cost * (su[:, None] + sw[None, :])
        for j, k in enumerate(ks):
            occupied = np.zeros(tvars[k].size)
            occupied[value_of(k, c)] = 1.0
            view = [1] * len(ks)
            view[j] = tvars[k].size
            R = R + rewards_t[k] * occupied.reshape(view + [1, 1]) * (su[:, None] * sw[None, :])
        inds = [tvars[k].name for k in ks] + [au.action.name, aw.action.name]
        rewards.append(Factor(R, inds, name=f"r{cell_name[c]}", domains=domains_of(inds)))

    if name is None:
        name = f"sensors-{graph.graph.get('name') or len(nodes)}"
    return DecPOMDP(agents, tvars, initial, transitions, observations, rewards, discount=discount, name=name)
