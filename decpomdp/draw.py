"""Pictures of models and policies: the two-slice DBN and each agent's controller.

Two outputs for each: Graphviz DOT text (:func:`dbn_dot`, :func:`policy_dot`;
no dependencies) and a matplotlib figure (:func:`draw_dbn`,
:func:`draw_policy`; ``pip install 'decpomdp[plot]'``), drawn on an
off-screen Agg canvas.
"""

from __future__ import annotations

import math

import numpy as np

from .controllers import FSC, Mealy
from .dbn import base_name, is_next
from .files import check_memory
from .plot import figure, save_figure

#: Default picture sizes in pixels, and resolution.
DBN_SIZE = (900, 600)
POLICY_SIZE_PER_AGENT = (600, 600)
DEFAULT_DPI = 100
#: Edges and actions below this probability are left out of controller pictures.
DEFAULT_THRESHOLD = 0.01
#: The most nodes and edges one picture draws: beyond, a drawing takes minutes and is unreadable.
MAX_DRAWN = 2000
#: Bytes of memory per drawn node or edge (its patches, text and the renderer's paths), at most.
DRAWN_BYTES = 50_000


def check_drawing(elements: int, what: str) -> None:
    """Refuse, before anything is drawn, a picture of more than :data:`MAX_DRAWN` nodes and edges
    (or one past the memory limit), with what to do instead: the DOT text, which Graphviz lays
    out at any size.

    Examples
    --------
    >>> check_drawing(5000, "the controllers of policy.json")
    Traceback (most recent call last):
    ...
    ValueError: the controllers of policy.json: 5,000 nodes and edges to draw, more than 2,000 in one picture; write DOT instead (-o FILE.dot, or policy_dot/dbn_dot) and lay it out with Graphviz (sfdp -Tpng FILE.dot), or raise --threshold
    """
    check_memory(DRAWN_BYTES * elements, f"{what}: a picture of {elements:,} nodes and edges",
                 "write DOT instead (-o FILE.dot)")
    if elements > MAX_DRAWN:
        raise ValueError(f"{what}: {elements:,} nodes and edges to draw, more than {MAX_DRAWN:,} in one picture; "
                         "write DOT instead (-o FILE.dot, or policy_dot/dbn_dot) and lay it out with Graphviz "
                         "(sfdp -Tpng FILE.dot), or raise --threshold")


# -- the two-slice DBN ---------------------------------------------------------------
def dbn_graph(model):
    """``model.dbn.graph()`` plus the reward factors as utility nodes.

    Nodes carry ``slice`` (0 or 1), ``kind`` (``"state"``, ``"action"``,
    ``"observation"`` or ``"reward"``) and, for actions and observations,
    ``agent`` (the agent's index).

    Examples
    --------
    >>> import decpomdp as dp
    >>> g = dbn_graph(dp.models.dectiger())
    >>> sorted(g.nodes), g.nodes["a1"]["kind"]
    (['R', 'a1', 'a2', "o1'", "o2'", 's', "s'"], 'action')
    """
    g = model.dbn.graph().copy()
    actions = {a.action.name: i for i, a in enumerate(model.agents)}
    observations = {a.observation.name: i for i, a in enumerate(model.agents)}
    for name in list(g.nodes):
        base = base_name(name)
        kind = "action" if base in actions else "observation" if base in observations else "state"
        g.nodes[name]["kind"] = kind
        if kind != "state":
            g.nodes[name]["agent"] = (actions if kind == "action" else observations)[base]
    for i, f in enumerate(model.rewards):
        node = "R" if len(model.rewards) == 1 else (f.name or f"R{i}")
        g.add_node(node, slice=0, kind="reward")
        for ind in f.inds:
            g.add_node(ind, slice=1 if is_next(ind) else 0,
                       kind=g.nodes[ind].get("kind", "action" if ind in actions else "state"))
            g.add_edge(ind, node, factor=f.name, part="reward")
    return g


def dbn_layout(graph) -> dict:
    """Positions ``name -> (x, y)``: slice t in column 0, slice t+1 in column 1.

    Rows: the state variables first (``s`` beside ``s'``), then one row per
    agent (its action beside its next observation); reward nodes sit
    between the columns, below.

    Examples
    --------
    >>> import decpomdp as dp
    >>> pos = dbn_layout(dbn_graph(dp.models.dectiger()))
    >>> pos["s"], pos["s'"], pos["a1"][0], pos["o1'"][0]
    ((0.0, 0.0), (1.0, 0.0), 0.0, 1.0)
    """
    order = {"state": 0, "action": 1, "observation": 1, "reward": 2}
    rows: dict = {}

    def row_key(name):
        data = graph.nodes[name]
        kind = data.get("kind", "state")
        if kind in ("action", "observation"):
            # An agent's action and next observation share a row.
            return (1, str(data.get("agent", base_name(name))))
        return (order[kind], base_name(name))

    for name in sorted(graph.nodes, key=row_key):
        rows.setdefault(row_key(name), len(rows))
    pos = {}
    for name, data in graph.nodes(data=True):
        y = 0.0 - rows[row_key(name)]
        if data.get("kind") == "reward":
            pos[name] = (0.5, y)
        else:
            pos[name] = (float(data.get("slice", 0)), y)
    return pos


def _quote(text) -> str:
    return '"' + str(text).replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


_DOT_SHAPE = {"state": "ellipse", "observation": "ellipse", "action": "box", "reward": "diamond"}


def dbn_dot(model) -> str:
    """The two-slice DBN as Graphviz DOT: a cluster per slice, actions as boxes, rewards as diamonds.

    Examples
    --------
    >>> import decpomdp as dp
    >>> text = dbn_dot(dp.models.dectiger())
    >>> text.splitlines()[0], '"s" -> "s\\'"' in text
    ('digraph dbn {', True)
    """
    g = dbn_graph(model)
    lines = ["digraph dbn {", "  rankdir=LR;", f"  label={_quote(model.name + ': two-slice DBN')};"]
    for s, label in ((0, "t"), (1, "t+1")):
        lines.append(f"  subgraph cluster_slice{s} {{")
        lines.append(f"    label={_quote(label)};")
        for name, data in sorted(g.nodes(data=True)):
            if data.get("slice", 0) == s and data.get("kind") != "reward":
                lines.append(f"    {_quote(name)} [shape={_DOT_SHAPE[data['kind']]}];")
        lines.append("  }")
    for name, data in sorted(g.nodes(data=True)):
        if data.get("kind") == "reward":
            lines.append(f"  {_quote(name)} [shape=diamond];")
    for u, v, data in sorted(g.edges(data=True)):
        lines.append(f"  {_quote(u)} -> {_quote(v)} [tooltip={_quote(data.get('factor') or '')}];")
    lines.append("}")
    return "\n".join(lines) + "\n"


_FACE = {"state": "#cfe2f3", "observation": "#d9ead3", "action": "#fce5cd", "reward": "#f4cccc"}


def draw_dbn(model, path=None, *, size=DBN_SIZE, dpi: int = DEFAULT_DPI):
    """Draw the two-slice DBN: slices in columns, arrows from parents to children.

    Parameters
    ----------
    model : DecPOMDP
    path : str or Path, optional
        Write the picture there (format by extension).
    size : (int, int)
        Pixels.
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import decpomdp as dp
    >>> fig = draw_dbn(dp.models.dectiger(), size=(600, 400))
    >>> fig.get_size_inches().tolist()
    [6.0, 4.0]
    """
    from matplotlib.patches import Circle, FancyArrowPatch, RegularPolygon, Rectangle

    g = dbn_graph(model)
    check_drawing(g.number_of_nodes() + g.number_of_edges(), f"the two-slice DBN of {model.name}")
    pos = dbn_layout(g)
    fig = figure(size, dpi)
    ax = fig.add_axes([0.02, 0.02, 0.96, 0.88])
    ax.set_aspect("equal")
    ax.axis("off")
    ys = [y for _, y in pos.values()]
    r = 0.18
    ax.set_xlim(-0.6, 1.6)
    ax.set_ylim(min(ys) - 0.6, max(ys) + 0.6)
    patches = {}
    for name, data in g.nodes(data=True):
        x, y = pos[name]
        kind = data.get("kind", "state")
        face = _FACE[kind]
        if kind == "action":
            patch = Rectangle((x - r, y - r * 0.8), 2 * r, 1.6 * r, facecolor=face, edgecolor="black")
        elif kind == "reward":
            patch = RegularPolygon((x, y), 4, radius=r * 1.1, facecolor=face, edgecolor="black")
        else:
            patch = Circle((x, y), r, facecolor=face, edgecolor="black")
        ax.add_patch(patch)
        patches[name] = patch
        ax.text(x, y, name, ha="center", va="center", fontsize=11, zorder=4)
    for u, v in g.edges():
        (x1, y1), (x2, y2) = pos[u], pos[v]
        # Edges within a column would run through the nodes between: bend them.
        rad = 0.4 if abs(x1 - x2) < 1e-9 else 0.0
        ax.add_patch(FancyArrowPatch((x1, y1), (x2, y2), patchA=patches[u], patchB=patches[v],
                                     arrowstyle="-|>", mutation_scale=14, lw=1.2, color="#444444",
                                     connectionstyle=f"arc3,rad={rad}", zorder=2))
    for x, label in ((0.0, "t"), (1.0, "t + 1")):
        ax.text(x, max(ys) + 0.45, label, ha="center", va="center", fontsize=12, fontweight="bold")
    fig.suptitle(f"{model.name}: two-slice DBN")
    if path is not None:
        save_figure(fig, path, dpi)
    return fig


# -- controllers ---------------------------------------------------------------------
def _labels(model, agent: int, kind: str, size: int) -> list:
    if model is not None:
        a = model.agents[agent]
        var = a.action if kind == "action" else a.observation
        if var.size == size:
            return list(var.labels)
    return [f"{kind[0]}{i}" for i in range(size)]


def _node_text(c, n: int, actions, threshold: float) -> list:
    lines = [f"start {c.nu[n]:.2g}"] if c.nu[n] >= threshold else []
    if _is_mealy(c):  # the node's own action is the first one (z = start); the others sit on the edges
        row = c.pi[n, c.start]
        order = np.argsort(-row, kind="stable")
        lines += [f"first {actions[a]} {row[a]:.2g}" for a in order if row[a] >= threshold]
        return lines
    order = np.argsort(-c.pi[n], kind="stable")
    lines += [f"{actions[a]} {c.pi[n, a]:.2g}" for a in order if c.pi[n, a] >= threshold]
    return lines


def _is_mealy(c) -> bool:
    return isinstance(c, Mealy)


def _check_drawable(c, i: int):
    if not isinstance(c, FSC) and not _is_mealy(c):
        raise TypeError(f"agent {i + 1}: cannot draw a {type(c).__name__} controller (only Moore FSC and Mealy)")


def _n_actions(c) -> int:
    return c.pi.shape[-1]


def _edges(c, observations, actions, threshold: float):
    """``(n, n', row, p, label)`` per drawn edge: a Moore FSC's ``lam[n][o][n']``; a Mealy
    controller's ``lam[n][z][n']`` (row ``z``: an observation or the start) with the action it
    takes on that row, ``o / a p``."""
    rows = c.lam.shape[1]
    for n in range(c.size):
        for z in range(rows):
            for m in range(c.size):
                p = float(c.lam[n, z, m])
                if p < threshold:
                    continue
                if _is_mealy(c):
                    name = "start" if z == c.start else observations[z]
                    row = c.pi[n, z]
                    acts = ",".join(f"{actions[a]}" + ("" if row[a] > 1 - 1e-12 else f" {row[a]:.2g}")
                                    for a in np.argsort(-row, kind="stable") if row[a] >= threshold)
                    label = f"{name} / {acts}; {p:.2g}"
                else:
                    label = f"{observations[z]} {p:.2g}"
                yield n, m, z, p, label


def policy_dot(policy, model=None, threshold: float = DEFAULT_THRESHOLD) -> str:
    """Each agent's controller as a DOT cluster: nodes with their action distributions,
    edges ``n -> n'`` labelled with the observation and ``P(n' | n, o)``, pen width by it.

    Parameters
    ----------
    policy : JointPolicy
        Moore FSC or Mealy controllers (a Mealy edge ``n -> n'`` on ``o`` is
        labelled ``o / action``: the action taken with that move; its nodes
        show their first action).
    model : DecPOMDP, optional
        For action and observation names (else ``a0``, ``o0``...).
    threshold : float
        Leave out actions and edges with a smaller probability.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> listen = dp.JointPolicy([dp.FSC.deterministic([0], [[0, 0]], 3)] * 2)
    >>> text = policy_dot(listen, m)
    >>> "listen 1" in text, text.count("->")
    (True, 4)
    """
    lines = ["digraph policy {", "  node [shape=circle];"]
    for i, c in enumerate(policy.controllers):
        _check_drawable(c, i)
        actions = _labels(model, i, "action", _n_actions(c))
        observations = _labels(model, i, "observation", c.observations if _is_mealy(c) else c.lam.shape[1])
        agent = model.agents[i].name if model is not None else str(i + 1)
        lines.append(f"  subgraph cluster_agent{i} {{")
        lines.append(f"    label={_quote('agent ' + agent)};")
        for n in range(c.size):
            label = "\n".join([f"n{n}"] + _node_text(c, n, actions, threshold))
            lines.append(f"    {_quote(f'{i}:n{n}')} [label={_quote(label)}"
                         + (", penwidth=2" if c.nu[n] >= 0.5 else "") + "];")
        for n, m, _, p, label in _edges(c, observations, actions, threshold):
            lines.append(f"    {_quote(f'{i}:n{n}')} -> {_quote(f'{i}:n{m}')} "
                         f"[label={_quote(label)}, penwidth={0.5 + 3.5 * p:.2f}];")
        lines.append("  }")
    lines.append("}")
    return "\n".join(lines) + "\n"


def draw_policy(policy, path=None, *, model=None, threshold: float = DEFAULT_THRESHOLD, size=None,
                dpi: int = DEFAULT_DPI):
    """Draw each agent's controller side by side.

    Nodes are circles labelled ``n0, n1...`` with their start probability
    and action distribution beside them; an arrow ``n -> n'`` per
    observation ``o`` with ``P(n' | n, o) >= threshold``, labelled with the
    observation and drawn wider the more probable it is.

    Parameters
    ----------
    policy : JointPolicy
    path : str or Path, optional
    model : DecPOMDP, optional
        For action and observation names.
    threshold : float
    size : (int, int), optional
        Pixels; default 600 x 600 per agent.
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> fig = draw_policy(dp.random_policy(m, 2, seed=0), model=m)
    >>> len(fig.axes), fig.get_size_inches().tolist()
    (2, [12.0, 6.0])
    """
    from matplotlib.patches import Circle, FancyArrowPatch

    agents = len(policy.controllers)
    for i, c in enumerate(policy.controllers):
        _check_drawable(c, i)
    check_drawing(sum(c.size + int(np.count_nonzero(c.lam >= threshold)) for c in policy.controllers),
                  "the policy's controllers")
    if size is None:
        size = (POLICY_SIZE_PER_AGENT[0] * agents, POLICY_SIZE_PER_AGENT[1])
    fig = figure(size, dpi)
    axes = fig.subplots(1, agents, squeeze=False)[0]
    for i, (ax, c) in enumerate(zip(axes, policy.controllers)):
        actions = _labels(model, i, "action", _n_actions(c))
        observations = _labels(model, i, "observation", c.observations if _is_mealy(c) else c.lam.shape[1])
        n_nodes = c.size
        pos = [(0.0, 0.0)] if n_nodes == 1 else [
            (math.cos(math.pi / 2 + 2 * math.pi * k / n_nodes), math.sin(math.pi / 2 + 2 * math.pi * k / n_nodes))
            for k in range(n_nodes)]
        r = 0.25 if n_nodes == 1 else min(0.16, 0.45 * math.sin(math.pi / n_nodes))
        ax.set_aspect("equal")
        ax.axis("off")
        ax.set_xlim(-1.7, 1.7)
        ax.set_ylim(-1.7, 1.7)
        circles = []
        for n, (x, y) in enumerate(pos):
            circle = Circle((x, y), r, facecolor="#cfe2f3", edgecolor="black", lw=2.5 if c.nu[n] >= 0.5 else 1.0,
                            zorder=3)
            ax.add_patch(circle)
            circles.append(circle)
            ax.text(x, y, f"n{n}", ha="center", va="center", fontsize=10, zorder=4)
            # The action distribution goes outside the ring, away from the edges.
            ox, oy = (x, y) if n_nodes > 1 else (0.0, -1.0)
            norm = math.hypot(ox, oy) or 1.0
            tx, ty = x + (r + 0.12) * ox / norm, y + (r + 0.12) * oy / norm
            ax.text(tx, ty, "\n".join(_node_text(c, n, actions, threshold)), ha="left" if ox > 0.3 else
                    "right" if ox < -0.3 else "center", va="bottom" if oy > 0.3 else "top" if oy < -0.3 else "center",
                    fontsize=8, zorder=4, bbox=dict(boxstyle="round", facecolor="white", alpha=0.85, lw=0.5))
        for n, m, o, p, label in sorted(_edges(c, observations, actions, threshold),
                                        key=lambda e: (e[0], e[1], e[2])):
            width = 0.5 + 3.5 * p
            (x1, y1), (x2, y2) = pos[n], pos[m]
            if n == m:
                # A self-loop: an arc leaving and re-entering the circle on the
                # side of the node (the outside holds the action text).
                ox, oy = (x1, y1) if n_nodes > 1 else (0.0, 1.0)
                base = math.atan2(oy, ox) + (math.pi / 2 if n_nodes > 1 else 0.0)
                base += (o - (c.lam.shape[1] - 1) / 2) * 1.1
                a, b = base - 0.4, base + 0.4
                start = (x1 + r * math.cos(a), y1 + r * math.sin(a))
                end = (x1 + r * math.cos(b), y1 + r * math.sin(b))
                arrow = FancyArrowPatch(start, end, connectionstyle="arc3,rad=2.5", arrowstyle="-|>",
                                        mutation_scale=10, lw=width, color="#555555", zorder=2)
                lx, ly = x1 + 3.2 * r * math.cos(base), y1 + 3.2 * r * math.sin(base)
            else:
                rad = 0.12 + 0.18 * o
                arrow = FancyArrowPatch((x1, y1), (x2, y2), patchA=circles[n], patchB=circles[m],
                                        connectionstyle=f"arc3,rad={rad}", arrowstyle="-|>",
                                        mutation_scale=12, lw=width, color="#555555", zorder=2)
                dx, dy = x2 - x1, y2 - y1
                # The midpoint of arc3's quadratic Bezier curve.
                lx, ly = (x1 + x2) / 2 + 0.5 * rad * dy, (y1 + y2) / 2 - 0.5 * rad * dx
            ax.add_patch(arrow)
            ax.text(lx, ly, label, fontsize=7, ha="center", va="center", color="#222222", zorder=5,
                    bbox=dict(boxstyle="round,pad=0.15", facecolor="#fff7e6", alpha=0.8, lw=0))
        agent = model.agents[i].name if model is not None else str(i + 1)
        ax.set_title(f"agent {agent}: {n_nodes} node{'s' if n_nodes != 1 else ''}")
    if path is not None:
        save_figure(fig, path, dpi)
    return fig
