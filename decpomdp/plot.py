"""Pictures of solve results: value and likelihood against iteration and time.

Needs matplotlib (``pip install 'decpomdp[plot]'``).  The figures are drawn
on an off-screen Agg canvas, never through :mod:`matplotlib.pyplot`, so
plotting works without a display and leaves pyplot's global state alone.
"""

from __future__ import annotations

import numbers
from pathlib import Path

import numpy as np

from .files import atomic_output, check_memory
from .solver.document import read_result, result_runs

#: Default picture size in pixels (width, height) and resolution.
DEFAULT_SIZE = (1000, 700)
DEFAULT_DPI = 100


#: Bytes of memory per pixel of a picture while it is drawn (RGBA, and the renderer's copy).
PIXEL_BYTES = 8
#: The lowest resolution that draws text (below, the labels' fonts are less than a pixel high).
MIN_DPI = 20


def check_picture(size, dpi) -> None:
    """A :class:`ValueError` for a picture size or resolution that is not a positive integer, and a
    :class:`~decpomdp.files.ResourceError` for one whose pixels would pass the memory limit.

    Examples
    --------
    >>> check_picture((10**6, 10**6), 100)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    decpomdp.files.ResourceError: a picture of 1000000 x 1000000 pixels would need about 7.28 TiB, ...
    """
    for what, value, least in (("width", size[0], 1), ("height", size[1], 1), ("resolution (dpi)", dpi, MIN_DPI)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
            raise ValueError(f"picture {what} must be an integer >= {least}"
                             f"{' pixels' if what != 'resolution (dpi)' else ''}, got {value!r}")
    check_memory(PIXEL_BYTES * size[0] * size[1], f"a picture of {size[0]} x {size[1]} pixels",
                 "draw a smaller picture (--width, --height)")


def figure(size=DEFAULT_SIZE, dpi: int = DEFAULT_DPI):
    """An empty matplotlib figure of ``size`` pixels on an off-screen Agg canvas.

    Examples
    --------
    >>> figure((300, 200), 100).get_size_inches().tolist()
    [3.0, 2.0]
    >>> figure((0, 200), 100)
    Traceback (most recent call last):
    ...
    ValueError: picture width must be an integer >= 1 pixels, got 0
    """
    check_picture(size, dpi)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path, dpi: int = DEFAULT_DPI) -> None:
    """Write ``fig`` to ``path`` (format from the extension, PNG without one) at exactly its pixel
    size, atomically and never where :func:`decpomdp.files.check_output` refuses it."""
    fmt = Path(path).suffix.lower().lstrip(".") or "png"
    with atomic_output(path, "picture") as tmp:
        fig.savefig(tmp, dpi=dpi, format=fmt)


def phase_changes(phases) -> list:
    """The indices where a run's phase changes (a new start or step inside the restart), with
    the new phase.

    Examples
    --------
    >>> phase_changes(["mbdp", "em", "em", "sweep"])
    [(1, 'em'), (3, 'sweep')]
    """
    return [(i, p) for i, (q, p) in enumerate(zip(phases, phases[1:]), start=1) if p != q]


def run_label(run) -> str:
    """A run's legend entry: its restart, its planner and its phases in order (``restart 1:
    periodic, mbdp > em > sweep``).

    Examples
    --------
    >>> run_label({"restart": 1, "planner": "periodic", "phase": ["mbdp", "em", "em", "sweep"], "best": True})
    'restart 1: periodic, mbdp > em > sweep (best)'
    """
    phases = " > ".join(dict.fromkeys(run["phase"]))
    who = f"{run['planner']}, {phases}" if run.get("planner") else phases
    return f"restart {run['restart']}: {who}" + (" (best)" if run["best"] else "")


#: Markers of the phases where a run's phase changes (others: a plain dot).
PHASE_MARKERS = {"em": "v", "mbdp": "s", "polish": "D", "sweep": "^", "grow": "P", "open-loop": "o"}


def plot_result(result, path=None, *, size=DEFAULT_SIZE, dpi: int = DEFAULT_DPI, title: str | None = None):
    """Value and likelihood against iteration and against each restart's own time, a line per restart.

    A restart may hold several phases (a periodic start's MBDP search, then
    EM from it, then sweeps): a marker shows where each new phase begins, so
    a fall of the value there (EM from a new start) is told apart from EM,
    which never lowers the likelihood within a phase.

    Parameters
    ----------
    result : SolveResult, dict or path
        See :func:`~decpomdp.solver.result_runs`.
    path : str or Path, optional
        Write the picture there (PNG, PDF, SVG... by extension).
    size : (int, int)
        Width and height in pixels.
    dpi : int
    title : str, optional
        Default: the model and the best value, when known.

    Returns
    -------
    matplotlib.figure.Figure
        Four panels: value/iteration, value/seconds, likelihood/iteration,
        likelihood/seconds; the seconds are each restart's since its first
        record.  The best run is drawn thick and dark, the others thin; the
        legend names each restart's planner and phases.

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), nodes=2, restarts=3, max_iter=20)
    >>> fig = plot_result(r, size=(600, 400))
    >>> [ax.get_xlabel() for ax in fig.axes]
    ['iteration', "seconds since the restart's first record", 'iteration', "seconds since the restart's first record"]
    """
    doc = None
    if isinstance(result, (str, Path)):
        doc = result = read_result(result)
    elif isinstance(result, dict):
        doc = result
    runs = result_runs(result)
    fig = figure(size, dpi)
    axes = fig.subplots(2, 2, sharex="col")
    colours = _colours(len(runs))
    marked = set()
    for run, colour in zip(runs, colours):
        style = dict(lw=2.2, color="black", zorder=3) if run["best"] else dict(lw=0.9, color=colour, alpha=0.8)
        seconds = run["seconds"] - run["seconds"][0] if len(run["seconds"]) else run["seconds"]
        changes = phase_changes(run["phase"])
        for row, key in enumerate(("value", "likelihood")):
            axes[row][0].plot(run["iteration"], run[key], label=run_label(run), **style)
            axes[row][1].plot(seconds, run[key], **style)
            for i, phase in changes:
                marker = PHASE_MARKERS.get(phase, ".")
                label = f"{phase} begins" if (row == 0 and phase not in marked) else None
                marked.add(phase) if row == 0 else None
                for col, x in ((0, run["iteration"][i]), (1, seconds[i])):
                    axes[row][col].plot([x], [run[key][i]], marker=marker, ms=6, ls="none", mfc="white",
                                        mec=style["color"], zorder=4, label=label if col == 1 else None)
    axes[0][0].set_ylabel("value")
    axes[1][0].set_ylabel("likelihood P(r = 1)")
    for row in axes:
        row[0].set_xlabel("iteration")
        row[1].set_xlabel("seconds since the restart's first record")
    for ax in axes[0]:
        ax.xaxis.label.set_visible(False)  # the columns share their x axis
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
    if len(runs) <= 12:
        axes[0][0].legend(fontsize="small", loc="lower right")
    if marked:
        axes[0][1].legend(fontsize="small", loc="lower right", title="where a restart's phase changes",
                          title_fontsize="small")
    if title is None:
        bits = []
        if doc is not None and doc.get("model"):
            bits.append(str(doc["model"]))
        value = doc.get("value") if doc is not None else getattr(result, "value", None)
        if value is not None:
            bits.append(f"best value {value:.6g}")
        bits.append(f"{len(runs)} restart{'s' if len(runs) != 1 else ''}")
        title = ", ".join(bits)
    fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path, dpi)
    return fig


def _colours(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(x) for x in (np.linspace(0.05, 0.9, n) if n > 1 else [0.4])]
