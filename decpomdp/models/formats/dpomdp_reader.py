"""Reading MADP's ``.dpomdp`` files (and SDM'Studio's dialect) into a flat model.

The format (documented in MADP's ``example.dpomdp``) is line based: a preamble
of ``agents:``, ``discount:``, ``values:``, ``states:``, ``start``,
``actions:`` and ``observations:`` entries, then any number of ``T:``, ``O:``
and ``R:`` lines, later lines overriding earlier ones entry by entry.  Every
form of MADP's grammar is accepted:

* joint actions / observations as one joint index (agent 0 most significant,
  as MADP enumerates them), as one token per agent (indices, names or ``*``),
  or as ``*``;
* ``T: ja : s : s' : p``, ``T: ja : s :`` + a row, ``T: ja :`` + an
  ``|S| x |S|`` matrix, ``uniform`` or ``identity``;
* ``O: ja : s' : jo : p``, ``O: ja : s' :`` + a row, ``O: ja :`` + an
  ``|S| x |JO|`` matrix or ``uniform``;
* ``R: ja : s : s' : jo : r``, ``R: ja : s : s' :`` + a row over joint
  observations, ``R: ja : s :`` + an ``|S| x |JO|`` matrix (rows ``s'``);
* ``start:`` as a vector (on the same or the next line), ``uniform``, a state
  name or index, ``start include: ...`` and ``start exclude: ...``;
* ``values: cost`` (rewards are negated).

SDM'Studio writes names in double quotes (``"S00"``, ``"*"``,
``values: "reward"``) and a short reward line ``R: ja : s : r`` meaning every
``s'`` and joint observation; both are accepted.  Blank lines and ``#``
comments may appear anywhere.

Rewards that depend on ``s'`` or on the joint observation are reduced to the
expected reward ``R(s, ja) = sum_{s', jo} T(s'|s,ja) O(jo|ja,s') R(s,ja,s',jo)``
under the file's own T and O, which is all that expected-value planning needs.

Anything malformed raises :class:`DpomdpParseError` naming the file, the line
and what was expected; distributions are never renormalised.  Probabilities
may lie outside [0, 1] by at most :data:`SUM_TOLERANCE` (the tolerance of
the row sums): entries up to ``1 + SUM_TOLERANCE`` are kept as written, entries
down to ``-SUM_TOLERANCE`` (printing round-off of 0) are read as 0; the row
sums are checked afterwards.  A UTF-8 byte order mark is skipped.

Sizes are checked before anything that grows with them is built: every
declaration (``states: N``, each agent's ``actions:`` and ``observations:``)
is checked against the memory its tables will need at least, and the tables
as a whole before they are allocated, against the memory limit of
:func:`decpomdp.files.check_memory` (8 GiB unless ``DECPOMDP_MEMORY_LIMIT``
or the ``memory_limit`` option says otherwise); an excess raises
:class:`~decpomdp.files.ResourceError` naming the file, the line, the sizes
and the limit.

Labels that the writer (:mod:`decpomdp.models.formats.dpomdp_writer`) had
to change into MADP names are restored from its ``# decpomdp labels: [...]``
comment lines while the declaration still says what the writer wrote (see
:mod:`decpomdp.models.formats.dpomdp_names`).
"""

from __future__ import annotations

import difflib
import gzip
import io
import math
import re
from pathlib import Path

import numpy as np

from ...dbn import Factor, Variable
from ...files import check_memory, read_input
from ..flat import make_agents
from ..model import DecPOMDP
from .dpomdp_names import (IDENTIFIER, LABELS_COMMENT, NAME_COMMENT, RESERVED, read_labels_comment, read_name_comment,
                           restore)

#: Distributions (b0, rows of T and O) must sum to 1 within this tolerance.
SUM_TOLERANCE = 1e-6

#: Bytes counted per declared label (the string, its tuple slot and its
#: index entry) when estimating memory before the labels are built.
LABEL_BYTES = 200

#: What a file too large for the memory limit can do instead.
_TOO_LARGE = ("check the declared sizes; a model this large does not fit as dense tables (raise the limit only if "
              "the machine has the memory)")

#: The preamble sections, in MADP's order (this reader accepts any order that
#: keeps ``agents`` before ``actions``/``observations`` and ``states`` before
#: ``start``).
PREAMBLE = ("agents", "discount", "values", "states", "start", "actions", "observations")

_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
# Characters that can occur in a line of numbers; anything else (letters other
# than e/E, '_' that Python's float() would accept, "nan", "inf") is refused.
_NUMERIC_TEXT = re.compile(r"[0-9eE.+\-\s]*")
# Quoted tokens (with \" and \\ escapes), separators, comments and bare tokens.
_QUOTED_LINE = re.compile(r'"((?:[^"\\]|\\.)*)"|(:)|(#)|([^\s:"#]+)|(")')


class DpomdpParseError(ValueError):
    """A ``.dpomdp`` file is malformed.

    The message reads ``FILE:LINE: what is wrong / what was expected``;
    the parts are also available as ``path``, ``line`` (``None``
    when no single line is to blame) and ``reason``.

    Examples
    --------
    >>> str(DpomdpParseError("tiger.dpomdp", 12, "expected a number"))
    'tiger.dpomdp:12: expected a number'
    """

    def __init__(self, path, line, reason):
        self.path = str(path)
        self.line = line
        self.reason = reason
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {reason}")

    def __reduce__(self):
        return (type(self), (self.path, self.line, self.reason))


class _Quoted(str):
    """A token written in double quotes (SDM'Studio): always a name, never an index."""

    __slots__ = ()


#: Marks a wildcard position (``*``): every value of that index.
_ALL = slice(None)


def _is_int(token) -> bool:
    return token.isascii() and token.isdigit() and not isinstance(token, _Quoted)


def _tokens(field):
    """Tokens of one ``:``-separated field (a string on the fast path, a list
    of tokens already split for lines with quotes)."""
    return field.split() if isinstance(field, str) else field


def _field_text(field) -> str:
    return field.strip() if isinstance(field, str) else " ".join(f'"{t}"' if isinstance(t, _Quoted) else t
                                                                   for t in field)


def _is_empty(field) -> bool:
    return not field.strip() if isinstance(field, str) else not field


def _put(array, index, value):
    """``array[index] = value`` where each position of ``index`` is an int, a
    full slice or an array of indices (a partial wildcard such as ``a12 *``);
    arrays are combined as an outer product, not zipped as numpy would."""
    if any(isinstance(k, np.ndarray) for k in index):
        index = np.ix_(*[np.atleast_1d(np.arange(array.shape[d])[k]) for d, k in enumerate(index)])
    array[index] = value


#: Bytes of memory counted per byte of file text while it is read and split into lines (an upper bound).
TEXT_BYTES = 6


def _read_text(path: Path, memory_limit=None) -> str:
    def reserve(size):
        check_memory(TEXT_BYTES * size, f"{path}: reading {size} bytes of text", _TOO_LARGE, limit=memory_limit)

    # Any file (a device, a FIFO too) is read within the memory limit, then its text.
    raw = read_input(path, "model file", TEXT_BYTES, _TOO_LARGE, memory_limit)
    try:
        if path.name.lower().endswith(".gz"):
            chunks, total = [], 0
            with gzip.GzipFile(fileobj=io.BytesIO(raw), mode="rb") as handle:
                while True:  # in pieces: a small .gz file may hold a huge text
                    chunk = handle.read(2**24)
                    if not chunk:
                        break
                    total += len(chunk)
                    reserve(total)
                    chunks.append(chunk)
            data = b"".join(chunks)
        else:
            data = raw
    except (gzip.BadGzipFile, EOFError) as exc:
        raise DpomdpParseError(path, None, f"not a readable gzip file ({exc})") from None
    if data.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte order mark
        data = data[3:]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        # Old files carry Latin-1 comments; decoding byte-per-character never fails.
        text = data.decode("latin-1")
    # Line ends of any system: LF, CR LF, and the CR alone of old Macs.
    return text.replace("\r\n", "\n").replace("\r", "\n") if "\r" in text else text


class _Parser:
    """One pass over the logical lines of a file, filling dense tables."""

    def __init__(self, path: Path, text: str, memory_limit=None):
        self.path = path
        self.memory_limit = memory_limit
        self.label_comments: dict = {}  # raw line number of a declaration -> the labels its comment gives
        self.name = None  # the model's name, where a comment keeps it
        self.lines = self._logical_lines(text)
        self.last_line = text.rstrip("\n").count("\n") + 1  # reported for what is missing at the end
        self.sections: dict = {}  # section name -> line number
        self.agent_names = None
        self.n_agents = None
        self.discount = None
        self.cost = False
        self.state_labels = None
        self.action_labels = None
        self.observation_labels = None
        self.tables_ready = False
        self.seen = {"T": False, "O": False}

    # -- lexing -----------------------------------------------------------------
    def _logical_lines(self, text: str) -> list:
        """``(line number, text, fields)`` for each non-blank line, comments cut.

        Lines without quotes keep their text (split lazily, and split fields
        serve as cache keys); lines with quotes are tokenised here into
        fields of tokens so that quoted names may hold spaces, ``:`` or ``#``.
        """
        out = []
        for number, raw in enumerate(text.split("\n"), 1):
            if raw.startswith(LABELS_COMMENT):
                self._label_comment(raw[len(LABELS_COMMENT):], number)
                continue
            if raw.startswith(NAME_COMMENT):
                self.name = read_name_comment(raw[len(NAME_COMMENT):]) or self.name
                continue
            if '"' in raw:
                fields = self._split_quoted(raw, number)
                if fields != [[]]:
                    out.append((number, None, fields))
                continue
            cut = raw.find("#")
            if cut >= 0:
                raw = raw[:cut]
            raw = raw.strip()
            if raw:
                out.append((number, raw, None))
        return out

    def _label_comment(self, text: str, number: int) -> None:
        """Keep the labels of a ``# decpomdp labels: [...]`` comment for the next line (a comment:
        anything unreadable is ignored)."""
        labels = read_labels_comment(text)
        if labels is not None:
            self.label_comments[number + 1] = labels

    def _split_quoted(self, raw: str, number: int) -> list:
        fields = [[]]
        for match in _QUOTED_LINE.finditer(raw):
            quoted, colon, hash_, bare, stray = match.groups()
            if hash_:
                break
            if stray:
                self.fail(number, "unterminated double quote")
            if colon:
                fields.append([])
            elif bare is not None:
                fields[-1].append(bare)
            else:
                fields[-1].append(_Quoted(re.sub(r"\\(.)", r"\1", quoted)))
        return fields

    def fail(self, line, reason):
        raise DpomdpParseError(self.path, line, reason)

    def reserve(self, line, what, nbytes, advice=_TOO_LARGE):
        """Refuse (:class:`~decpomdp.files.ResourceError`) what would need more than the memory limit."""
        where = f"{self.path}:{line}: " if line is not None else f"{self.path}: "
        check_memory(nbytes, where + what, advice, limit=self.memory_limit)

    def known_sizes(self):
        """``(S, JA, JO)`` as far as declared so far (1 for what is not)."""
        S = len(self.state_labels) if self.state_labels is not None else 1
        JA = math.prod(len(a) for a in self.action_labels) if self.action_labels else 1
        JO = math.prod(len(o) for o in self.observation_labels) if self.observation_labels else 1
        return S, JA, JO

    def reserve_declaration(self, line, what, S, JA, JO, labels):
        """Before building a declaration's labels: the transition and observation tables
        it implies (at least ``JA S^2 + JA S JO`` floats, with the sizes known so far) and
        ``labels`` labels must fit the memory limit."""
        nbytes = 8 * (JA * S * S + JA * S * JO) + LABEL_BYTES * labels
        self.reserve(line, f"{what} (transition and observation tables of at least {JA * S * S + JA * S * JO:.3g} "
                           f"entries: {JA} joint actions, {S} states, {JO} joint observations)", nbytes)

    # -- small readers --------------------------------------------------------------
    def number(self, field, line, what) -> float:
        toks = _tokens(field)
        if len(toks) != 1 or not _NUMBER.fullmatch(toks[0]):
            self.fail(line, f"expected {what} (one number), found {_field_text(field)!r}")
        value = float(toks[0])
        if not math.isfinite(value):
            self.fail(line, f"{what} {toks[0]} is not a finite number")
        return value

    def probability(self, field, line) -> float:
        value = self.number(field, line, "a probability")
        if not 0.0 <= value <= 1.0:
            if not -SUM_TOLERANCE <= value <= 1.0 + SUM_TOLERANCE:
                self.fail(line, f"probability {value!r} is outside [0, 1] by more than the tolerance "
                                f"{SUM_TOLERANCE:g}")
            if value < 0:
                value = 0.0  # round-off of 0 (see the module notes)
        return value

    def count(self, token, line, what) -> int:
        if len(token) > 12:
            self.fail(line, f"{what} {token[:20]}... is too large")
        value = int(token)
        if value < 1:
            self.fail(line, f"{what} must be at least 1, got {value}")
        return value

    def declared_count(self, toks, line, what) -> int:
        """How many names a declaration line declares (a count or a list)."""
        if len(toks) == 1 and _is_int(toks[0]):
            return self.count(toks[0], line, f"number of {what}")
        return len(toks)

    def names(self, toks, line, what, reserve=None) -> tuple:
        """A count or a list of names (a declaration line); ``reserve(k)`` is
        called with the number of names before their labels are built."""
        k = self.declared_count(toks, line, what)
        if reserve is not None:
            reserve(k)
        if len(toks) == 1 and _is_int(toks[0]):
            return tuple(str(i) for i in range(k))
        for t in toks:
            if not isinstance(t, _Quoted) and (not IDENTIFIER.fullmatch(t) or t in RESERVED):
                self.fail(line, f"expected a number of {what} or {what[:-1]} names (a letter followed by "
                                f"letters, digits, '_' or '-', or a quoted name), found {t!r}")
        if len(set(toks)) != len(toks):
            dupes = sorted({t for t in toks if toks.count(t) > 1})
            self.fail(line, f"{what} names used twice: {dupes}")
        # The labels the writer changed to these names, if a comment gives them (see dpomdp_names).
        return restore(tuple(str(t) for t in toks), self.label_comments.get(line), what)

    def data_rows(self, i, rows, line, what, numbers=None):
        """The ``rows`` lines after logical line ``i`` as token lists, checked to
        be data lines (no ``:``); with ``numbers`` (the keywords allowed instead)
        each line is also checked to hold numbers only, so that a stray word is
        reported at its own line."""
        out = []
        for k in range(1, rows + 1):
            if i + k >= len(self.lines):
                self.fail(line, f"expected {rows} line(s) of {what} after this line, found {k - 1} before the end "
                                f"of the file")
            number, text, fields = self.lines[i + k]
            if text is not None:
                if ":" in text:
                    self.fail(number, f"expected {rows} line(s) of {what} after line {line}, found {k - 1}")
                if numbers is not None and not _NUMERIC_TEXT.fullmatch(text):
                    self.not_a_number(number, text.split(), what, numbers, k == 1)
                out.append((number, text))
            else:
                if len(fields) > 1:
                    self.fail(number, f"expected {rows} line(s) of {what} after line {line}, found {k - 1}")
                if numbers is not None:
                    self.not_a_number(number, fields[0], what, numbers, k == 1)
                out.append((number, fields[0]))
        return out

    def not_a_number(self, number, toks, what, keywords, first):
        """Fail at the first token of ``toks`` that is not a number, naming it (and the
        keyword it may be a typo for); return if there is none."""
        for t in toks:
            if isinstance(t, _Quoted) or not _NUMBER.fullmatch(t):
                close = difflib.get_close_matches(str(t).lower(), keywords or ("uniform", "identity"), n=1, cutoff=0.6)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                if first and len(toks) == 1 and IDENTIFIER.fullmatch(t):
                    ok = "".join(f" or {w!r}" for w in keywords)
                    self.fail(number, f"unknown keyword {str(t)!r} ({what}: expected numbers{ok}){hint}")
                self.fail(number, f"expected a number ({what}), found {str(t)!r}{hint}")

    def keyword(self, i):
        """``uniform``/``identity`` if logical line ``i + 1`` is just that word."""
        if i + 1 >= len(self.lines):
            return None
        _, text, fields = self.lines[i + 1]
        toks = text.split() if text is not None else (fields[0] if len(fields) == 1 else [])
        if len(toks) == 1 and toks[0] in ("uniform", "identity", "reset"):
            return str(toks[0])
        return None

    def matrix(self, i, line, rows, cols, what, probabilities, allowed=()):
        """Read what follows header line ``i``: a keyword in ``allowed`` or a
        ``rows x cols`` block of numbers.  Returns ``(keyword or array, next i,
        data line numbers)``."""
        word = self.keyword(i)
        if word is not None:
            if word not in allowed:
                ok = " or ".join(repr(w) for w in allowed) if allowed else "no keyword"
                self.fail(self.lines[i + 1][0], f"{word!r} is not allowed here ({what}: expected "
                                                f"{rows} x {cols} numbers{' or ' + ok if allowed else ''})")
            return word, i + 2, [self.lines[i + 1][0]]
        data = self.data_rows(i, rows, line, what, numbers=allowed)
        split = [_tokens(t) for _, t in data]
        for (number, _), toks in zip(data, split):
            if len(toks) != cols:
                self.fail(number, f"expected {cols} numbers ({what}), found {len(toks)}")
        flat = [t for toks in split for t in toks]
        joined = " ".join(flat)
        values = None
        if _NUMERIC_TEXT.fullmatch(joined) and not any(isinstance(t, _Quoted) for t in flat):
            try:
                values = np.array(flat, dtype=float)
            except ValueError:
                values = None
        if values is None:
            for (number, _), toks in zip(data, split):
                for t in toks:
                    if isinstance(t, _Quoted) or not _NUMBER.fullmatch(t):
                        self.fail(number, f"expected a number ({what}), found {t!r}")
            self.fail(line, f"malformed numbers ({what})")  # unreachable: every token was checked
        values = values.reshape(rows, cols)
        if not np.all(np.isfinite(values)):
            r = int(np.argwhere(~np.isfinite(values))[0][0])
            self.fail(data[r][0], f"non-finite number ({what})")
        if probabilities:
            bad = (values < -SUM_TOLERANCE) | (values > 1 + SUM_TOLERANCE)
            if bad.any():
                r, c = (int(x) for x in np.argwhere(bad)[0])
                self.fail(data[r][0], f"probability {float(values[r, c])!r} is outside [0, 1] by more than the "
                                      f"tolerance {SUM_TOLERANCE:g} ({what})")
            values[values < 0] = 0.0  # round-off of 0 (see the module notes); -0.0 stays
        return values, i + 1 + rows, [n for n, _ in data]

    # -- index resolution -------------------------------------------------------------
    def lookup(self, token, labels_index, size, line, what):
        """Index of one state/action/observation token, or :data:`_ALL`."""
        if token == "*":
            return _ALL
        if _is_int(token):
            value = int(token) if len(token) < 19 else size
            if value >= size:
                self.fail(line, f"{what}: index {token} out of range (expected 0..{size - 1}, a name or *)")
            return value
        found = labels_index.get(token)
        if found is None:
            known = list(labels_index)[:8]
            more = ", ..." if len(labels_index) > 8 else ""
            self.fail(line, f"{what}: unknown name {str(token)!r} (expected one of {', '.join(known)}{more}, "
                            f"an index 0..{size - 1} or *)")
        return found

    def state(self, field, line):
        if isinstance(field, str):
            hit = self.state_cache.get(field)
            if hit is not None:
                return hit
        toks = _tokens(field)
        if len(toks) != 1:
            self.fail(line, f"expected one state (a name, an index or *), found {_field_text(field)!r}")
        value = self.lookup(toks[0], self.state_index, self.S, line, "state")
        if isinstance(field, str):
            self.state_cache[field] = value
        return value

    def joint(self, field, line, kind):
        """A joint action (``kind="action"``) or joint observation as an int,
        :data:`_ALL` or an index array."""
        cache = self.ja_cache if kind == "action" else self.jo_cache
        if isinstance(field, str):
            hit = cache.get(field)
            if hit is not None:
                return hit
        toks = _tokens(field)
        labels = self.action_index if kind == "action" else self.observation_index
        sizes = self.action_sizes if kind == "action" else self.observation_sizes
        grid = self.ja_grid if kind == "action" else self.jo_grid
        N = self.n_agents
        if len(toks) == 1 and N > 1:
            t = toks[0]
            if t == "*":
                value = _ALL
            elif _is_int(t):
                value = self.lookup(t, {}, grid.size, line, f"joint {kind}")
            else:
                self.fail(line, f"joint {kind} {str(t)!r}: give one {kind} per agent ({N} tokens), "
                                f"a joint index 0..{grid.size - 1} or *")
        elif len(toks) == N:
            where = f" in {_field_text(field)!r}" if N > 1 else ""
            parts = tuple(self.lookup(t, labels[k], sizes[k], line, f"{kind} of agent {k + 1}{where}")
                          for k, t in enumerate(toks))
            if all(p is _ALL for p in parts):
                value = _ALL
            else:
                picked = grid[parts]
                value = int(picked) if np.ndim(picked) == 0 else picked.ravel()
        else:
            self.fail(line, f"expected a joint {kind}: {N} tokens (one per agent), a joint index or *; "
                            f"found {len(toks)} tokens {_field_text(field)!r}")
        if isinstance(field, str):
            cache[field] = value
        return value

    # -- preamble -------------------------------------------------------------------------
    def section(self, name, line):
        if name in self.sections:
            self.fail(line, f"'{name}' given twice (first on line {self.sections[name]})")
        if self.tables_ready:
            self.fail(line, f"'{name}' must come before the first T/O/R line")
        self.sections[name] = line

    def need(self, name, line, before):
        if name not in self.sections:
            self.fail(line, f"expected '{name}:' before '{before}'")

    def parse_agents(self, i, line, fields):
        self.section("agents", line)
        toks = _tokens(fields[0]) if len(fields) == 1 else None
        if not toks:
            self.fail(line, "expected 'agents: N' or 'agents: name1 name2 ...'")
        def reserve(n):
            # Every agent needs a line under 'actions:' and one under 'observations:'.
            if n > len(self.lines):
                self.fail(line, f"agents: {toks[0]} declares {n} agents, but the file has only {len(self.lines)} "
                                f"lines (each agent needs a line under 'actions:' and one under 'observations:')")
            self.reserve(line, f"agents: {n}", 2 * LABEL_BYTES * n)

        names = self.names(toks, line, "agents", reserve)
        self.n_agents = len(names)
        self.agent_names = None if len(toks) == 1 and _is_int(toks[0]) else list(names)
        return i + 1

    def parse_discount(self, i, line, fields):
        self.section("discount", line)
        if len(fields) != 1:
            self.fail(line, "expected 'discount: <number>'")
        self.discount = self.number(fields[0], line, "a discount")
        self.discount_line = line
        return i + 1

    def parse_values(self, i, line, fields):
        self.section("values", line)
        toks = _tokens(fields[0]) if len(fields) == 1 else []
        if len(toks) != 1 or toks[0] not in ("reward", "cost"):
            self.fail(line, f"expected 'values: reward' or 'values: cost', found {':'.join(map(_field_text, fields))!r}")
        self.cost = toks[0] == "cost"
        return i + 1

    def parse_states(self, i, line, fields):
        self.section("states", line)
        toks = _tokens(fields[0]) if len(fields) == 1 else None
        if not toks:
            self.fail(line, "expected 'states: N' or 'states: name1 name2 ...'")
        _, JA, JO = self.known_sizes()
        self.state_labels = self.names(toks, line, "states", lambda S: self.reserve_declaration(
            line, f"states: {S}", S, JA, JO, S))
        return i + 1

    def parse_start(self, i, line, fields, mode):
        self.section("start", line)
        self.need("states", line, "start")
        S = len(self.state_labels)
        index = {label: k for k, label in enumerate(self.state_labels)}
        toks = _tokens(fields[0]) if len(fields) == 1 else None
        if toks is None:
            self.fail(line, "expected one ':' after 'start'")
        if mode != "vector":
            if not toks:
                self.fail(line, f"expected a list of states after 'start {mode}:'")
            chosen = set()
            for t in toks:
                k = self.lookup(t, index, S, line, "state")
                if k is _ALL:
                    self.fail(line, f"'*' is not allowed in 'start {mode}:'")
                chosen.add(k)
            mask = np.zeros(S, dtype=bool)
            mask[sorted(chosen)] = True
            if mode == "exclude":
                mask = ~mask
            if not mask.any():
                self.fail(line, "'start exclude:' excludes every state")
            self.b0 = mask / mask.sum()
            self.b0_line = line
            return i + 1
        if not toks:
            values, nxt, numbers = self.matrix(i, line, 1, S, "start distribution", True, ("uniform",))
            self.b0 = np.full(S, 1.0 / S) if isinstance(values, str) else values[0]
            self.b0_line = numbers[0]
            return nxt
        self.b0_line = line
        if len(toks) == 1 and toks[0] == "uniform":
            self.b0 = np.full(S, 1.0 / S)
        elif len(toks) == 1 and (_is_int(toks[0]) or not _NUMBER.fullmatch(toks[0])):
            k = self.lookup(toks[0], index, S, line, "start state")
            if k is _ALL:
                self.fail(line, "'start: *' is not a distribution (use 'uniform')")
            self.b0 = np.zeros(S)
            self.b0[k] = 1.0
        else:
            if len(toks) != S:
                self.fail(line, f"expected {S} start probabilities, found {len(toks)}")
            self.b0 = np.array([self.probability(t, line) for t in toks])
        return i + 1

    def parse_per_agent(self, i, line, fields, what):
        self.section(what, line)
        self.need("agents", line, what)
        N = self.n_agents
        same_line = _tokens(fields[0]) if len(fields) == 1 else None
        if same_line is None:
            self.fail(line, f"expected '{what}:' followed by one line per agent")
        if same_line:
            if N != 1:
                self.fail(line, f"expected '{what}:' alone on its line, then {N} lines (one per agent)")
            rows = [(line, same_line)]
            nxt = i + 1
        else:
            rows = [(n, _tokens(t)) for n, t in self.data_rows(i, N, line, f"{what} (one line per agent)")]
            nxt = i + 1 + N
        S, JA, JO = self.known_sizes()
        labels, product = [], 1
        for k, (n, toks) in enumerate(rows):
            def reserve(count, k=k, n=n):
                joint = product * count
                sizes = (S, joint, JO) if what == "actions" else (S, JA, joint)
                self.reserve_declaration(n, f"{what} of agent {k + 1}: {count}", *sizes, count)
            labels.append(self.names(toks, n, what, reserve))
            product *= len(labels[-1])
        if what == "actions":
            self.action_labels = labels
        else:
            self.observation_labels = labels
        return nxt

    # -- tables ---------------------------------------------------------------------------------
    def setup_tables(self, line):
        for name in PREAMBLE:
            if name not in self.sections:
                label = "start" if name == "start" else f"{name}:"
                self.fail(line, f"missing section: expected '{label}' before the first T/O/R line")
        self.S = S = len(self.state_labels)
        self.state_index = {label: k for k, label in enumerate(self.state_labels)}
        self.action_sizes = [len(a) for a in self.action_labels]
        self.observation_sizes = [len(o) for o in self.observation_labels]
        self.action_index = [{label: k for k, label in enumerate(a)} for a in self.action_labels]
        self.observation_index = [{label: k for k, label in enumerate(o)} for o in self.observation_labels]
        JA = math.prod(self.action_sizes)
        JO = math.prod(self.observation_sizes)
        # The tables below, the model's copies of T and O and the reward (3 T, 2 O and
        # a few |JA| |S| arrays at the peak).
        self.reserve(line, f"the tables of {S} states, {JA} joint actions and {JO} joint observations",
                     8 * (3 * JA * S * S + 2 * JA * S * JO + 4 * JA * S + JA + JO))
        self.JA, self.JO = JA, JO
        # Joint indices enumerate agent 0 most significant, which is numpy's
        # C order: grid[a1, .., aN] is the joint index.
        self.ja_grid = np.arange(JA).reshape(self.action_sizes)
        self.jo_grid = np.arange(JO).reshape(self.observation_sizes)
        self.ja_cache, self.jo_cache, self.state_cache = {}, {}, {}
        self.T = np.zeros((JA, S, S))
        self.O = np.zeros((JA, S, JO))
        # The line that last wrote each distribution, for end-of-file messages.
        self.T_line = np.zeros((JA, S), dtype=np.int64)
        self.O_line = np.zeros((JA, S), dtype=np.int64)
        # The reward is conceptually R(ja, s, s', jo); it is stored at the
        # coarsest level the file needs so far (R(ja, s), then R(ja, s, s'),
        # then the full table), promoted when a line first depends on s' or
        # jo.  Later lines overwrite earlier ones entry by entry, exactly as
        # on the full table, without allocating |JA| |S|^2 |JO| floats for
        # files (like Mars) whose rewards depend on (s, ja) only.
        self.R = np.zeros((JA, S))
        self.reward_level = 2
        self.tables_ready = True

    def set_reward(self, index, value):
        """Write ``value`` at ``index = (ja, s, s', jo)`` of the conceptual full
        reward table (``_ALL`` in the wildcard positions); an array ``value``
        covers the non-wildcard array positions among s' and jo."""
        ja, s, s2, jo = index
        level = 4 if jo is not _ALL else 3 if s2 is not _ALL else 2
        if level > self.reward_level:
            # This line makes the reward depend on s' (or on jo): R(ja, s, s'[, jo]), and the
            # expectation at the end as large again.
            entries = self.JA * self.S * self.S * (self.JO if level == 4 else 1)
            self.reserve(self.current_line, f"rewards depending on the {'joint observation' if level == 4 else 'end state'} "
                                            f"(a table of {self.JA} joint actions x {self.S} x {self.S} states"
                                            + (f" x {self.JO} joint observations" if level == 4 else "") + ")",
                         16 * entries,
                         "give rewards as 'R: ja : s : * : * : r' where they do not depend on the end state or "
                         "observation, or check the declared sizes")
            if self.reward_level == 2:
                self.R = np.repeat(self.R[:, :, None], self.S, axis=2)
            if level == 4:
                self.R = np.repeat(self.R[:, :, :, None], self.JO, axis=3)
            self.reward_level = level
        if isinstance(value, np.ndarray) and self.reward_level > level:
            # A value over s' written into a table that also has a jo axis.
            value = value.reshape(value.shape + (1,) * (self.reward_level - level))
        _put(self.R, index[: self.reward_level], value)

    def header(self, fields, line, kind, full):
        """Split a T/O/R header into (index fields, value field or None)."""
        if len(fields) == 1 and kind != "R":
            # 'T: ja' without the trailing colon, as example.dpomdp's comments write it.
            return fields, None
        if _is_empty(fields[-1]):
            return fields[:-1], None
        if len(fields) != full + 1 and not (kind == "R" and len(fields) == 3):
            self.fail(line, f"malformed {kind}: line: {_HEADER_FORMS[kind]}")
        return fields[:-1], fields[-1]

    def parse_T(self, i, line, fields):
        index, value = self.header(fields, line, "T", 3)
        S = self.S
        if value is not None:
            ja = self.joint(index[0], line, "action")
            s = self.state(index[1], line)
            s2 = self.state(index[2], line)
            p = self.probability(value, line)
            if type(ja) is int and type(s) is int and type(s2) is int:
                self.T[ja, s, s2] = p
                self.T_line[ja, s] = line
            else:
                _put(self.T, (ja, s, s2), p)
                _put(self.T_line, (ja, s), line)
            return i + 1
        if len(index) == 2:
            ja = self.joint(index[0], line, "action")
            s = self.state(index[1], line)
            data, nxt, _ = self.matrix(i, line, 1, S, "a row of T over end states", True, ("uniform",))
            _put(self.T, (ja, s, _ALL), 1.0 / S if isinstance(data, str) else data[0])
            _put(self.T_line, (ja, s), line)
            return nxt
        if len(index) == 1:
            ja = self.joint(index[0], line, "action")
            data, nxt, _ = self.matrix(i, line, S, S, "a |S| x |S| transition matrix", True, ("uniform", "identity"))
            if isinstance(data, str):
                data = np.full((S, S), 1.0 / S) if data == "uniform" else np.eye(S)
            _put(self.T, (ja, _ALL, _ALL), data)
            _put(self.T_line, (ja, _ALL), line)
            return nxt
        self.fail(line, f"malformed T: line: {_HEADER_FORMS['T']}")

    def parse_O(self, i, line, fields):
        index, value = self.header(fields, line, "O", 3)
        JO = self.JO
        if value is not None:
            ja = self.joint(index[0], line, "action")
            s2 = self.state(index[1], line)
            jo = self.joint(index[2], line, "observation")
            p = self.probability(value, line)
            if type(ja) is int and type(s2) is int and type(jo) is int:
                self.O[ja, s2, jo] = p
                self.O_line[ja, s2] = line
            else:
                _put(self.O, (ja, s2, jo), p)
                _put(self.O_line, (ja, s2), line)
            return i + 1
        if len(index) == 2:
            ja = self.joint(index[0], line, "action")
            s2 = self.state(index[1], line)
            data, nxt, _ = self.matrix(i, line, 1, JO, "a row of O over joint observations", True, ("uniform",))
            _put(self.O, (ja, s2, _ALL), 1.0 / JO if isinstance(data, str) else data[0])
            _put(self.O_line, (ja, s2), line)
            return nxt
        if len(index) == 1:
            ja = self.joint(index[0], line, "action")
            data, nxt, _ = self.matrix(i, line, self.S, JO, "a |S| x |JO| observation matrix", True, ("uniform",))
            _put(self.O, (ja, _ALL, _ALL), 1.0 / JO if isinstance(data, str) else data)
            _put(self.O_line, (ja, _ALL), line)
            return nxt
        self.fail(line, f"malformed O: line: {_HEADER_FORMS['O']}")

    def parse_R(self, i, line, fields):
        self.current_line = line
        index, value = self.header(fields, line, "R", 4)
        if value is not None:
            r = self.number(value, line, "a reward")
            ja = self.joint(index[0], line, "action")
            s = self.state(index[1], line)
            if len(index) == 2:  # SDM'Studio's short form: every s' and jo
                self.set_reward((ja, s, _ALL, _ALL), r)
            else:
                self.set_reward((ja, s, self.state(index[2], line), self.joint(index[3], line, "observation")), r)
            return i + 1
        if len(index) == 3:
            ja = self.joint(index[0], line, "action")
            s = self.state(index[1], line)
            s2 = self.state(index[2], line)
            data, nxt, _ = self.matrix(i, line, 1, self.JO, "a row of rewards over joint observations", False)
            row = data[0]
            if np.all(row == row[0]):  # no dependence on jo: keep the table coarse
                self.set_reward((ja, s, s2, _ALL), row[0])
            else:
                self.set_reward((ja, s, s2, np.arange(self.JO)), row)
            return nxt
        if len(index) == 2:
            ja = self.joint(index[0], line, "action")
            s = self.state(index[1], line)
            data, nxt, _ = self.matrix(i, line, self.S, self.JO, "an |S| x |JO| reward matrix (rows s')", False)
            if np.all(data == data[0, 0]):
                self.set_reward((ja, s, _ALL, _ALL), data[0, 0])
            elif np.all(data == data[:, :1]):
                self.set_reward((ja, s, np.arange(self.S), _ALL), data[:, 0])
            else:
                self.set_reward((ja, s, np.arange(self.S), np.arange(self.JO)), data)
            return nxt
        self.fail(line, f"malformed R: line: {_HEADER_FORMS['R']}")

    # -- driver -----------------------------------------------------------------------------------
    def run(self):
        lines = self.lines
        handlers = {"T": self.parse_T, "O": self.parse_O, "R": self.parse_R}
        preamble = {
            "agents": self.parse_agents,
            "discount": self.parse_discount,
            "values": self.parse_values,
            "states": self.parse_states,
            "start": lambda i, n, f: self.parse_start(i, n, f, "vector"),
            "start include": lambda i, n, f: self.parse_start(i, n, f, "include"),
            "start exclude": lambda i, n, f: self.parse_start(i, n, f, "exclude"),
            "actions": lambda i, n, f: self.parse_per_agent(i, n, f, "actions"),
            "observations": lambda i, n, f: self.parse_per_agent(i, n, f, "observations"),
        }
        i = 0
        while i < len(lines):
            line, text, fields = lines[i]
            if text is not None:
                fields = text.split(":")
                if len(fields) == 1:
                    self.unexpected(line, text)
                key = fields[0].strip()
                if " " in key or "\t" in key:
                    key = " ".join(key.split())
            else:
                if len(fields) == 1:
                    self.unexpected(line, " ".join(fields[0]))
                key = " ".join(fields[0])
            rest = fields[1:]
            handler = handlers.get(key)
            if handler is not None:
                if not self.tables_ready:
                    self.setup_tables(line)
                if key in self.seen:
                    self.seen[key] = True
                i = handler(i, line, rest)
                continue
            handler = preamble.get(key)
            if handler is None:
                self.fail(line, f"unknown entry {key!r}: expected one of {', '.join(PREAMBLE)}, "
                                f"'start include', 'start exclude', T, O or R followed by ':'")
            i = handler(i, line, rest)
        return self.finish()

    def unexpected(self, line, text):
        self.fail(line, f"unexpected line {text[:40]!r}: expected an entry such as 'T: ...' "
                        f"(numbers belong on the lines right after their T/O/R/start line)")

    # -- checks and model -----------------------------------------------------------------------------
    def describe_row(self, ja, s, state_role):
        actions = " ".join(labels[k] for labels, k in zip(self.action_labels, np.unravel_index(ja, self.action_sizes)))
        return f"joint action {actions!r}, {state_role} {self.state_labels[s]!r}"

    def check_rows(self, table, lines_of_rows, what, state_role):
        unset = lines_of_rows == 0
        if unset.any():
            ja, s = (int(x) for x in np.argwhere(unset)[0])
            self.fail(self.last_line, f"end of file: no {what[0]} line gives {what[1]} for "
                                      f"{self.describe_row(ja, s, state_role)}")
        sums = table.sum(axis=2)
        off = np.abs(sums - 1.0) > SUM_TOLERANCE
        if off.any():
            bad = np.argwhere(off)
            first = bad[np.argmin(lines_of_rows[off])]  # the earliest offending line
            ja, s = int(first[0]), int(first[1])
            self.fail(int(lines_of_rows[ja, s]),
                      f"{what[1]} for {self.describe_row(ja, s, state_role)} sums to {sums[ja, s]:.12g}, "
                      f"not 1 (tolerance {SUM_TOLERANCE:g}; this line set it last)")

    def finish(self):
        for name in PREAMBLE:
            if name not in self.sections:
                label = "start" if name == "start" else f"{name}:"
                self.fail(self.last_line, f"end of file: missing section, expected '{label}'")
        if not self.tables_ready:
            self.fail(self.last_line, "end of file: missing section, expected 'T:' lines")
        for kind in ("T", "O"):
            if not self.seen[kind]:
                self.fail(self.last_line, f"end of file: missing section, expected '{kind}:' lines")
        if abs(self.b0.sum() - 1.0) > SUM_TOLERANCE:
            self.fail(self.b0_line, f"start distribution sums to {self.b0.sum():.12g}, not 1 "
                                    f"(tolerance {SUM_TOLERANCE:g})")
        self.check_rows(self.T, self.T_line, ("T:", "P(s'|s, ja)"), "start state")
        self.check_rows(self.O, self.O_line, ("O:", "P(jo|ja, s')"), "end state")
        if self.reward_level == 2:
            R = self.R
        elif self.reward_level == 3:
            R = np.einsum("jst,jst->js", self.T, self.R)
        else:
            R = np.einsum("jst,jto,jsto->js", self.T, self.O, self.R, optimize=True)
        if self.cost:
            R = -R
        return R.T  # (S, JA)


_HEADER_FORMS = {
    "T": "expected 'T: ja : s : s' : p', 'T: ja : s :' + a row, or 'T: ja :' + a matrix/uniform/identity",
    "O": "expected 'O: ja : s' : jo : p', 'O: ja : s' :' + a row, or 'O: ja :' + a matrix/uniform",
    "R": "expected 'R: ja : s : s' : jo : r', 'R: ja : s : s' :' + a row, 'R: ja : s :' + a matrix, "
         "or 'R: ja : s : r'",
}


def _model_name(path: Path) -> str:
    name = path.name
    for suffix in (".gz", ".dpomdp"):
        if name.lower().endswith(suffix):
            name = name[: -len(suffix)]
    return name or path.name


def load_dpomdp(path, discount=None, split_observations=False, memory_limit=None) -> DecPOMDP:
    """Read a ``.dpomdp`` or ``.dpomdp.gz`` file into a flat :class:`DecPOMDP`.

    Parameters
    ----------
    path : str or Path
    discount : float, optional
        Overrides the file's ``discount:`` (benchmark files often say 1).
    split_observations : bool
        When the joint observation table factorises exactly (up to 1e-12) as
        ``prod_i P(o_i | ja, s')``, build one observation factor per agent
        instead of one joint factor.
    memory_limit : int or str, optional
        Overrides ``DECPOMDP_MEMORY_LIMIT`` and the default 8 GiB (see
        :func:`decpomdp.files.check_memory`): files whose tables would need
        more are refused before they are built.

    Returns
    -------
    DecPOMDP
        One state variable ``s`` labelled with the file's state names, per
        agent ``a<name>`` and ``o<name>`` (names from ``agents:``, else
        ``1..N``), factors ``b0``, ``T(s, a.., s')``, ``O(a.., s', o..')`` and
        ``R(s, a..)``; the model is named after the file.

    Raises
    ------
    DpomdpParseError
        For any malformed, out-of-range or inconsistent content; the message
        names the file and line.
    ResourceError
        When the declared sizes need more memory than the limit (file, line,
        sizes and limit in the message).

    Examples
    --------
    >>> import tempfile, os
    >>> text = '''agents: 1
    ... discount: 0.9
    ... values: reward
    ... states: 2
    ... start: uniform
    ... actions:
    ... stay
    ... observations:
    ... 1
    ... T: * :
    ... identity
    ... O: * : * : * : 1
    ... R: stay : 1 : * : * : 5
    ... '''
    >>> path = os.path.join(tempfile.mkdtemp(), "two.dpomdp")
    >>> _ = open(path, "w").write(text)
    >>> m = load_dpomdp(path)
    >>> m.name, m.n_states, m.rewards[0].data.tolist()
    ('two', 2, [[0.0], [5.0]])
    """
    path = Path(path)
    parser = _Parser(path, _read_text(path, memory_limit), memory_limit)
    R = parser.run()
    gamma = parser.discount if discount is None else float(discount)
    if discount is None and not 0.0 < gamma <= 1.0:
        parser.fail(parser.discount_line, f"discount {gamma!r} is outside (0, 1]")
    S = parser.S
    asizes, osizes = parser.action_sizes, parser.observation_sizes
    try:
        agents = make_agents(parser.action_labels, parser.observation_labels, names=parser.agent_names)
        s = Variable("s", parser.state_labels)
        acts = [a.action.name for a in agents]
        obs = [a.observation.next for a in agents]
        domains = {s.name: s}
        for a in agents:
            domains[a.action.name] = a.action
            domains[a.observation.name] = a.observation
        O = parser.O.reshape(*asizes, S, *osizes)
        observations = None
        if split_observations and len(agents) > 1:
            check_memory(16 * parser.O.size, f"{path}: splitting the observation table ({parser.O.size} entries)",
                         "load without split_observations", limit=memory_limit)
            observations = _split(O, agents, acts, domains)
        if observations is None:
            observations = [Factor(O, [*acts, s.next, *obs], children=obs, name="O", domains=domains,
                                   tol=SUM_TOLERANCE)]
        return DecPOMDP(
            agents,
            [s],
            initial=[Factor(parser.b0, [s.name], children=[s.name], name="b0", domains=domains, tol=SUM_TOLERANCE)],
            transitions=[Factor(parser.T.transpose(1, 0, 2).reshape(S, *asizes, S), [s.name, *acts, s.next],
                                children=[s.next], name="T", domains=domains, tol=SUM_TOLERANCE)],
            observations=observations,
            rewards=[Factor(R.reshape(S, *asizes), [s.name, *acts], name="R", domains=domains)],
            discount=gamma,
            name=parser.name or _model_name(path),
        )
    except ValueError as exc:
        raise DpomdpParseError(path, None, f"invalid model: {exc}") from exc


def _split(O, agents, acts, domains):
    """Per-agent factors ``P(o_i' | a.., s')`` if the joint table ``O`` (axes
    a.., s', o..) is their product; ``None`` otherwise."""
    N = len(agents)
    lead = O.shape[: N + 1]  # the action axes and s'
    osizes = O.shape[N + 1:]
    marginals = [O.sum(axis=tuple(N + 1 + j for j in range(N) if j != k)) for k in range(N)]
    product = np.ones(O.shape)
    for k, m in enumerate(marginals):
        product = product * m.reshape(lead + tuple(osizes[j] if j == k else 1 for j in range(N)))
    if not np.allclose(product, O, rtol=0.0, atol=1e-12):
        return None
    return [
        Factor(m, [*acts, "s'", a.observation.next], children=[a.observation.next], name=f"O{a.name}",
               domains=domains, tol=SUM_TOLERANCE)
        for m, a in zip(marginals, agents)
    ]
