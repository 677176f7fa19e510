"""Parsing SDM'Studio's ``.ndpomdp`` sensor-network files (ND-POMDPs).

The *expanded* format (``example*.ndpomdp``) lists complete tables: one flat
state ``s`` (the joint position of the targets, uncontrolled), per-agent
observation functions ``Z_i(o_i | s', a_i)`` and per-agent reward tables keyed
by state and joint-action pattern.  ``shared/problems/ndpomdp/FORMAT.md``
specifies it; this module follows that document section by section.
:func:`read_ndpomdp` turns the text into an :class:`NdpomdpFile` (flat
tables, the reward combined by FORMAT.md's ``edges`` rule);
:mod:`decpomdp.models.formats.ndpomdp_builder` makes the model of it.

Data defects (FORMAT.md section 8) are reported as :class:`NdpomdpWarning`;
syntax errors raise :class:`NdpomdpParseError` naming file, line and problem.
A line repeating a ``Transitions`` or ``Observations`` entry with another
value is an error naming both lines (the same value twice is accepted);
``Network`` and ``StartingBelief`` must have ``NumOfAgents`` and
``NumOfStates`` rows, and a header met among them is reported as such.
The sizes are checked against the memory limit of
:func:`decpomdp.files.check_memory` as each header is read, before any
table is allocated (:class:`~decpomdp.files.ResourceError`, naming the
file, the line and the sizes).

One deviation from SDM'Studio's reader: it tests section keywords *before*
comments, so the comment ``/* Reward function */`` (7H, 11, 15-mod, 15-3D)
contains the keyword ``Reward`` and would start the reward section one line
early (FORMAT.md section 2 says these comments contain no keyword).  This
reader treats every line containing ``/*`` outside a list section as a
comment first, which is what the files mean.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...files import check_memory, read_input

#: Section keywords, in the order SDM'Studio tests them (substring test).
KEYWORDS = (
    "TimeHorizon",
    "NumOfAgents",
    "NumOfActions",
    "NumOfNodes",
    "NumOfStates",
    "NumOfObservations",
    "Network",
    "StartingBelief",
    "Reward",
    "Transitions",
    "Observations",
)
HEADERS = KEYWORDS[:6]
LIST_SECTIONS = ("Reward", "Transitions", "Observations")

#: Distributions off by at most this are accepted as they are.
SUM_TOL = 1e-9
#: Distributions off by more than SUM_TOL but at most this are renormalised
#: with a warning (rounded printing); beyond it the file is rejected.
RENORMALISE_TOL = 1e-3


class NdpomdpParseError(ValueError):
    """A ``.ndpomdp`` file is malformed; the message names file, line and problem."""


class NdpomdpWarning(UserWarning):
    """A defect in the data of a ``.ndpomdp`` file that the reader works around."""


@dataclass
class RewardEntry:
    """One line ``i:σ:π v`` of the ``Reward`` section.

    ``state`` is ``None`` for ``x`` (any state); ``pattern`` holds one action
    index or ``None`` per agent; ``dead`` says why SDM'Studio can never look
    the entry up (empty when it can).
    """

    line: int
    owner: int
    state: int | None
    pattern: tuple
    value: float
    dead: str = ""

    @property
    def fixed(self) -> tuple:
        """Agents whose action the pattern fixes."""
        return tuple(k for k, a in enumerate(self.pattern) if a is not None)


@dataclass
class NdpomdpFile:
    """The parsed content of an expanded ``.ndpomdp`` file (flat tables).

    Attributes
    ----------
    transitions : ndarray (S, S)
        ``P(s' | s)`` (rows renormalised where the file's are off, with a warning).
    observations : list of ndarray (S, A_i, O)
        ``Z_i[s', a_i, o_i]`` per agent.
    links : list of (int, int)
        Unordered linked pairs ``i < j`` of the ``Network`` matrix.
    unary : list of ndarray (S, A_i)
        ``u_i(s, a_i)`` of the ``edges`` rule.
    pairs : dict (i, j) -> ndarray (S, A_i, A_j)
        ``r_ij(s, a_i, a_j)`` per link (zeros where nothing is listed).
    """

    path: Path
    horizon: int
    n_agents: int
    n_states: int
    n_actions: tuple
    nodes: tuple
    n_observations: int
    network: np.ndarray
    b0: np.ndarray
    transitions: np.ndarray
    observations: list
    entries: list = field(default_factory=list)
    links: list = field(default_factory=list)
    unary: list = field(default_factory=list)
    pairs: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------
# lexical level


#: Bytes of memory per byte of file text while it is read and split into lines.
TEXT_BYTES = 6

_TOO_LARGE = ("check the declared sizes; a model this large does not fit as tables (raise the limit only if the "
              "machine has the memory)")


class _Lines:
    """The file's lines with 1-based numbers and error helpers."""

    def __init__(self, path: Path, memory_limit=None):
        self.path = Path(path)
        self.memory_limit = memory_limit
        raw = read_input(self.path, "model file", TEXT_BYTES, _TOO_LARGE, memory_limit)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            text = raw.decode("latin-1")
        # splitlines() accepts the files' CR LF as well as LF.
        self.lines = text.splitlines()

    def error(self, lineno: int | None, message: str) -> NdpomdpParseError:
        where = f"{self.path}, line {lineno}" if lineno else str(self.path)
        return NdpomdpParseError(f"{where}: {message}")

    def warn(self, message: str) -> None:
        warn_defect(self.path, message)

    def reserve(self, lineno: int | None, what: str, nbytes) -> None:
        """Refuse (:class:`~decpomdp.files.ResourceError`) what would need more than the memory limit."""
        where = f"{self.path}, line {lineno}" if lineno else str(self.path)
        check_memory(nbytes, f"{where}: {what}", _TOO_LARGE, limit=self.memory_limit)


def _reserve_headers(lines: _Lines, header: dict, lineno: int) -> None:
    """With the headers read so far (1 for those not yet given), the flat tables
    (transitions, per-agent observations, the network) must fit the memory limit."""
    def value(key):
        try:
            return max(int(header[key][1]), 1) if key in header else 1
        except ValueError:
            return 1  # reported when the header is parsed

    S, n, O = value("NumOfStates"), value("NumOfAgents"), value("NumOfObservations")
    actions = header.get("NumOfActions", (0, ""))[1].split(":")[: n if "NumOfAgents" in header else None]
    counts = []
    for count in actions:
        try:
            counts.append(max(int(count), 1))
        except ValueError:
            counts.append(1)
    all_actions = sum(counts) + max(n - len(counts), 0)  # agents not listed yet: one action each
    shown = ":".join(actions[:8]) + (":..." if len(actions) > 8 else "")
    # T and its checked copy, the chains' split, the network, Z and its copies, b0.
    nbytes = 8 * (4 * S * S + n * n + 3 * S * all_actions * O + S)
    lines.reserve(lineno, f"the tables of {S} states, {n} agents, {O} observations and NumOfActions={shown or 1}",
                  nbytes)


def warn_defect(path: Path, message: str) -> None:
    """Report a data defect of the file at ``path`` as an :class:`NdpomdpWarning`."""
    # stacklevel 5 points at the caller of load_ndpomdp / read_ndpomdp.
    warnings.warn(f"{Path(path).name}: {message}", NdpomdpWarning, stacklevel=5)


def _int(lines: _Lines, lineno: int, text: str, what: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise lines.error(lineno, f"{what} {text!r} is not an integer") from None


def _float(lines: _Lines, lineno: int, text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise lines.error(lineno, f"{what} {text!r} is not a number") from None
    if not np.isfinite(value):
        raise lines.error(lineno, f"{what} {text!r} is not finite")
    return value


def _looks_compact(lines: list) -> bool:
    """The compact generator format (5P, 11H, 15-3d, 20D; FORMAT.md section 9)."""
    head = [ln.strip() for ln in lines[:12]]
    return any(ln.startswith("numOfAgents") for ln in head) or any(
        ln in ("InteractionGraph", "TargetTransitions", "InternalStates") for ln in (x.strip() for x in lines)
    )


def _ranges(numbers) -> str:
    """``[1, 2, 3, 7]`` -> ``"1-3, 7"`` for compact messages."""
    numbers = sorted(set(numbers))
    out, start, prev = [], None, None
    for n in numbers:
        if start is None:
            start = prev = n
        elif n == prev + 1:
            prev = n
        else:
            out.append(f"{start}-{prev}" if prev > start else f"{start}")
            start = prev = n
    if start is not None:
        out.append(f"{start}-{prev}" if prev > start else f"{start}")
    return ", ".join(out)


# ---------------------------------------------------------------------------------
# parsing


def read_ndpomdp(path, memory_limit=None) -> NdpomdpFile:
    """Parse an expanded ``.ndpomdp`` file into flat tables, reporting defects.

    Parameters
    ----------
    path : str or Path
    memory_limit : int or str, optional
        See :func:`decpomdp.files.check_memory` (default ``DECPOMDP_MEMORY_LIMIT`` or 8 GiB).

    Returns
    -------
    NdpomdpFile

    Raises
    ------
    NdpomdpParseError
        On malformed input, naming file and line; also for the compact
        generator format, which is not read.
    ResourceError
        When the declared sizes need more memory than the limit.

    Warns
    -----
    NdpomdpWarning
        For the data defects FORMAT.md lists: extra values in ``Network`` rows,
        lines for non-existent actions, rows not summing to 1, reward lines
        that can never be looked up, one-sided links, paid scans that cannot
        see the target, agents that can never detect anything.

    Examples
    --------
    >>> f = read_ndpomdp("example4_3-1.ndpomdp")  # doctest: +SKIP
    >>> f.n_agents, f.n_states, f.links  # doctest: +SKIP
    (4, 6, [(0, 1), (1, 2), (2, 3)])
    """
    lines = _Lines(path, memory_limit)
    if _looks_compact(lines.lines):
        raise lines.error(
            None,
            "this is the compact generator format (numOfAgents / InteractionGraph / TargetTransitions, "
            "FORMAT.md section 9), which describes an instance generator rather than tables; "
            "only the expanded format (example*.ndpomdp) is read",
        )
    header: dict = {}
    sections: dict = {}
    network_rows: list = []
    belief_rows: list = []
    i, n_lines = 0, len(lines.lines)
    while i < n_lines:
        lineno, line = i + 1, lines.lines[i]
        i += 1
        if "/*" in line:
            continue  # comment (checked before keywords, see the module notes)
        keyword = next((k for k in KEYWORDS if k in line), None)
        if keyword is None:
            continue  # neither header nor section: ignored, as SDM'Studio does
        if keyword in header or keyword in sections or (keyword == "Network" and network_rows) or (
            keyword == "StartingBelief" and belief_rows
        ):
            raise lines.error(lineno, f"section {keyword} appears twice")
        if keyword in HEADERS:
            if "=" not in line:
                raise lines.error(lineno, f"header {keyword} has no '=' and no value")
            header[keyword] = (lineno, line.split("=", 1)[1].strip())
            if keyword in ("NumOfAgents", "NumOfStates", "NumOfActions", "NumOfObservations"):
                _reserve_headers(lines, header, lineno)
            continue
        if keyword in ("Network", "StartingBelief"):
            count_key = "NumOfAgents" if keyword == "Network" else "NumOfStates"
            if count_key not in header:
                raise lines.error(lineno, f"section {keyword} comes before {count_key}, which gives its length")
            count = _int(lines, header[count_key][0], header[count_key][1], count_key)
            if count < 1:
                raise lines.error(header[count_key][0], f"{count_key} must be at least 1, got {count}")
            if i + count > n_lines:
                raise lines.error(lineno, f"section {keyword} needs {count} lines, the file ends after {n_lines - i}")
            rows = [(i + k + 1, lines.lines[i + k]) for k in range(count)]
            for k, (row_line, text) in enumerate(rows):
                found = next((key for key in KEYWORDS if key in text), None)
                if found is not None:
                    raise lines.error(row_line, f"section {keyword} (line {lineno}) has {k} rows, but {count_key}="
                                                f"{count} (line {header[count_key][0]}) asks for {count}: line "
                                                f"{row_line} is the header {found}")
            (network_rows if keyword == "Network" else belief_rows).extend(rows)
            i += count
            continue
        # A list section: up to (and consuming) the first line containing "/*".
        body = []
        while i < n_lines and "/*" not in lines.lines[i]:
            text = lines.lines[i].strip()
            if text in KEYWORDS or any(text.startswith(k + "=") for k in HEADERS):
                # SDM'Studio would read this header as an entry of the open section.
                raise lines.error(i + 1, f"section {keyword} (line {lineno}) is not closed by a '/*' line before {text!r}")
            body.append((i + 1, lines.lines[i]))
            i += 1
        if i >= n_lines:
            lines.warn(f"section {keyword} (line {lineno}) runs to the end of the file without a closing '/*' line")
        i += 1
        sections[keyword] = (lineno, body)

    for key in ("NumOfAgents", "NumOfActions", "NumOfStates", "NumOfObservations"):
        if key not in header:
            raise lines.error(None, f"header {key}=... is missing")
    for key in ("Transitions", "Observations", "Reward"):
        if key not in sections:
            raise lines.error(None, f"section {key} is missing")
    if not network_rows:
        raise lines.error(None, "section Network is missing")
    if not belief_rows:
        raise lines.error(None, "section StartingBelief is missing")

    n = _int(lines, *header["NumOfAgents"], "NumOfAgents")
    S = _int(lines, *header["NumOfStates"], "NumOfStates")
    horizon = _int(lines, *header["TimeHorizon"], "TimeHorizon") if "TimeHorizon" in header else 0
    O = _int(lines, *header["NumOfObservations"], "NumOfObservations")
    if O < 1:
        raise lines.error(header["NumOfObservations"][0], f"NumOfObservations must be at least 1, got {O}")

    def per_agent(key):
        lineno, value = header[key]
        fields = value.split(":")
        if len(fields) < n:
            raise lines.error(lineno, f"{key} lists {len(fields)} values for {n} agents")
        out = tuple(_int(lines, lineno, f.strip(), f"{key} value") for f in fields[:n])
        if key == "NumOfActions" and min(out) < 1:
            raise lines.error(lineno, f"every agent needs at least one action, {key} says {out}")
        return out

    A = per_agent("NumOfActions")
    nodes = per_agent("NumOfNodes") if "NumOfNodes" in header else (1,) * n  # read, never used (FORMAT.md 3)

    network = _read_network(lines, network_rows, n)
    b0 = _read_belief(lines, belief_rows, S)
    T = _read_transitions(lines, sections["Transitions"], S)
    Z = _read_observations(lines, sections["Observations"], n, S, A, O)
    links = _links(lines, network)
    lines.reserve(None, f"the reward tables of {len(links)} links", 8 * sum(S * A[i] * A[j] for i, j in links))
    data = NdpomdpFile(lines.path, horizon, n, S, A, nodes, O, network, b0, T, Z, links=links)
    _read_rewards(lines, sections["Reward"], data)
    _check_semantics(lines, data)
    return data


def _read_network(lines: _Lines, rows, n: int) -> np.ndarray:
    network = np.zeros((n, n), dtype=int)
    extra = []
    for r, (lineno, text) in enumerate(rows):
        fields = text.split()
        if len(fields) < n:
            raise lines.error(lineno, f"Network row {r} has {len(fields)} values for {n} agents")
        if len(fields) > n:
            extra.append((lineno, len(fields)))
        # SDM'Studio reads only the first n values; 1 means linked, anything else not.
        network[r] = [1 if _int(lines, lineno, f, "Network entry") == 1 else 0 for f in fields[:n]]
    if extra:
        counts = sorted({c for _, c in extra})
        lines.warn(
            f"Network rows on lines {_ranges(l for l, _ in extra)} have {'/'.join(map(str, counts))} values "
            f"for {n} agents; only the first {n} of each row are read"
        )
    return network


def _links(lines: _Lines, network: np.ndarray) -> list:
    n = network.shape[0]
    if np.any(np.diag(network)):
        lines.warn(f"Network links agents to themselves ({np.flatnonzero(np.diag(network)).tolist()}); ignored")
    asym = [(i, j) for i in range(n) for j in range(i + 1, n) if network[i, j] != network[j, i]]
    if asym:
        lines.warn(f"Network matrix is not symmetric at {asym}; a pair is linked when either entry is 1")
    return [(i, j) for i in range(n) for j in range(i + 1, n) if network[i, j] or network[j, i]]


def _normalise_rows(lines: _Lines, table: np.ndarray, what: str, describe, line_of=None) -> np.ndarray:
    """Check that the distributions on the last axis sum to 1; renormalise small
    deviations with a warning, reject large ones.  ``line_of(index)`` gives the
    first line of a distribution (``None`` when nothing was listed)."""
    line_of = line_of or (lambda idx: None)
    sums = table.sum(axis=-1)
    zero = np.argwhere(sums <= 0)
    if zero.size:
        bad = tuple(int(k) for k in zero[0])
        raise lines.error(
            line_of(bad), f"{what}: the distribution at {describe(bad)} is empty (nothing listed, or all zeros)"
        )
    off = np.abs(sums - 1.0)
    if np.any(off > RENORMALISE_TOL):
        bad = tuple(int(k) for k in np.argwhere(off > RENORMALISE_TOL)[0])
        raise lines.error(
            line_of(bad), f"{what}: the distribution at {describe(bad)} sums to {sums[bad]:.9g}, not 1"
        )
    if np.any(off > SUM_TOL):
        values = sorted({float(f"{s:.9g}") for s in sums[off > SUM_TOL].ravel()})
        shown = ", ".join(f"{v:.9g}" for v in values[:4]) + (", ..." if len(values) > 4 else "")
        lines.warn(
            f"{what}: {int(np.sum(off > SUM_TOL))} of {sums.size} distributions do not sum to 1 "
            f"(sums {shown}); each is divided by its sum"
        )
        table = table / sums[..., None]
    return table


def _read_belief(lines: _Lines, rows, S: int) -> np.ndarray:
    b0 = np.zeros(S)
    for s, (lineno, text) in enumerate(rows):
        fields = text.split()
        if not fields:
            raise lines.error(lineno, f"StartingBelief: empty line where b0({s}) is expected")
        b0[s] = _float(lines, lineno, fields[0], f"StartingBelief b0({s})")
        if b0[s] < 0:
            raise lines.error(lineno, f"StartingBelief: negative probability {b0[s]}")
    return _normalise_rows(lines, b0, "StartingBelief", lambda idx: "b0", lambda idx: rows[0][0])


def _read_transitions(lines: _Lines, section, S: int) -> np.ndarray:
    _, body = section
    T = np.zeros((S, S))
    first: dict = {}
    given: dict = {}
    for lineno, text in body:
        fields = text.split()
        if not fields:
            continue
        if len(fields) != 3:
            raise lines.error(lineno, f"Transitions: expected 's s2 p', got {len(fields)} fields: {text.strip()!r}")
        s = _int(lines, lineno, fields[0], "Transitions: state")
        s2 = _int(lines, lineno, fields[1], "Transitions: next state")
        p = _float(lines, lineno, fields[2], "Transitions: probability")
        for v, what in ((s, "state"), (s2, "next state")):
            if not 0 <= v < S:
                raise lines.error(lineno, f"Transitions: {what} {v} out of range 0..{S - 1}")
        if p < 0:
            raise lines.error(lineno, f"Transitions: negative probability {p}")
        before = given.setdefault((s, s2), (lineno, p))
        if before[1] != p:
            raise lines.error(lineno, f"Transitions: s={s}, s'={s2} is given {p:g} here and {before[1]:g} on line "
                                      f"{before[0]}")
        T[s, s2] = p
        first.setdefault((s,), lineno)
    return _normalise_rows(lines, T, "Transitions", lambda idx: f"s={idx[0]}", first.get)


def _read_observations(lines: _Lines, section, n, S, A, O) -> list:
    _, body = section
    Z = [np.zeros((S, A[i], O)) for i in range(n)]
    first: list = [dict() for _ in range(n)]
    ignored: dict = {}
    given: dict = {}
    for lineno, text in body:
        fields = text.split()
        if not fields:
            continue
        if len(fields) != 5:
            raise lines.error(lineno, f"Observations: expected 'i s2 a o p', got {len(fields)} fields: {text.strip()!r}")
        i = _int(lines, lineno, fields[0], "Observations: agent")
        s2 = _int(lines, lineno, fields[1], "Observations: next state")
        a = _int(lines, lineno, fields[2], "Observations: action")
        o = _int(lines, lineno, fields[3], "Observations: observation")
        p = _float(lines, lineno, fields[4], "Observations: probability")
        if not 0 <= i < n:
            raise lines.error(lineno, f"Observations: agent {i} out of range 0..{n - 1}")
        if not 0 <= s2 < S:
            raise lines.error(lineno, f"Observations: next state {s2} out of range 0..{S - 1}")
        if not 0 <= o < O:
            raise lines.error(lineno, f"Observations: observation {o} out of range 0..{O - 1}")
        if a < 0:
            raise lines.error(lineno, f"Observations: negative action {a}")
        if p < 0:
            raise lines.error(lineno, f"Observations: negative probability {p}")
        if a >= A[i]:
            # SDM'Studio stores these under a key it never reads (FORMAT.md 4.4).
            ignored.setdefault(i, []).append((lineno, a))
            continue
        before = given.setdefault((i, s2, a, o), (lineno, p))
        if before[1] != p:
            raise lines.error(lineno, f"Observations: agent {i}, s'={s2}, a={a}, o={o} is given {p:g} here and "
                                      f"{before[1]:g} on line {before[0]}")
        Z[i][s2, a, o] = p
        first[i].setdefault((s2, a), lineno)
    for i, found in sorted(ignored.items()):
        acts = sorted({a for _, a in found})
        lines.warn(
            f"Observations: {len(found)} lines (lines {_ranges(l for l, _ in found)}) are for actions "
            f"{acts} of agent {i}, which has only {A[i]} actions; they are ignored"
        )
    return [
        _normalise_rows(lines, z, f"Observations of agent {i}", lambda idx: f"s'={idx[0]}, a={idx[1]}", first[i].get)
        for i, z in enumerate(Z)
    ]


_CANONICAL_INT = re.compile(r"0|[1-9][0-9]*")


def _read_rewards(lines: _Lines, section, data: NdpomdpFile) -> None:
    """Parse the entries and combine them by the ``edges`` rule (FORMAT.md 5.2)."""
    _, body = section
    n, S, A = data.n_agents, data.n_states, data.n_actions
    tables: list = [dict() for _ in range(n)]  # per owner: key -> entry (later lines replace)
    for lineno, text in body:
        fields = text.split()
        if not fields:
            continue
        if len(fields) != 2:
            raise lines.error(lineno, f"Reward: expected 'i:state:pattern value', got {text.strip()!r}")
        parts = fields[0].split(":")
        if len(parts) != 3:
            raise lines.error(lineno, f"Reward: key {fields[0]!r} is not 'agent:state:pattern'")
        owner = _int(lines, lineno, parts[0], "Reward: agent")
        if not 0 <= owner < n:
            raise lines.error(lineno, f"Reward: agent {owner} out of range 0..{n - 1}")
        value = _float(lines, lineno, fields[1], "Reward: value")
        sigma, pattern_text = parts[1], parts[2]
        dead = []
        state = None
        if sigma != "x":
            if not sigma.isdigit():
                raise lines.error(lineno, f"Reward: state {sigma!r} is neither an index nor 'x'")
            state = int(sigma)
            # Keys are looked up with freshly printed integers (FORMAT.md 2).
            if not _CANONICAL_INT.fullmatch(sigma):
                dead.append(f"state written {sigma!r} (leading zero)")
            elif state >= S:
                dead.append(f"state {state} out of range 0..{S - 1}")
        pattern = tuple(int(c) if c.isdigit() else None for c in pattern_text)
        if len(pattern_text) != n:
            dead.append(f"pattern {pattern_text!r} has {len(pattern_text)} characters for {n} agents")
        elif any(not (c.isdigit() or c == "x") for c in pattern_text):
            dead.append(f"pattern {pattern_text!r} has characters other than digits and 'x'")
        else:
            bad = [k for k, a in enumerate(pattern) if a is not None and a >= A[k]]
            if bad:
                dead.append(f"pattern {pattern_text!r} names actions agents {bad} do not have")
            fixed = [k for k, a in enumerate(pattern) if a is not None]
            if owner not in fixed:
                dead.append(f"pattern {pattern_text!r} does not fix its owner, agent {owner}")
            elif len(fixed) > 2:
                dead.append(f"pattern {pattern_text!r} fixes {len(fixed)} agents (at most 2 are looked up)")
            elif len(fixed) == 2 and state is None:
                dead.append("a pair entry with state 'x' (pair entries are looked up with a state)")
        entry = RewardEntry(lineno, owner, state, pattern, value, "; ".join(dead))
        data.entries.append(entry)
        if not entry.dead:
            tables[owner][(sigma, pattern_text)] = entry
    dead = [e for e in data.entries if e.dead]
    if dead:
        reasons = sorted({e.dead for e in dead})
        lines.warn(
            f"Reward: {len(dead)} lines (lines {_ranges(e.line for e in dead)}) can never be looked up and are "
            f"ignored: {'; '.join(reasons)}"
        )

    live = [e for t in tables for e in t.values()]
    unary_any = [dict() for _ in range(n)]
    unary_state = [dict() for _ in range(n)]
    pair_copies: dict = {}
    for e in live:
        fixed = e.fixed
        if len(fixed) == 1:
            a = e.pattern[e.owner]
            if e.state is None:
                unary_any[e.owner][a] = e
            else:
                unary_state[e.owner][(e.state, a)] = e
        else:
            i, j = fixed
            pair_copies.setdefault((i, j), {}).setdefault((e.state, e.pattern[i], e.pattern[j]), []).append(e)

    data.unary = []
    for i in range(n):
        u = np.zeros((S, A[i]))
        for (s, a), e in unary_state[i].items():
            u[s, a] = e.value
        for a, e in unary_any[i].items():  # an any-state entry wins over a state entry
            u[:, a] = e.value
        data.unary.append(u)

    links = set(data.links)
    data.pairs = {link: np.zeros((S, A[link[0]], A[link[1]])) for link in data.links}
    unlinked: dict = {}
    one_sided: dict = {}
    shadowed = []
    for (i, j), entries in sorted(pair_copies.items()):
        for (s, ai, aj), copies in sorted(entries.items()):
            values = {c.value for c in copies}
            if len(values) > 1:
                raise lines.error(
                    copies[-1].line,
                    f"Reward: link {i}-{j}, state {s}, actions ({ai}, {aj}): agent {copies[0].owner}'s copy "
                    f"(line {copies[0].line}) says {copies[0].value:g} but agent {copies[-1].owner}'s says "
                    f"{copies[-1].value:g}",
                )
            for c in copies:
                mine = c.pattern[c.owner]
                if mine in unary_any[c.owner] or (s, mine) in unary_state[c.owner]:
                    shadowed.append(c.line)
            if (i, j) not in links:
                unlinked.setdefault((i, j), []).extend(c.line for c in copies)
                continue
            data.pairs[(i, j)][s, ai, aj] = copies[0].value
            if {c.owner for c in copies} != {i, j}:
                one_sided.setdefault((i, j), {}).setdefault((copies[0].owner, ai, aj), []).append(s)
    for (i, j), found in sorted(unlinked.items()):
        lines.warn(
            f"Reward: lines {_ranges(found)} pay agents {i} and {j}, which the Network does not link; "
            "the edges rule sums over links only, so they are ignored"
        )
    for (i, j), by_owner in sorted(one_sided.items()):
        parts = [
            f"({ai}, {aj}) only in agent {owner}'s table (states {_ranges(states)})"
            for (owner, ai, aj), states in sorted(by_owner.items())
        ]
        lines.warn(
            f"Reward: link {i}-{j} is described by one endpoint only for actions (a{i}, a{j}) = "
            + "; ".join(parts)
            + "; every other link's entries are written under both endpoints. Each such entry is paid once"
        )
    if shadowed:
        lines.warn(
            f"Reward: pair entries on lines {_ranges(shadowed)} share the owner's action with a unary entry; "
            "SDM'Studio's lookup would return the unary value instead, the edges rule adds both"
        )


def detection_states(Z: np.ndarray) -> list:
    """For each action, the next states in which ``o = O-1`` ("target seen") is
    more likely than its minimum over states.

    The sensor files' convention (FORMAT.md 7): an action watching a cell sees
    ``o = 1`` w.p. 0.8 when a target is there and 0.1 elsewhere; "off" and
    actions that watch nothing have the same row in every state (empty set).

    Examples
    --------
    >>> import numpy as np
    >>> Z = np.array([[[1, 0], [0.9, 0.1]], [[1, 0], [0.2, 0.8]]])  # (s', a, o)
    >>> detection_states(Z)
    [set(), {1}]
    """
    seen = Z[:, :, -1]
    return [set(np.flatnonzero(seen[:, a] > seen[:, a].min() + 1e-12).tolist()) for a in range(Z.shape[1])]


def _check_semantics(lines: _Lines, data: NdpomdpFile) -> None:
    """Warn where the reward pays scans that, per the observation model, cannot
    see the target, and where agents can never detect anything (FORMAT.md 8).
    Only for two observations (the sensor convention of :func:`detection_states`)."""
    if data.n_observations != 2:
        return
    detect = [detection_states(z) for z in data.observations]
    for (i, j), r in sorted(data.pairs.items()):
        blind: dict = {}
        for s, ai, aj in zip(*np.nonzero(r)):
            for k, a in ((i, ai), (j, aj)):
                if s not in detect[k][a]:
                    blind.setdefault((k, int(a)), []).append(int(s))
        if blind:
            parts = [
                f"agent {k}'s action {a} (detects in states {_ranges(detect[k][a]) or 'none'}) is paid in states "
                f"{_ranges(states)}"
                for (k, a), states in sorted(blind.items())
            ]
            lines.warn(f"Reward: link {i}-{j} pays joint scans that cannot see the target: " + "; ".join(parts))
    # States reachable from b0 under the (action-independent) dynamics.
    reach = set(np.flatnonzero(data.b0 > 0).tolist())
    frontier = list(reach)
    while frontier:
        s = frontier.pop()
        for s2 in np.flatnonzero(data.transitions[s] > 0).tolist():
            if s2 not in reach:
                reach.add(s2)
                frontier.append(s2)
    blind_agents = [i for i in range(data.n_agents) if not any(d & reach for d in detect[i])]
    if blind_agents:
        earning = [
            i for i in blind_agents
            if any(np.any(r[sorted(reach)] != 0) for link, r in data.pairs.items() if i in link)
            or np.any(data.unary[i][sorted(reach)] != 0)
        ]
        lines.warn(
            f"agents {blind_agents} can never detect a target: no action of theirs detects in any state "
            f"reachable from b0 ({len(reach)} of {data.n_states} states); their observations are pure noise"
            + (f" (agents {earning} are still paid for some scans)" if earning else " and they earn nothing")
        )
