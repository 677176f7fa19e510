"""Names in ``.dpomdp`` files, shared by the reader and the writer.

MADP's grammar allows names made of a letter, then letters, digits, ``_`` or
``-``, other than its reserved words.  A model's labels need not be such
names, so the writer (:mod:`decpomdp.models.formats.dpomdp_writer`) writes
each label as the name :func:`strict_names` makes of it, and where any name
differs from its label, the original labels in a ``# decpomdp labels: [...]``
comment line (JSON) just before the declaration.  Every reader of the format
accepts such a file; this project's reader
(:mod:`decpomdp.models.formats.dpomdp_reader`) gives the labels back while the
declaration still says what the writer wrote, which it checks by computing
the same map (:func:`restore`).  The grammar, the map and the comment live
here so that the two sides cannot disagree.
"""

from __future__ import annotations

import json
import re

#: MADP's identifiers: a letter, then letters, digits, ``_`` or ``-``.
IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*")

#: Words that cannot be unquoted names: MADP's reserved words plus the matrix
#: keywords, which would make ``start: uniform`` ambiguous.
RESERVED = frozenset({"agents", "discount", "values", "states", "start", "actions", "observations",
                      "T", "O", "R", "uniform", "identity"})

#: The comment line with a declaration's original labels.
LABELS_COMMENT = "# decpomdp labels:"
#: The comment line keeping the model's name (the file's own name is the name where there is none).
NAME_COMMENT = "# decpomdp name:"

#: The letters put before a label that does not begin with a letter, by declaration.
PREFIXES = {"agents": "agent", "states": "s", "actions": "a", "observations": "o"}


def strict_names(labels, prefix: str) -> list:
    """Names in MADP's grammar (a letter, then letters, digits, ``_`` or ``-``) for ``labels``.

    Other characters become ``_``; ``prefix`` goes before a name that does
    not begin with a letter or is a reserved word; a name met before gets its
    position appended, so the names are unique.  The map is deterministic:
    the reader recomputes it to recognise names it can restore.

    Examples
    --------
    >>> strict_names(["0_0", "with space", "uniform", "ok", "é", "*"], "s")
    ['s0_0', 'with_space', 'suniform', 'ok', 's_', 's__5']
    """
    out = []
    for label in labels:
        name = re.sub(r"[^A-Za-z0-9_\-]", "_", str(label))
        if not name[:1].isalpha() or name in RESERVED:
            name = prefix + name
        out.append(name)
    taken, result = set(out), []
    used: set = set()
    for k, name in enumerate(out):
        if name in used:
            name = f"{name}_{k}"
            while name in used or name in taken:
                name += "_"
        used.add(name)
        result.append(name)
    return result


def labels_comment(labels) -> str:
    """The comment line that keeps ``labels`` (strings) for the declaration after it.

    Examples
    --------
    >>> labels_comment(["with space", "ok"])
    '# decpomdp labels: ["with space", "ok"]'
    """
    return f"{LABELS_COMMENT} {json.dumps(list(labels))}"


def name_comment(name: str) -> str:
    """The comment line that keeps a model's name.

    Examples
    --------
    >>> name_comment("door-robots"), read_name_comment(name_comment("door-robots")[len(NAME_COMMENT):])
    ('# decpomdp name: "door-robots"', 'door-robots')
    """
    return f"{NAME_COMMENT} {json.dumps(str(name))}"


def read_name_comment(text: str):
    """The name the rest of a comment line (after :data:`NAME_COMMENT`) gives; None where it gives
    none (a comment: anything unreadable is ignored)."""
    try:
        name = json.loads(text)
    except (ValueError, RecursionError):
        return None
    return name if isinstance(name, str) and name else None


def read_labels_comment(text: str):
    """The labels that the rest of a comment line (after :data:`LABELS_COMMENT`)
    gives, as a tuple; ``None`` where it gives none.  It is a comment: anything
    unreadable is ignored.

    Examples
    --------
    >>> read_labels_comment(' ["with space", "ok"]'), read_labels_comment(" [1, 2]")
    (('with space', 'ok'), None)
    """
    try:
        labels = json.loads(text)
    except (ValueError, RecursionError):
        return None
    if isinstance(labels, list) and labels and all(isinstance(x, str) for x in labels):
        return tuple(labels)
    return None


def restore(names: tuple, original, declaration: str) -> tuple:
    """``original`` (the labels a comment gave, or ``None``) if they are the
    labels the writer turned into ``names`` for ``declaration`` (``"states"``,
    ``"actions"``...), else ``names``.

    Examples
    --------
    >>> restore(("with_space", "ok"), ("with space", "ok"), "states")
    ('with space', 'ok')
    >>> restore(("edited", "ok"), ("with space", "ok"), "states")
    ('edited', 'ok')
    """
    if original is not None and len(set(original)) == len(original) and \
            tuple(strict_names(original, PREFIXES[declaration])) == names:
        return original
    return names
