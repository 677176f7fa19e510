"""Files and resources: atomic writes, JSON documents read with clear errors, and the memory limit (stdlib only).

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
import json
import math
import os
import re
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


def atomic_write(path, text: str) -> None:
    """Write ``text`` to ``path`` so that readers see the old or the new file, never a part.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.json")
    >>> atomic_write(p, "{}"); open(p).read()
    '{}'
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    remove_stale_temporaries(path)
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        # Interrupted or failed: leave the previous file, remove the partial one.
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def remove_stale_temporaries(path) -> list:
    """Remove the temporary files of :func:`atomic_write` for ``path`` left by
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
        candidates = list(path.parent.glob(f".{path.name}.*.tmp"))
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


def check_writable(path, option: str = "output") -> Path:
    """``path`` if a file can be written there, else a :class:`ValueError` saying
    why, before any work is done (an existing directory, a missing or
    read-only directory, a read-only file).

    Examples
    --------
    >>> import tempfile
    >>> check_writable(tempfile.mkdtemp(), "--out")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: --out ...: is a directory, not a file
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{option} {path}: is a directory, not a file")
    parent = path.resolve().parent
    if not parent.is_dir():
        raise ValueError(f"{option} {path}: no such directory {parent}")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{option} {path}: the file is not writable")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{option} {path}: the directory {parent} is not writable")
    return path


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
    try:
        size = Path(path).stat().st_size
    except OSError:
        size = 0  # reported by the read below
    # The text, and Python's objects for its numbers (about 32 bytes for some 20 characters each).
    check_memory(JSON_BYTES * size, f"{path}: reading a {what} of {size} bytes", "check that this is the right file")
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text {what} (not UTF-8: {exc.reason} at byte {exc.start})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise ValueError(f"{path}: JSON nested too deeply to be a {what}") from None
