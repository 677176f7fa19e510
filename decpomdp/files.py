"""Files and resources: outputs that never destroy what they do not own, inputs read within the
memory limit, strict JSON, and the memory limit itself (stdlib and numpy only).

Outputs
-------
Every writer of the package checks its path with :func:`check_output` before
the work and writes through :func:`atomic_output` (:func:`atomic_write` for
text): an empty path, a directory, a device, a FIFO, a socket and the files
the command reads are refused; a symbolic link is written through to its
target, atomically there (the link stays).  Documents are written with
:func:`dumps`, strict JSON (no NaN or infinities).

Inputs
------
Every file the package reads (models, policies, checkpoints, results) comes
through :func:`read_input`: a regular file's size is checked against the
memory limit before it is read; a device, a FIFO or a socket is read in
pieces, each checked, and a FIFO without a writer is refused after
:data:`FIFO_WAIT` seconds.

Memory limit
------------
Everything that allocates in proportion to its input (a model file's tables,
a flattened model, a joint chain) first estimates the bytes it needs and
calls :func:`check_memory`, which refuses with a :class:`ResourceError`
naming the estimate, the limit and what to do instead, before anything is
allocated.  The limit is, in order of precedence: the ``memory_limit``
option of the function asked (for example ``dp.load(path,
memory_limit="32G")``), the environment variable ``DECPOMDP_MEMORY_LIMIT``
(bytes, or a number with a suffix ``K``, ``M``, ``G``, ``T``, powers of 1024:
``8G``, ``1.5T``, ``500M``; ``none`` switches the check off), else
:data:`DEFAULT_MEMORY_LIMIT` (8 GiB).
"""

from __future__ import annotations

import base64
import contextlib
import errno
import glob
import json
import math
import os
import re
import select
import stat
import sys
import time
from pathlib import Path

import numpy as np

#: The memory limit when neither an option nor ``DECPOMDP_MEMORY_LIMIT`` gives one: 8 GiB.
DEFAULT_MEMORY_LIMIT = 8 * 2**30

#: The environment variable that overrides :data:`DEFAULT_MEMORY_LIMIT`.
MEMORY_LIMIT_VARIABLE = "DECPOMDP_MEMORY_LIMIT"

_UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40, "P": 2**50}
_SIZE = re.compile(r"\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE]([+-]?[0-9]+))?\s*([KMGTP]?)(?:I?B)?\s*", re.IGNORECASE)
_UNLIMITED = {"none", "off", "unlimited", "inf"}


class ResourceError(ValueError):
    """A computation would need more memory than the limit allows (see the module notes).

    The message names what was to be allocated, the estimate, the limit and
    where the limit comes from, and what to do instead.

    Examples
    --------
    >>> issubclass(ResourceError, ValueError)
    True
    """


def parse_size(text) -> int | None:
    """Bytes from ``text``: an integer, or a number with a suffix ``K``, ``M``, ``G``, ``T`` (powers of 1024).

    ``None``, ``"none"``, ``"off"``, ``"unlimited"`` and ``"inf"`` mean no
    limit (``None``).  Anything else raises a :class:`ValueError`.

    Examples
    --------
    >>> parse_size("8G"), parse_size("1.5k"), parse_size(4096), parse_size("512MiB")
    (8589934592, 1536, 4096, 536870912)
    >>> parse_size("none") is None
    True
    >>> parse_size("lots")
    Traceback (most recent call last):
    ...
    ValueError: memory limit 'lots' is not a size: bytes, or a number with K, M, G or T (e.g. 8G), or none
    """
    if text is None:
        return None
    if isinstance(text, bool):
        raise ValueError(f"memory limit {text!r} is not a size: bytes, or a number with K, M, G or T (e.g. 8G), "
                         "or none")
    if isinstance(text, (int, float)):
        if isinstance(text, float) and math.isinf(text) and text > 0:
            return None
        if not math.isfinite(text) or text <= 0:
            raise ValueError(f"memory limit {text!r} must be a positive number of bytes")
        return int(text)
    word = str(text).strip()
    if word.lower() in _UNLIMITED:
        return None
    match = _SIZE.fullmatch(word)
    if match is None:
        raise ValueError(f"memory limit {text!r} is not a size: bytes, or a number with K, M, G or T (e.g. 8G), "
                         "or none")
    try:
        number = float(match.group(1)) * 10.0 ** int(match.group(2) or 0) * _UNITS[match.group(3).upper()]
    except OverflowError:
        number = math.inf
    if not math.isfinite(number) or number < 1:
        raise ValueError(f"memory limit {text!r} must be a positive number of bytes")
    return int(number)


def memory_limit(limit=None) -> tuple:
    """The limit in force: ``(bytes or None for no limit, where it comes from)``.

    Parameters
    ----------
    limit : int, str or None
        An explicit limit (an option); ``None`` reads ``DECPOMDP_MEMORY_LIMIT``,
        then falls back to :data:`DEFAULT_MEMORY_LIMIT`.

    Examples
    --------
    >>> memory_limit("2G")
    (2147483648, 'the memory_limit option')
    """
    if limit is not None:
        return parse_size(limit), "the memory_limit option"
    env = os.environ.get(MEMORY_LIMIT_VARIABLE)
    if env is not None and env.strip():
        try:
            return parse_size(env), f"{MEMORY_LIMIT_VARIABLE}={env.strip()}"
        except ValueError as exc:
            raise ValueError(f"environment variable {MEMORY_LIMIT_VARIABLE}: {exc}") from None
    return DEFAULT_MEMORY_LIMIT, "the default"


def format_bytes(n) -> str:
    """``n`` bytes for people: ``'8 GiB'``, ``'1.5 MiB'``, ``'2.2e+13 TiB'``.

    Examples
    --------
    >>> format_bytes(8 * 2**30), format_bytes(1536), format_bytes(10)
    ('8 GiB', '1.5 KiB', '10 bytes')
    """
    n = float(n)
    if n < 1024:
        return f"{n:.0f} bytes"
    for unit in ("KiB", "MiB", "GiB", "TiB"):
        n /= 1024.0
        if n < 1024 or unit == "TiB":
            return f"{n:.3g} {unit}" if n < 1e6 else f"{n:.2g} {unit}"
    return f"{n:.3g} TiB"  # unreachable


def check_memory(nbytes, what: str, advice: str, limit=None) -> None:
    """Refuse, before allocating, what would need more than the memory limit.

    Parameters
    ----------
    nbytes : int or float
        The estimate (Python ints do not overflow: pass products of sizes as they are).
    what : str
        What would be allocated, with its sizes (and the file and line, where there is one).
    advice : str
        What to do instead.
    limit : int, str or None
        An explicit limit (a function's ``memory_limit`` option); see :func:`memory_limit`.

    Raises
    ------
    ResourceError
        When ``nbytes`` exceeds the limit.

    Examples
    --------
    >>> check_memory(1000, "a small table", "nothing", limit="1M")
    >>> check_memory(3 * 2**30, "the table T (1000 x 1000 x 400)", "use fewer states", limit="2G")
    Traceback (most recent call last):
    ...
    decpomdp.files.ResourceError: the table T (1000 x 1000 x 400) would need about 3 GiB, more than the memory limit of 2 GiB (the memory_limit option; the environment variable DECPOMDP_MEMORY_LIMIT, e.g. DECPOMDP_MEMORY_LIMIT=16G, sets it); use fewer states
    """
    bound, source = memory_limit(limit)
    if bound is None or nbytes <= bound:
        return
    raise ResourceError(
        f"{what} would need about {format_bytes(nbytes)}, more than the memory limit of {format_bytes(bound)} "
        f"({source}; the environment variable {MEMORY_LIMIT_VARIABLE}, e.g. {MEMORY_LIMIT_VARIABLE}=16G, sets it); "
        f"{advice}"
    )


#: What a file type is called in messages, by :func:`stat.S_IFMT` of its mode.
_KINDS = {stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device", stat.S_IFIFO: "a FIFO (named pipe)",
          stat.S_IFSOCK: "a socket", stat.S_IFDIR: "a directory"}


def file_kind(mode: int) -> str:
    """What a file of ``mode`` (``os.stat(path).st_mode``) is, in words.

    Examples
    --------
    >>> import stat
    >>> file_kind(stat.S_IFCHR | 0o666), file_kind(stat.S_IFREG | 0o644)
    ('a character device', 'a regular file')
    """
    if stat.S_ISREG(mode):
        return "a regular file"
    return _KINDS.get(stat.S_IFMT(mode), "not a regular file")


def _stat(path: Path, option: str):
    """``os.stat(path)`` (through symbolic links), None where nothing is there; a :class:`ValueError`
    for a symbolic link that loops."""
    try:
        return os.stat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ValueError(f"{option} {path}: a symbolic link that loops (it never reaches a file)") from None
        raise ValueError(f"{option} {path}: {exc.strerror}") from None


def check_output(path, option: str = "output", inputs=()) -> Path:
    """Where a writer may write ``path``, checked before any work is done: the file itself, or the
    target of a symbolic link (which then stays a link, to the new file); a :class:`ValueError`
    naming ``option`` and what is wrong otherwise.

    Every writer of the package goes through here (the command line's ``--out``, ``--checkpoint``,
    ``plot -o`` and ``draw -o``, :func:`decpomdp.save`, policy and result files, checkpoints), so
    a write never destroys what it does not own.  Refused: an empty path; a directory; a device,
    a FIFO, a socket or anything else that is not a regular file; a path that is one of
    ``inputs`` (the model or policy file read), also through links; a read-only file; a
    missing or read-only directory.

    Parameters
    ----------
    path : str or Path
    option : str
        How the path was given, for messages (``"--out"``).
    inputs : sequence of str or Path
        Files the command reads (those that do not exist are ignored).

    Returns
    -------
    Path
        The file to replace: ``path``, or the file a symbolic link at ``path`` leads to.

    Examples
    --------
    >>> import os, tempfile
    >>> d = tempfile.mkdtemp(); model = os.path.join(d, "m.dpomdp"); _ = open(model, "w").write("x")
    >>> check_output(os.path.join(d, "p.json"), "--out").name
    'p.json'
    >>> check_output(model, "--out", inputs=[model])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: --out ...m.dpomdp: is the input file ...m.dpomdp; writing there would destroy it (give another name)
    >>> check_output(d, "--out")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: --out ...: is a directory, not a file
    >>> check_output("", "--out")
    Traceback (most recent call last):
    ...
    ValueError: --out: an empty path (give a file name)
    """
    if path is None or str(path) == "":
        raise ValueError(f"{option}: an empty path (give a file name)")
    path = Path(path)
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    st = _stat(path, option)
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise ValueError(f"{option} {path}: is a directory, not a file")
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{option} {path}: is {file_kind(st.st_mode)}, not a regular file; writing there would "
                             "not make a file (give a file name)")
        for source in inputs:
            try:
                same = source is not None and str(source) != "" and os.path.samefile(path, source)
            except (OSError, ValueError):
                same = False
            if same:
                raise ValueError(f"{option} {path}: is the input file {source}; writing there would destroy it "
                                 "(give another name)")
        if not os.access(path, os.W_OK):
            raise ValueError(f"{option} {path}: the file is not writable")
    parent = target.resolve().parent
    if not parent.is_dir():
        raise ValueError(f"{option} {path}: no such directory {parent}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {path}: the directory {parent} is not writable")
    return target


@contextlib.contextmanager
def atomic_output(path, option: str = "output", inputs=()):
    """A temporary file to write, that replaces ``path`` when the block ends without an error.

    :func:`check_output` checks ``path`` first (again, if the caller did before the work):
    through a symbolic link the link's target is replaced and the link stays.  Readers see
    the old file or the new one, never a part; an interrupted or failed write leaves the old
    file and removes the temporary one.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.bin")
    >>> with atomic_output(p) as tmp:
    ...     _ = tmp.write_bytes(b"new")
    >>> open(p, "rb").read()
    b'new'
    """
    target = check_output(path, option, inputs)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    remove_stale_temporaries(target)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        # Interrupted or failed: leave the previous file, remove the partial one.
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def atomic_write(path, text, option: str = "output", inputs=()) -> None:
    """Write ``text`` (str, as UTF-8, or bytes) to ``path`` through :func:`atomic_output`.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.json")
    >>> atomic_write(p, "{}"); open(p).read()
    '{}'
    """
    with atomic_output(path, option, inputs) as tmp:
        if isinstance(text, bytes):
            tmp.write_bytes(text)
        else:
            tmp.write_text(text, encoding="utf-8")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def remove_stale_temporaries(path) -> list:
    """Remove the temporary files of :func:`atomic_output` for ``path`` left by
    processes that no longer run (killed while writing); returns them.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()); (d / ".ck.json.999999999.tmp").write_text("{")
    1
    >>> [p.name for p in remove_stale_temporaries(d / "ck.json")]
    ['.ck.json.999999999.tmp']
    """
    path = Path(path)
    removed = []
    try:
        candidates = list(path.parent.glob(f".{glob.escape(path.name)}.*.tmp"))
    except OSError:
        return removed
    for tmp in candidates:
        pid = tmp.name[len(path.name) + 2:-len(".tmp")]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            try:
                tmp.unlink()
                removed.append(tmp)
            except OSError:
                pass
    return removed


def dumps(doc, **options) -> str:
    """``doc`` as strict JSON text (:func:`json.dumps` with ``options``), or a :class:`ValueError`
    naming the first number that is not finite: NaN and the infinities have no JSON form (a
    statistic that is undefined is written ``null``, with its reason, by whoever computes it).

    Examples
    --------
    >>> dumps({"a": [1.5, None]})
    '{"a": [1.5, null]}'
    >>> dumps({"runs": [{"value": float("nan")}]})
    Traceback (most recent call last):
    ...
    ValueError: not JSON: runs[0].value is nan (NaN and the infinities have no JSON form)
    """
    try:
        return json.dumps(doc, allow_nan=False, **options)
    except ValueError:
        where = _nonfinite(doc, "")
        if where is None:
            raise
        raise ValueError(f"not JSON: {where[0] or 'the document'} is {where[1]!r} (NaN and the infinities have no "
                         "JSON form)") from None


def _nonfinite(doc, where: str):
    """``(where, value)`` of the first number in ``doc`` that is not finite, else None."""
    if isinstance(doc, float):
        return None if math.isfinite(doc) else (where, doc)
    if isinstance(doc, dict):
        items = ((f"{where}.{k}" if where else str(k), v) for k, v in doc.items())
    elif isinstance(doc, (list, tuple)):
        items = ((f"{where}[{k}]", v) for k, v in enumerate(doc))
    else:
        return None
    for key, value in items:
        found = _nonfinite(value, key)
        if found is not None:
            return found
    return None


def encode_floats(array) -> str:
    """A float array's bytes (little-endian float64) as base64 text: exact, and
    about half the size of its ``repr`` digits in JSON.

    Examples
    --------
    >>> import numpy as np
    >>> decode_floats(encode_floats(np.array([0.1, 1 / 3])), (2,)).tolist() == [0.1, 1 / 3]
    True
    """
    return base64.b64encode(np.ascontiguousarray(array, dtype="<f8").tobytes()).decode("ascii")


def decode_floats(text: str, shape, what: str = "array"):
    """The array :func:`encode_floats` wrote, of ``shape``; a :class:`ValueError` naming ``what`` otherwise."""
    try:
        raw = base64.b64decode(text.encode("ascii"), validate=True)
    except (ValueError, AttributeError) as exc:
        raise ValueError(f"{what}: not base64 text ({exc})") from None
    count = int(np.prod(shape))
    if len(raw) != 8 * count:
        raise ValueError(f"{what}: {len(raw) // 8} floats where {tuple(shape)} needs {count}")
    return np.frombuffer(raw, dtype="<f8").astype(float).reshape(shape)


#: Seconds a read waits for the writer of a FIFO (named pipe) that has none, before refusing it.
FIFO_WAIT = 5.0

#: Bytes read at a time from a file that is not a regular file (a device, a pipe).
CHUNK = 2**20


def read_input(path, what: str = "file", per_byte: float = 1, advice: str = "check that this is the right file",
               limit=None) -> bytes:
    """The bytes of the file at ``path``, read within the memory limit: the one reader of every input.

    A regular file's size is checked against the limit before it is read; anything else (a
    character device such as ``/dev/zero``, whose size shows 0; a FIFO; a socket) is read in
    pieces and refused as soon as what came would pass the limit.  A FIFO without a writer
    is waited for :data:`FIFO_WAIT` seconds, then refused; it never blocks for good.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is to hold, for messages (``"policy file"``).
    per_byte : float
        Bytes of memory the caller needs per byte of the file (its text and what it parses).
    advice : str
        What to do instead, where the file is too large.
    limit : optional
        As :func:`check_memory`'s ``limit``.

    Raises
    ------
    ResourceError
        The file (or what came from it so far) would need more than the memory limit.
    ValueError
        A directory, a symbolic link that loops, a FIFO that nothing writes to.
    OSError
        The file cannot be opened (a missing file: :class:`FileNotFoundError`).

    Examples
    --------
    >>> import os, tempfile
    >>> d = tempfile.mkdtemp(); p = os.path.join(d, "x.json"); _ = open(p, "w").write("[1]")
    >>> read_input(p)
    b'[1]'
    >>> read_input(p, "policy file", per_byte=10**6, limit="1M")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    decpomdp.files.ResourceError: ...x.json: reading a policy file of 3 bytes would need about 2.86 MiB, more than the memory limit of 1 MiB (the memory_limit option; ...); check that this is the right file
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ValueError(f"{path}: a symbolic link that loops (it never reaches a file)") from None
        raise
    if stat.S_ISDIR(st.st_mode):
        raise ValueError(f"{path}: is a directory, not a {what}")
    if stat.S_ISREG(st.st_mode):
        check_memory(per_byte * st.st_size, f"{path}: reading a {what} of {st.st_size:,} bytes", advice, limit)
        with open(path, "rb") as fh:
            return fh.read()
    kind = file_kind(st.st_mode)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        return _read_special(fd, path, kind, what, per_byte, advice, limit, stat.S_ISFIFO(st.st_mode))
    finally:
        os.close(fd)


def _read_special(fd: int, path: Path, kind: str, what: str, per_byte, advice, limit, fifo: bool) -> bytes:
    """Everything ``fd`` gives until its end, in pieces, each checked against the memory limit."""
    chunks: list = []
    total = 0
    started = time.monotonic()
    while True:
        try:
            chunk = os.read(fd, CHUNK)
        except BlockingIOError:  # a writer, but nothing yet
            select.select([fd], [], [], 0.1)
            continue
        if not chunk:
            # A FIFO reads as ended while no writer has opened it: wait a little for one.
            if fifo and not chunks and time.monotonic() - started < FIFO_WAIT:
                time.sleep(0.02)
                continue
            if fifo and not chunks:
                raise ValueError(f"{path}: {kind} that nothing wrote to within {FIFO_WAIT:g} s, not a {what}")
            return b"".join(chunks)
        total += len(chunk)
        check_memory(per_byte * total, f"{path} ({kind}): a {what} of more than {total - len(chunk):,} bytes",
                     advice, limit)
        chunks.append(chunk)


#: Bytes of memory per byte of a JSON file while it is read (text and parsed objects).
JSON_BYTES = 10


def read_json(path, what: str = "file"):
    """The JSON document in ``path``; a :class:`ValueError` naming the file if it is not one.

    Text that is not UTF-8, nesting too deep for the parser and files too large
    for the memory limit (:class:`ResourceError`) are refused with the file's name.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.json")
    >>> _ = open(p, "w").write("[1, 2")
    >>> read_json(p)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: ...x.json: not valid JSON (Expecting ',' delimiter: line 1 column 6 (char 5))
    """
    # The text, and Python's objects for its numbers (about 32 bytes for some 20 characters each).
    raw = read_input(path, what, JSON_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text {what} (not UTF-8: {exc.reason} at byte {exc.start})") from None
    if text.startswith("\ufeff"):  # a UTF-8 byte order mark
        text = text[1:]
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise ValueError(f"{path}: JSON nested too deeply to be a {what}") from None
    except ValueError:  # an integer of more digits than Python converts
        raise ValueError(f"{path}: not a {what}: a number of more than {sys.get_int_max_str_digits()} digits") from None
