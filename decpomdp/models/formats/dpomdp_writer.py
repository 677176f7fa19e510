"""Writing a model as a MADP ``.dpomdp`` file.

:func:`save_dpomdp` flattens the model (one joint state, joint actions and
observations) and writes the preamble, then the rows of ``T`` and ``O`` (each
as a dense row or as single entries, whichever is shorter) and one ``R:``
line per nonzero reward.  Numbers are written with ``repr``, so the reader
gives back bitwise identical tables.  Labels are written as MADP names
(:mod:`decpomdp.models.formats.dpomdp_names`), so every reader of the format
accepts the file, and this project's reader restores the original labels.
"""

from __future__ import annotations

import gzip
import itertools
import math
from pathlib import Path

import numpy as np

from ...files import atomic_output, check_memory, check_output
from ..flat import joint_tables
from .dpomdp_names import PREFIXES, labels_comment, name_comment, strict_names


def _names_field(labels, what, count_ok=True) -> list:
    """A declaration's lines: the count when the labels are the default ``0..k-1``,
    else MADP names, preceded by a comment with the labels where the names differ
    from them (see :mod:`decpomdp.models.formats.dpomdp_names`)."""
    labels = [str(label) for label in labels]
    if count_ok and labels == [str(i) for i in range(len(labels))]:
        return [str(len(labels))]
    names = strict_names(labels, PREFIXES[what])
    if names == labels:
        return [" ".join(names)]
    return [labels_comment(labels), " ".join(names)]


def _state_labels(model) -> list:
    """Labels of the joint state: the variable's own for a flat model, labels
    joined with '_' (or numbered, should joining be ambiguous) otherwise."""
    if len(model.states) == 1:
        return list(model.states[0].labels)
    joined = ["_".join(parts) for parts in itertools.product(*[v.labels for v in model.states])]
    if len(set(joined)) == len(joined):
        return joined
    return [str(i) for i in range(len(joined))]


def _rows_text(prefixes, table, sparse_prefix):
    """Lines for a table of distributions ``table[row, col]``: a dense row
    under ``prefix :`` or one ``prefix : col : p`` line per nonzero entry,
    whichever is shorter (a rough guess by the number of nonzeros)."""
    out = []
    width = table.shape[1]
    # -0.0 is kept: skipping it would read back as +0.0.
    keep = (table != 0) | np.signbit(table)
    counts = keep.sum(axis=1)
    values = table.tolist()
    for r, prefix in enumerate(prefixes):
        row = values[r]
        if counts[r] * 4 > width:
            out.append(f"{prefix} :\n" + " ".join(map(repr, row)))
        else:
            for c in np.flatnonzero(keep[r]).tolist():
                out.append(f"{prefix} : {sparse_prefix[c]} : {row[c]!r}")
    return out


def _reward_table(model) -> np.ndarray:
    """``R (S, JA)``: the sum of the reward factors broadcast over the state and
    action variables in model order.  Same terms as
    :func:`~decpomdp.models.flat.joint_tables`, but the sum starts from the
    first factor rather than from 0, which would turn -0.0 into 0.0."""
    order = [v.name for v in model.states] + [a.action.name for a in model.agents]
    sizes = [v.size for v in model.states] + [a.action.size for a in model.agents]
    total = np.zeros(sizes)
    for k, f in enumerate(model.rewards):
        present = [name for name in order if name in f.inds]
        table = f.transpose(present).reshape([n if name in f.inds else 1 for name, n in zip(order, sizes)])
        total = np.broadcast_to(table, sizes).astype(float) if k == 0 else total + table
    return total.reshape(model.n_states, -1)


def save_dpomdp(model, path, memory_limit=None) -> None:
    """Write ``model`` as a MADP ``.dpomdp`` file (gzip-compressed when ``path``
    ends in ``.gz``).

    Factored models are flattened (:func:`decpomdp.models.flat.joint_tables`);
    numbers are written with ``repr`` so that
    :func:`~decpomdp.models.formats.dpomdp_reader.load_dpomdp` reads back
    bitwise identical b0, T, O and R, the discount and all labels.  Names
    follow MADP's grammar, so MADP's own parser accepts the file; labels that
    are not such names are kept in comments (see
    :mod:`decpomdp.models.formats.dpomdp_names`).

    Parameters
    ----------
    model : DecPOMDP
    path : str or Path
    memory_limit : int or str, optional
        The flat tables and their text must fit this limit (see
        :func:`decpomdp.files.check_memory`); a :class:`~decpomdp.files.ResourceError`
        is raised before anything is built otherwise.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> import decpomdp as dp
    >>> from decpomdp.models.formats.dpomdp_reader import load_dpomdp
    >>> path = os.path.join(tempfile.mkdtemp(), "tiger.dpomdp")
    >>> save_dpomdp(dp.models.dectiger(), path)
    >>> back = load_dpomdp(path)
    >>> all(np.array_equal(x, y) for x, y in zip(joint_tables(back), joint_tables(dp.models.dectiger())))
    True
    """
    path = Path(path)
    check_output(path, "model file")  # before the tables are built
    S = model.n_states
    JA = math.prod(a.action.size for a in model.agents)
    JO = math.prod(a.observation.size for a in model.agents)
    entries = S * JA * S + JA * S * JO
    # The flat tables, their copies and their text (about 25 characters a number, twice while joined).
    check_memory(100 * entries, f"writing {model.name} as a .dpomdp file: the joint tables ({S} states, {JA} joint "
                                f"actions, {JO} joint observations: {entries:.3g} entries of T and O, as numbers and "
                                f"text)", "a factored model this large cannot be written as a flat .dpomdp file; keep "
                                          "it in Python, or write a smaller instance", limit=memory_limit)
    b0, T, O, _ = (np.asarray(x, dtype=float) for x in joint_tables(model))
    R = _reward_table(model)
    asizes = [a.action.size for a in model.agents]
    osizes = [a.observation.size for a in model.agents]
    ja_text = [" ".join(map(str, idx)) for idx in itertools.product(*[range(n) for n in asizes])]
    jo_text = [" ".join(map(str, idx)) for idx in itertools.product(*[range(n) for n in osizes])]
    states = [str(i) for i in range(S)]
    names = [a.name for a in model.agents]
    def declaration(key, labels, count_ok=True):
        *comment, field = _names_field(labels, key, count_ok)
        return [*comment, f"{key}: {field}"]

    def rows(labels_per_agent, key):
        return [line for labels in labels_per_agent for line in _names_field(labels, key)]

    lines = [
        f"# {model.name.splitlines()[0] if model.name else ''}: written by decpomdp (MADP .dpomdp format, numbers "
        "in full precision)",
        name_comment(model.name),
        *(["agents: " + str(len(names))] if names == [str(i + 1) for i in range(len(names))]
          else declaration("agents", names, count_ok=False)),
        f"discount: {float(model.discount)!r}",
        "values: reward",
        *declaration("states", _state_labels(model)),
        "start:",
        " ".join(map(repr, b0.tolist())),
        "actions:",
        *rows([a.action.labels for a in model.agents], "actions"),
        "observations:",
        *rows([a.observation.labels for a in model.agents], "observations"),
    ]
    # T rows are (ja, s) over s'; O rows (ja, s') over jo.
    T_rows = T.transpose(1, 0, 2).reshape(JA * S, S)
    lines += _rows_text([f"T: {ja_text[j]} : {s}" for j in range(JA) for s in range(S)], T_rows, states)
    lines += _rows_text([f"O: {ja_text[j]} : {s}" for j in range(JA) for s in range(S)], O.reshape(JA * S, JO),
                        jo_text)
    values = R.tolist()
    keep = (R != 0) | np.signbit(R)
    for s, j in zip(*np.nonzero(keep)):
        lines.append(f"R: {ja_text[j]} : {s} : * : * : {values[s][j]!r}")
    text = "\n".join(lines) + "\n"
    with atomic_output(path, "model file") as tmp:
        if path.name.lower().endswith(".gz"):
            with gzip.open(tmp, "wt", encoding="utf-8") as handle:
                handle.write(text)
        else:
            tmp.write_text(text, encoding="utf-8")
