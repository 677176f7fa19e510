"""Pictures of models and policies: the two-slice DBN and each agent's controller.

Two outputs for each: Graphviz DOT text (:func:`dbn_dot`, :func:`policy_dot`;
no dependencies) and a matplotlib figure (:func:`draw_dbn`,
:func:`draw_policy`; ``pip install 'decpomdp[plot]'``), drawn on an
off-screen Agg canvas.

The figures are laid out in points from the measured sizes of their labels,
so that no label covers a node or another label: every node is a box around
its own text, and every edge label is placed where it meets no box already
drawn.  Without a ``size``, a figure is as large as its layout needs; with
one, the fonts shrink where the layout does not fit.

Conventions of the pictures: agents are numbered from 0, as in the policy
file's ``agents`` list (the model's name of an agent is added where it
differs); a probability is printed only where it is below 1.
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass, field

import numpy as np

from .controllers import FSC, Mealy
from .controllers.periodic import periodic_width
from .dbn import base_name, is_next
from .files import check_memory
from .plot import figure, save_figure

#: Default picture size of a DBN in pixels (None: as large as its layout needs), and resolution.
DBN_SIZE = None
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

#: Font sizes in points: node and edge labels, headers.
NODE_FONT, EDGE_FONT, HEADER_FONT = 10.0, 8.5, 11.0
#: Edge labels wrap after this many characters.
WRAP = 26
#: Controllers are drawn side by side up to this width in points (less than a page's width: 830 pixels at 100 dpi),
#: one above the other beyond.
STACK_WIDTH = 600.0


# -- measuring and placing boxes (in points) ------------------------------------------
@dataclass(frozen=True)
class Box:
    """An axis-aligned box in points: centre ``(x, y)``, half-width ``w`` and half-height ``h``."""

    x: float
    y: float
    w: float
    h: float

    def overlaps(self, other: "Box", margin: float = 0.0) -> bool:
        return (abs(self.x - other.x) < self.w + other.w + margin
                and abs(self.y - other.y) < self.h + other.h + margin)

    def moved(self, x: float, y: float) -> "Box":
        return Box(x, y, self.w, self.h)


class _Meter:
    """Text sizes in points, measured on the figure's Agg renderer."""

    def __init__(self, fig):
        self.fig = fig
        self.renderer = fig.canvas.get_renderer()
        self.cache: dict = {}

    def size(self, text: str, fontsize: float, weight: str = "normal") -> tuple:
        key = (text, fontsize, weight)
        if key not in self.cache:
            t = self.fig.text(0, 0, text, fontsize=fontsize, fontweight=weight, ha="center", va="center",
                              linespacing=1.15)
            bb = t.get_window_extent(self.renderer)
            t.remove()
            scale = 72.0 / self.fig.dpi
            self.cache[key] = (bb.width * scale, bb.height * scale)
        return self.cache[key]


def _place(box: Box, candidates, taken: list, margin: float = 2.0) -> Box:
    """The first candidate centre where ``box`` meets nothing in ``taken``; else the nearest free
    spot on a spiral around the first candidate (there always is one)."""
    candidates = list(candidates)
    for x, y in candidates:
        moved = box.moved(x, y)
        if not any(moved.overlaps(t, margin) for t in taken):
            return moved
    x0, y0 = candidates[0]
    step = max(4.0, min(box.w, box.h))
    for ring in range(1, 400):
        r = ring * step
        points = max(8, int(2 * math.pi * r / step))
        for j in range(points):
            a = 2 * math.pi * j / points
            moved = box.moved(x0 + r * math.cos(a), y0 + r * math.sin(a))
            if not any(moved.overlaps(t, margin) for t in taken):
                return moved
    return box.moved(x0, y0)  # pragma: no cover - 400 rings always find room


def _bezier(p0, p2, rad: float, t: float) -> tuple:
    """The point at ``t`` of matplotlib's ``arc3,rad=rad`` curve from ``p0`` to ``p2``."""
    (x1, y1), (x2, y2) = p0, p2
    cx, cy = (x1 + x2) / 2 + rad * (y2 - y1), (y1 + y2) / 2 - rad * (x2 - x1)
    return ((1 - t) ** 2 * x1 + 2 * (1 - t) * t * cx + t ** 2 * x2,
            (1 - t) ** 2 * y1 + 2 * (1 - t) * t * cy + t ** 2 * y2)


_ALONG = (0.5, 0.4, 0.6, 0.3, 0.7, 0.22, 0.78)


def _axes_for(fig, rect, boxes, margin: float = 8.0):
    """An axes at ``rect`` (figure fractions) showing ``boxes`` (points) with equal aspect; returns
    it and the font scale (1, or less where the layout is larger than the axes)."""
    ax = fig.add_axes(rect)
    ax.set_aspect("equal")
    ax.axis("off")
    x0 = min(b.x - b.w for b in boxes) - margin
    x1 = max(b.x + b.w for b in boxes) + margin
    y0 = min(b.y - b.h for b in boxes) - margin
    y1 = max(b.y + b.h for b in boxes) + margin
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    width_pt = rect[2] * fig.get_figwidth() * 72
    height_pt = rect[3] * fig.get_figheight() * 72
    return ax, min(1.0, width_pt / (x1 - x0), height_pt / (y1 - y0))


def _fit(slots, size, dpi: int, across: bool) -> float:
    """The font scale of panels of ``slots`` (points) side by side or stacked in ``size`` pixels."""
    w = sum(a for a, _ in slots) if across else max(a for a, _ in slots)
    h = max(b for _, b in slots) if across else sum(b for _, b in slots)
    return min(size[0] * 72 / dpi / w, size[1] * 72 / dpi / h)


def _set_points(fig, width: float, height: float) -> None:
    """Size ``fig`` to at least ``width`` x ``height`` points, in whole pixels."""
    fig.set_size_inches(math.ceil(width * fig.dpi / 72) / fig.dpi, math.ceil(height * fig.dpi / 72) / fig.dpi)


def _extent(boxes) -> tuple:
    return (max(b.x + b.w for b in boxes) - min(b.x - b.w for b in boxes),
            max(b.y + b.h for b in boxes) - min(b.y - b.h for b in boxes))


# -- the two-slice DBN ---------------------------------------------------------------
def dbn_graph(model):
    """``model.dbn.graph()`` plus the reward factors as utility nodes.

    Nodes carry ``slice`` (0 or 1), ``kind`` (``"state"``, ``"action"``,
    ``"observation"`` or ``"reward"``) and, for actions and observations,
    ``agent`` (the agent's index).  A variable that only a reward factor
    reads (an action that changes nothing but the reward) is a node too.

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

    def describe(name):
        base = base_name(name)
        kind = "action" if base in actions else "observation" if base in observations else "state"
        data = {"slice": 1 if is_next(name) else 0, "kind": kind}
        if kind != "state":
            data["agent"] = (actions if kind == "action" else observations)[base]
        return data

    for name in list(g.nodes):
        g.nodes[name].update({k: v for k, v in describe(name).items() if k != "slice" or "slice" not in g.nodes[name]})
    for i, f in enumerate(model.rewards):
        node = "R" if len(model.rewards) == 1 else (f.name or f"R{i}")
        g.add_node(node, slice=0, kind="reward")
        for ind in f.inds:
            if ind not in g:
                g.add_node(ind, **describe(ind))
            g.add_edge(ind, node, factor=f.name, part="reward")
    return g


#: The DBN's columns: the current slice's states, then its actions, the next slice's states,
#: then its observations.  Rewards sit in a band below.
DBN_COLUMNS = {("state", 0): 0, ("action", 0): 1, ("observation", 0): 1, ("state", 1): 2, ("action", 1): 2,
               ("observation", 1): 3}


def dbn_layout(graph) -> dict:
    """Grid positions ``name -> (column, row)`` of the DBN's nodes, by slice and kind.

    Columns: 0 the current slice's state variables, 1 the actions, 2 the next
    slice's state variables, 3 the next observations.  Rows grow downwards: a
    state variable has the same row in both slices, agent ``i``'s action and
    observation sit in row ``i + 0.5`` (between the states' rows, so that the
    arrows from a state to its next slice pass between the actions); the
    reward nodes fill a band of rows below, at most six to a row, centred
    under the slices.

    Examples
    --------
    >>> import decpomdp as dp
    >>> pos = dbn_layout(dbn_graph(dp.models.dectiger()))
    >>> pos["s"], pos["s'"], pos["a1"], pos["o2'"], pos["R"]
    ((0, 0.0), (2, 0.0), (1, 0.5), (3, 1.5), (1.0, 2.5))
    """
    states = sorted({base_name(n) for n, d in graph.nodes(data=True) if d.get("kind") == "state"})
    state_row = {s: float(i) for i, s in enumerate(states)}
    pos = {}
    for name, data in graph.nodes(data=True):
        kind = data.get("kind", "state")
        if kind == "reward":
            continue
        column = DBN_COLUMNS[(kind, data.get("slice", 0))]
        row = state_row[base_name(name)] if kind == "state" else data.get("agent", 0) + 0.5
        pos[name] = (column, row)
    rewards = [n for n, d in graph.nodes(data=True) if d.get("kind") == "reward"]
    last = max((r for _, r in pos.values()), default=-1.0)
    per_row = 6
    for k, name in enumerate(rewards):
        row, j = divmod(k, per_row)
        in_row = min(per_row, len(rewards) - row * per_row)
        pos[name] = (1.0 + (j - (in_row - 1) / 2) * (2.0 / max(per_row - 1, 1) if in_row > 3 else 1.0),
                     math.floor(last) + 1.5 + row)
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
_HEADERS = ("t: state", "t: actions", "t + 1: state", "t + 1: observations")


def _node_patch(kind: str, box: Box, lw: float = 1.0, face=None):
    """The patch of a node: a rounded box (state, observation, controller node), a square box
    (action) or a diamond (reward) around ``box``."""
    from matplotlib.patches import FancyBboxPatch, Polygon

    face = face or _FACE.get(kind, "#cfe2f3")
    if kind == "reward":
        # The diamond |x|/w' + |y|/h' <= 1 holding the box's corners: w' = 2w, h' = 2h.
        return Polygon([(box.x - 2 * box.w, box.y), (box.x, box.y + 2 * box.h), (box.x + 2 * box.w, box.y),
                        (box.x, box.y - 2 * box.h)], closed=True, facecolor=face, edgecolor="black", lw=lw,
                       zorder=3)
    style = "square,pad=0" if kind == "action" else f"round,pad=0,rounding_size={min(box.w, box.h) * 0.9:.3f}"
    return FancyBboxPatch((box.x - box.w, box.y - box.h), 2 * box.w, 2 * box.h, boxstyle=style, facecolor=face,
                          edgecolor="black", lw=lw, zorder=3)


def draw_dbn(model, path=None, *, size=DBN_SIZE, dpi: int = DEFAULT_DPI):
    """Draw the two-slice DBN: columns by slice and kind, arrows from parents to children.

    The columns are the current slice's states, its actions, the next
    slice's states and its observations (:func:`dbn_layout`); rewards are
    diamonds in a band below.  Every node is sized to its name.

    Parameters
    ----------
    model : DecPOMDP
    path : str or Path, optional
        Write the picture there (format by extension).
    size : (int, int), optional
        Pixels; default as large as the layout needs (the fonts shrink
        where a given size is smaller).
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
    from matplotlib.patches import FancyArrowPatch

    g = dbn_graph(model)
    check_drawing(g.number_of_nodes() + g.number_of_edges(), f"the two-slice DBN of {model.name}")
    grid = dbn_layout(g)
    fig = figure(size or (100, 100), dpi)
    meter = _Meter(fig)
    pad = 6.0
    half = {}
    for name, data in g.nodes(data=True):
        w, h = meter.size(name, NODE_FONT)
        if data.get("kind") == "reward":
            half[name] = (w / 2 + 1, h / 2 + 1)
        else:
            half[name] = (w / 2 + pad + (4 if data.get("kind") != "action" else 0), h / 2 + pad)
    header_w = [meter.size(h, HEADER_FONT, "bold")[0] for h in _HEADERS]
    col_w = [max([2 * half[n][0] for n, (c, _) in grid.items() if c == k and g.nodes[n]["kind"] != "reward"]
                 + [header_w[k]]) for k in range(4)]
    gap = 56.0
    col_x, x = [], 0.0
    for k in range(4):
        col_x.append(x + col_w[k] / 2)
        x += col_w[k] + gap
    row_h = max(2 * h for _, h in half.values()) + 22.0
    boxes = {}
    for name, (c, r) in grid.items():
        if g.nodes[name]["kind"] == "reward":
            # c in [0, 2] spans the columns of the current slice's states to the next slice's.
            cx = col_x[0] + (col_x[2] - col_x[0]) * c / 2.0
            w, h = half[name]
            boxes[name] = Box(cx, -r * row_h, w, h)
        else:
            boxes[name] = Box(col_x[int(c)], -r * row_h, *half[name])
    rewards = [n for n in boxes if g.nodes[n]["kind"] == "reward"]
    # Rewards side by side must not touch (the diamond is twice its box): spread the band's rows.
    for row in sorted({boxes[n].y for n in rewards}, reverse=True):
        names = sorted((n for n in rewards if boxes[n].y == row), key=lambda n: boxes[n].x)
        widths = [4 * boxes[n].w + 24 for n in names]
        total = sum(widths)
        left = (col_x[0] + col_x[2]) / 2 - total / 2 if total > col_x[2] - col_x[0] else None
        if left is not None:
            for n, w in zip(names, widths):
                boxes[n] = boxes[n].moved(left + w / 2, row)
                left += w
    # Each arrow straight where that meets no other node, else bent around them.
    shapes = {n: Box(b.x, b.y, 2 * b.w, 2 * b.h) if n in rewards else b for n, b in boxes.items()}
    bends, curves = {}, []
    for u, v in g.edges():
        p0, p2 = (boxes[u].x, boxes[u].y), (boxes[v].x, boxes[v].y)
        bends[u, v] = _route(p0, p2, [b for n, b in shapes.items() if n not in (u, v)], _STRAIGHT_FIRST)
        curves += [Box(*_bezier(p0, p2, bends[u, v], j / 10), 2, 2) for j in range(1, 10)]
    top = max(b.y + b.h for b in list(boxes.values()) + curves) + 26
    headers = [Box(col_x[k], top, header_w[k] / 2, 8) for k in range(4)]
    outline = list(shapes.values()) + headers + curves
    title_pt = 34.0
    if size is None:
        w_pt, h_pt = _extent(outline)
        _set_points(fig, w_pt + 24, h_pt + 24 + title_pt)
    height = fig.get_figheight() * 72
    ax, scale = _axes_for(fig, [0.0, 0.0, 1.0, 1 - title_pt / height], outline)
    patches = {}
    for name, data in g.nodes(data=True):
        b = boxes[name]
        patch = _node_patch(data.get("kind", "state"), b)
        ax.add_patch(patch)
        patches[name] = patch
        ax.text(b.x, b.y, name, ha="center", va="center", fontsize=NODE_FONT * scale, zorder=4, linespacing=1.15)
    for u, v in g.edges():
        ax.add_patch(FancyArrowPatch((boxes[u].x, boxes[u].y), (boxes[v].x, boxes[v].y), patchA=patches[u],
                                     patchB=patches[v], arrowstyle="-|>", mutation_scale=12 * scale,
                                     lw=1.1, color="#555555", connectionstyle=f"arc3,rad={bends[u, v]}", zorder=2))
    for text, b in zip(_HEADERS, headers):
        ax.text(b.x, b.y, text, ha="center", va="center", fontsize=HEADER_FONT * scale, fontweight="bold",
                color="#333333")
    fig.suptitle(f"{model.name}: two-slice DBN", fontsize=12)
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


def _p(p: float) -> str:
    """A probability as printed: nothing where it reads 1, else two significant digits."""
    text = f"{p:.2g}"
    return "" if text == "1" else text


def _with_p(name: str, p: float) -> str:
    text = _p(p)
    return name if not text else f"{name} {text}"


def _is_mealy(c) -> bool:
    return isinstance(c, Mealy)


def _check_drawable(c, i: int):
    if not isinstance(c, FSC) and not _is_mealy(c):
        raise TypeError(f"agent {i}: cannot draw a {type(c).__name__} controller (only Moore FSC and Mealy)")


def _n_actions(c) -> int:
    return c.pi.shape[-1]


def _actions_text(row, actions, threshold: float) -> list:
    order = np.argsort(-row, kind="stable")
    return [_with_p(actions[a], float(row[a])) for a in order if row[a] >= threshold]


def node_lines(c, n: int, actions, threshold: float = DEFAULT_THRESHOLD) -> list:
    """The lines of node ``n``'s label: its name, ``start`` (with ``P(n)`` where below 1) and its
    action distribution (a Mealy node: its first action, ``first ...``), each probability printed
    only where below 1.

    Examples
    --------
    >>> import decpomdp as dp
    >>> c = dp.FSC([1.0, 0.0], [[0.7, 0.3], [0.0, 1.0]], [[[0, 1]], [[1, 0]]])
    >>> node_lines(c, 0, ["listen", "open"]), node_lines(c, 1, ["listen", "open"])
    (['n0', 'start', 'listen 0.7', 'open 0.3'], ['n1', 'open'])
    """
    lines = [f"n{n}"] + ([_with_p("start", float(c.nu[n]))] if c.nu[n] >= threshold else [])
    if _is_mealy(c):  # the node's own action is the first one (z = start); the others sit on the edges
        return lines + ["first " + a for a in _actions_text(c.pi[n, c.start], actions, threshold)]
    return lines + _actions_text(c.pi[n], actions, threshold)


@dataclass
class Edge:
    """The arrow from node ``source`` to node ``target`` of a controller, for every observation
    (a Mealy controller: every row ``z``, an observation or the start) moving there.

    ``moves`` lists the texts of those rows: the row's name with ``P(n' | n, z)`` where below 1
    (a Mealy row also names the action taken with the move); ``weight`` is the largest
    probability; ``every`` whether every observation moves there with probability 1."""

    source: int
    target: int
    moves: list = field(default_factory=list)
    weight: float = 0.0
    every: bool = False

    def label(self, wrap: int = WRAP) -> str:
        """The edge's label: ``any`` where every observation moves there, else its moves,
        comma-separated and wrapped after ``wrap`` characters."""
        if self.every:
            return "any"
        return "\n".join(textwrap.wrap(", ".join(self.moves), wrap, break_on_hyphens=False))


def controller_edges(c, observations, actions, threshold: float = DEFAULT_THRESHOLD) -> list:
    """The arrows of a controller's picture, one per (node, successor) pair with every
    observation that moves there (:class:`Edge`), in the order of ``(source, target)``.

    Examples
    --------
    >>> import decpomdp as dp
    >>> c = dp.FSC.deterministic([0, 1], [[1, 1], [0, 1]], 2)
    >>> [(e.source, e.target, e.label()) for e in controller_edges(c, ["calm", "noise"], ["wait", "act"])]
    [(0, 1, 'any'), (1, 0, 'calm'), (1, 1, 'noise')]
    """
    mealy = _is_mealy(c)
    rows = c.lam.shape[1]
    names = [("start" if mealy and z == c.start else observations[z]) for z in range(rows)]
    edges = []
    for n in range(c.size):
        by_target: dict = {}
        for z in range(rows):
            for m in range(c.size):
                p = float(c.lam[n, z, m])
                if p < threshold:
                    continue
                text = _with_p(names[z], p)
                if mealy:
                    text = f"{names[z]} / {', '.join(_actions_text(c.pi[n, z], actions, threshold))}" + (
                        f" ({_p(p)})" if _p(p) else "")
                e = by_target.setdefault(m, Edge(n, m))
                e.moves.append(text)
                e.weight = max(e.weight, p)
        for e in by_target.values():
            e.every = not mealy and rows > 1 and e.moves == names
        edges += [by_target[m] for m in sorted(by_target)]
    return edges


def _agent_name(model, i: int) -> str:
    """``agent i`` (the index, as in the policy file), with the model's name where it differs."""
    if model is None or model.agents[i].name == str(i):
        return f"agent {i}"
    return f'agent {i} (named "{model.agents[i].name}" in the model)'


def policy_dot(policy, model=None, threshold: float = DEFAULT_THRESHOLD) -> str:
    """Each agent's controller as a DOT cluster: nodes with their action distributions, an
    edge ``n -> n'`` per successor labelled with the observations moving there.

    Probabilities are printed only where below 1: ``hear-left 0.3`` on an
    edge is ``P(n' | n, o) = 0.3``, ``listen 0.7`` in a node ``P(a | n)``.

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
    >>> '"n0\\\\nstart\\\\nlisten"' in text, text.count("->"), 'label="any"' in text
    (True, 2, True)
    """
    lines = ["digraph policy {", "  node [shape=box, style=rounded];"]
    for i, c in enumerate(policy.controllers):
        _check_drawable(c, i)
        actions = _labels(model, i, "action", _n_actions(c))
        observations = _labels(model, i, "observation", c.observations if _is_mealy(c) else c.lam.shape[1])
        lines.append(f"  subgraph cluster_agent{i} {{")
        lines.append(f"    label={_quote(_agent_name(model, i))};")
        for n in range(c.size):
            label = "\n".join(node_lines(c, n, actions, threshold))
            lines.append(f"    {_quote(f'{i}:n{n}')} [label={_quote(label)}"
                         + (", penwidth=2" if c.nu[n] >= 0.5 else "") + "];")
        for e in controller_edges(c, observations, actions, threshold):
            lines.append(f"    {_quote(f'{i}:n{e.source}')} -> {_quote(f'{i}:n{e.target}')} "
                         f"[label={_quote(e.label(wrap=10 ** 6))}, "
                         f"penwidth={0.5 + 2.5 * e.weight:.2f}];")
        lines.append("  }")
    lines.append("}")
    return "\n".join(lines) + "\n"


def controller_layers(c, threshold: float = DEFAULT_THRESHOLD) -> list:
    """The columns of a controller's picture: a periodic controller's layers; otherwise the
    start nodes, then each node at its distance from them along edges of probability at least
    ``threshold`` (nodes the start does not reach: at their distance from the first of them).

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.controllers.periodic import periodic_fsc
    >>> controller_layers(periodic_fsc(3, 2, actions=3, observations=2))
    [[0, 1], [2, 3], [4, 5]]
    >>> controller_layers(dp.FSC.deterministic([0, 1, 0], [[1, 2], [0, 0], [2, 2]], 2))
    [[0], [1, 2]]
    """
    width = periodic_width(c, threshold) if not _is_mealy(c) else None
    if width is not None:
        return [list(range(k, k + width)) for k in range(0, c.size, width)]
    reach = (c.lam >= threshold).any(axis=1)  # (n, n')
    depth: dict = {}
    roots = [n for n in range(c.size) if c.nu[n] >= threshold] or [0]
    while roots:
        depth.update({n: 0 for n in roots})
        frontier = list(roots)
        while frontier:
            nxt = []
            for n in frontier:
                for m in np.nonzero(reach[n])[0]:
                    if int(m) not in depth:
                        depth[int(m)] = depth[n] + 1
                        nxt.append(int(m))
            frontier = nxt
        # Nodes the start does not reach: laid out the same way from the first of them that
        # no other unreached node moves to (or the first of them).
        rest = [n for n in range(c.size) if n not in depth]
        sources = [n for n in rest if not any(reach[m, n] for m in rest if m != n)]
        roots = (sources or rest)[:1]
    layers = [[] for _ in range(max(depth.values()) + 1)]
    for n in range(c.size):
        layers[depth[n]].append(n)
    # Within a column, nodes in the order of their predecessors' rows (fewer crossings).
    row = {n: k for k, n in enumerate(layers[0])}
    for layer in layers[1:]:
        def centre(m):
            preds = [row[n] for n in row if reach[n, m]]
            return (sum(preds) / len(preds)) if preds else float(m)
        layer.sort(key=lambda m: (centre(m), m))
        row.update({m: k for k, m in enumerate(layer)})
    return layers


def _hits(p0, p2, rad: float, avoid, margin: float = 3.0) -> int:
    """How many of the curve's sample points fall inside the boxes of ``avoid``."""
    count = 0
    for j in range(1, 20):
        x, y = _bezier(p0, p2, rad, j / 20)
        count += sum(abs(x - b.x) < b.w + margin and abs(y - b.y) < b.h + margin for b in avoid)
    return count


def _route(p0, p2, avoid, rads) -> float:
    """The first bend (``arc3`` rad) of ``rads`` whose curve from ``p0`` to ``p2`` misses every box
    of ``avoid``, else the one that meets them least."""
    best, fewest = rads[0], None
    for rad in rads:
        n = _hits(p0, p2, rad, avoid)
        if n == 0:
            return rad
        if fewest is None or n < fewest:
            best, fewest = rad, n
    return best


_STRAIGHT_FIRST = (0.0, 0.12, -0.12, 0.22, -0.22, 0.35, -0.35, 0.5, -0.5)
_BENT_FIRST = (0.22, -0.22, 0.35, -0.35, 0.5, -0.5, 0.7, -0.7)


@dataclass
class _Panel:
    """One agent's controller laid out in points: node texts and boxes, edges with their bends
    and label boxes, and the outline everything drawn fits in."""

    title: str
    text: dict
    nodes: dict
    edges: list
    labels: list
    outline: list


def _layout_controller(meter, c, observations, actions, threshold, title) -> _Panel:
    node_text = {n: "\n".join(node_lines(c, n, actions, threshold)) for n in range(c.size)}
    edges = controller_edges(c, observations, actions, threshold)
    label_text = [e.label() for e in edges]
    half = {}
    for n, text in node_text.items():
        w, h = meter.size(text, NODE_FONT)
        half[n] = (w / 2 + 7, h / 2 + 5)
    label_half = [tuple(v / 2 + 2 for v in meter.size(t, EDGE_FONT)) for t in label_text]
    layers = controller_layers(c, threshold)
    widest_label = max([2 * w for w, _ in label_half], default=0.0)
    gap_x = max(80.0, widest_label + 40.0)
    gap_y = 46.0
    nodes, x = {}, 0.0
    heights = [sum(2 * half[n][1] for n in layer) + gap_y * (len(layer) - 1) for layer in layers]
    for layer, height in zip(layers, heights):
        w = max(2 * half[n][0] for n in layer)
        y = height / 2  # each column centred on y = 0
        for n in layer:
            nodes[n] = Box(x + w / 2, y - half[n][1], *half[n])
            y -= 2 * half[n][1] + gap_y
        x += w + gap_x
    column = {n: k for k, layer in enumerate(layers) for n in layer}
    taken = list(nodes.values())
    bends, placed, curves = [None] * len(edges), [None] * len(edges), []
    # The simplest edges first: they get the room beside their own arrow.
    order = sorted(range(len(edges)), key=lambda k: (abs(column[edges[k].target] - column[edges[k].source] - 1),
                                                     edges[k].source, edges[k].target))
    for k in order:
        e = edges[k]
        a, b = nodes[e.source], nodes[e.target]
        lw, lh = label_half[k]
        if e.source == e.target:
            # A loop over the top of the node; its label above it (or below, or beside).
            bends[k] = None
            candidates = [(a.x, a.y + a.h + 20 + lh), (a.x + a.w + 6 + lw, a.y + a.h),
                          (a.x - a.w - 6 - lw, a.y + a.h), (a.x, a.y - a.h - 6 - lh)]
            curves.append(Box(a.x, a.y + a.h + 12, a.w * 0.5, 10))
        else:
            p0, p2 = (a.x, a.y), (b.x, b.y)
            avoid = [box for n, box in nodes.items() if n not in (e.source, e.target)]
            rads = _STRAIGHT_FIRST if column[e.target] - column[e.source] == 1 else _BENT_FIRST
            if any(f.source == e.target and f.target == e.source for f in edges):
                rads = tuple(r for r in rads if r > 0)  # two arrows between the same nodes: apart
            bends[k] = _route(p0, p2, avoid, rads)
            normal = (p2[1] - p0[1], p0[0] - p2[0])
            norm = math.hypot(*normal) or 1.0
            candidates = [_bezier(p0, p2, bends[k], t) for t in _ALONG]
            for t in _ALONG[:5]:
                px, py = _bezier(p0, p2, bends[k], t)
                for side in (1, -1):
                    off = side * (lh + 5)
                    candidates.append((px + off * normal[0] / norm, py + off * normal[1] / norm))
            curves += [Box(*_bezier(p0, p2, bends[k], j / 10), 2, 2) for j in range(1, 10)]
        placed[k] = _place(Box(0, 0, lw, lh), candidates, taken)
        taken.append(placed[k])
    outline = list(nodes.values()) + placed + curves
    return _Panel(title, node_text, nodes, list(zip(edges, bends, label_text)), placed, outline)


def _legend(mealy: bool) -> str:
    if mealy:
        return ("Each box is a node: its name, 'start' if the controller may begin there, and its first action. "
                "An arrow n -> n' lists, for each last observation that moves there, 'observation / action taken'. "
                "A number is a probability, printed only where it is below 1.")
    return ("Each box is a node: its name, 'start' if the controller may begin there, and the action it takes. "
            "An arrow n -> n' lists the observations on which the controller moves there ('any': every one). "
            "A number is a probability, printed only where it is below 1.")


def draw_policy(policy, path=None, *, model=None, threshold: float = DEFAULT_THRESHOLD, size=None,
                dpi: int = DEFAULT_DPI):
    """Draw each agent's controller side by side.

    Nodes are boxes holding their name (``n0, n1...``), ``start`` where
    the controller may begin there and the action they take; they stand in
    columns by their distance from the start nodes (a periodic controller's
    layers).  One arrow ``n -> n'`` per successor lists the observations
    moving there (``any``: all of them), wider the more probable.  A number
    is a probability, printed only where it is below 1 (a line under the
    panels says so).  Agents are numbered from 0, as in the policy file.

    Parameters
    ----------
    policy : JointPolicy
    path : str or Path, optional
    model : DecPOMDP, optional
        For action and observation names.
    threshold : float
        Leave out actions and edges with a smaller probability.
    size : (int, int), optional
        Pixels; default as large as the layout needs (the fonts shrink
        where a given size is smaller).
    dpi : int

    Returns
    -------
    matplotlib.figure.Figure
        One axes per agent.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> fig = draw_policy(dp.random_policy(m, 2, seed=0), model=m, size=(1000, 500))
    >>> len(fig.axes), fig.get_size_inches().tolist(), fig.axes[0].get_title()
    (2, [10.0, 5.0], 'agent 0 (named "1" in the model): 2 nodes')
    """
    from matplotlib.patches import FancyArrowPatch

    for i, c in enumerate(policy.controllers):
        _check_drawable(c, i)
    check_drawing(sum(c.size + int(np.count_nonzero(c.lam >= threshold)) for c in policy.controllers),
                  "the policy's controllers")
    fig = figure(size or (100, 100), dpi)
    meter = _Meter(fig)
    panels = []
    for i, c in enumerate(policy.controllers):
        actions = _labels(model, i, "action", _n_actions(c))
        observations = _labels(model, i, "observation", c.observations if _is_mealy(c) else c.lam.shape[1])
        title = f"{_agent_name(model, i)}: {c.size} node{'s' if c.size != 1 else ''}"
        panels.append(_layout_controller(meter, c, observations, actions, threshold, title))
    mealy = any(_is_mealy(c) for c in policy.controllers)
    legend = _legend(mealy)
    extents = [_extent(p.outline) for p in panels]
    title_pt = 26.0
    slots = [(max(w + 30, meter.size(p.title, HEADER_FONT)[0] + 20), h + 30 + title_pt)
             for (w, h), p in zip(extents, panels)]
    # Side by side while that stays within a screen's width, else one above the other.
    across = sum(w for w, _ in slots) <= STACK_WIDTH if size is None else (
        _fit(slots, size, dpi, True) >= _fit(slots, size, dpi, False))
    total_w = sum(w for w, _ in slots) if across else max(w for w, _ in slots)
    total_h = max(h for _, h in slots) if across else sum(h for _, h in slots)
    legend = "\n".join(textwrap.wrap(legend, max(60, int(total_w / 5.2))))
    legend_pt = meter.size(legend, EDGE_FONT)[1] + 14
    if size is None:
        _set_points(fig, total_w, total_h + legend_pt)
    fig_h = fig.get_figheight() * 72
    bottom = legend_pt / fig_h
    room_w, room_h = 1.0, 1.0 - bottom
    scales = []
    left, top = 0.0, 1.0
    for p, (w, h), c in zip(panels, slots, policy.controllers):
        if across:
            fw, fh = room_w * w / total_w, room_h
            rect = [left, bottom, fw, fh - title_pt / fig_h]
            left += fw
        else:
            fw, fh = room_w, room_h * h / total_h
            rect = [0.0, top - fh, fw, fh - title_pt / fig_h]
            top -= fh
        ax, scale = _axes_for(fig, rect, p.outline)
        scales.append(scale)
        ax.set_title(p.title, fontsize=HEADER_FONT * scale)
        patches = {}
        for n, b in p.nodes.items():
            patch = _node_patch("node", b, lw=2.2 if c.nu[n] >= 0.5 else 0.9)
            ax.add_patch(patch)
            patches[n] = patch
            ax.text(b.x, b.y, p.text[n], ha="center", va="center", fontsize=NODE_FONT * scale, zorder=4,
                    linespacing=1.15)
        for (e, rad, text), box in zip(p.edges, p.labels):
            width = 0.6 + 2.2 * e.weight
            a = p.nodes[e.source]
            if rad is None:  # a loop
                start, end = (a.x - a.w * 0.45, a.y + a.h), (a.x + a.w * 0.45, a.y + a.h)
                arrow = FancyArrowPatch(start, end, connectionstyle="arc3,rad=-1.1", arrowstyle="-|>",
                                        mutation_scale=10 * scale, lw=width, color="#555555", zorder=2)
            else:
                b = p.nodes[e.target]
                arrow = FancyArrowPatch((a.x, a.y), (b.x, b.y), patchA=patches[e.source], patchB=patches[e.target],
                                        connectionstyle=f"arc3,rad={rad}", arrowstyle="-|>",
                                        mutation_scale=12 * scale, lw=width, color="#555555", zorder=2)
            ax.add_patch(arrow)
            ax.text(box.x, box.y, text, fontsize=EDGE_FONT * scale, ha="center", va="center", color="#222222",
                    zorder=5, linespacing=1.15,
                    bbox=dict(boxstyle="round,pad=0.12", facecolor="#fff7e6", edgecolor="#e0c89a", lw=0.5))
    fig.text(0.5, bottom / 2, legend, ha="center", va="center", fontsize=EDGE_FONT * min(scales),
             color="#444444", linespacing=1.15)
    if path is not None:
        save_figure(fig, path, dpi)
    return fig
