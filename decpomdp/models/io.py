"""Reading and writing model files, told apart by their extension."""

from __future__ import annotations

import warnings
from pathlib import Path

from .formats import load_dpomdp, load_ndpomdp, save_dpomdp


def load(path, discount=None, **options):
    """Read a model file: ``.dpomdp`` / ``.dpomdp.gz`` (MADP) or ``.ndpomdp``.

    Parameters
    ----------
    path : str or Path
    discount : float, optional
        Overrides the file's discount (most files say 1; the paper uses 0.9).
    **options
        The reader's options: ``split_observations`` for ``.dpomdp`` (see
        :func:`~decpomdp.models.formats.dpomdp_reader.load_dpomdp`); ``split_states``,
        ``split_tol`` for ``.ndpomdp`` (see
        :func:`~decpomdp.models.formats.ndpomdp_builder.load_ndpomdp`); ``memory_limit``
        for both (bytes or ``"8G"``: files needing more are refused with a
        :class:`~decpomdp.files.ResourceError` before their tables are built;
        default ``DECPOMDP_MEMORY_LIMIT`` or 8 GiB).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import decpomdp as dp
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "tiger.dpomdp"
    >>> dp.save(dp.models.dectiger(), path)
    >>> dp.load(path, discount=0.9).n_states
    2
    >>> dp.load(path, split_observations=True).observations[0].name
    'O1'
    """
    name = Path(path).name.lower()
    if name.endswith(".dpomdp") or name.endswith(".dpomdp.gz"):
        reader, allowed = load_dpomdp, {"split_observations", "memory_limit"}
    elif name.endswith(".ndpomdp"):
        reader, allowed = load_ndpomdp, {"split_states", "split_tol", "memory_limit"}
    else:
        raise ValueError(f"{path}: unknown model file type (expected .dpomdp, .dpomdp.gz or .ndpomdp)")
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise TypeError(f"{path}: unknown loader options {unknown} (this file type takes {sorted(allowed)})")
    return reader(path, discount=discount, **options)


def save(model, path, memory_limit=None) -> None:
    """Write ``model`` as a ``.dpomdp`` file (factored models are flattened, with a
    :class:`FlatteningWarning`).

    Names follow MADP's grammar, so every reader of the format accepts the
    file; labels that are not such names, and the model's name, are kept in
    comments that :func:`load` reads back.  The format has one state variable:
    a model of several (or with several reward or observation factors) is
    written as its joint tables, and the warning says what becomes of it.  A model whose flat tables would need more than
    ``memory_limit`` (default ``DECPOMDP_MEMORY_LIMIT`` or 8 GiB) is refused
    with a :class:`~decpomdp.files.ResourceError` before they are built.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import decpomdp as dp
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "tiger.dpomdp.gz"
    >>> dp.save(dp.models.dectiger(), path)
    >>> dp.load(path).agents[0].action.labels, dp.load(path).name
    (('listen', 'open-left', 'open-right'), 'dectiger')
    """
    if len(model.states) > 1:
        names = ", ".join(v.name for v in model.states[:6]) + (", ..." if len(model.states) > 6 else "")
        warnings.warn(f"{path}: model {model.name} has {len(model.states)} state variables ({names}); the .dpomdp "
                      f"format has one, so it is written flat: the file's state s has {model.n_states:,} values, "
                      "one per joint state, and the factors' structure is not kept", FlatteningWarning, stacklevel=2)
    save_dpomdp(model, path, memory_limit=memory_limit)


class FlatteningWarning(UserWarning):
    """:func:`save` wrote a factored model as the flat tables of the ``.dpomdp`` format."""
