"""The benchmarks' shared harness: threads, timing, side-by-side rounds, options and results.

Every script in ``benchmarks/`` imports it before anything else::

    import harness  # first: one BLAS thread unless set, before numpy is imported

Importing it

* sets ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS``
  to 1 where they are not set, before numpy is imported (the benchmarks'
  matrices are small and the machines shared: extra BLAS threads only
  contend).  Set them yourself to measure otherwise; the command recorded
  then says so;
* puts the checkout holding this file first on ``sys.path``, so that a script
  measures the ``decpomdp`` beside it, not another installed copy, and the
  commit it records is that of the code it ran;
* takes the facts of the run at its start: the commit, whether the checkout
  has uncommitted changes (to tracked files outside ``benchmarks/results``),
  the date, the machine and its load.

Timing: :func:`timed` gives a call's CPU time (``time.process_time``) and wall
time (``time.perf_counter``); :func:`side_by_side` interleaves named cases in
rounds so that machine noise hits all of them alike, and reports the best and
median of each and the ratio to a baseline case; :func:`in_processes` runs
whole jobs side by side in separate processes.  :func:`parser` and
:func:`parse_args` give the common options (``--out DIR``, ``--quick``,
``--repeats``, ``--rounds``).

Results: :func:`write_results` writes ``<name>.json`` in one schema,
``decpomdp-benchmark/1``::

    {"schema": "decpomdp-benchmark/1", "benchmark": name,
     "command": "python benchmarks/<script>.py <args as run>",
     "commit": <git HEAD>, "dirty": <uncommitted changes>, "date": <ISO 8601, UTC>,
     "machine": {"cpus", "platform", "processor", "load_average" (1, 5, 15 min, at start),
                 "threads" (the BLAS thread variables)},
     "python": <version>,
     "versions": {"decpomdp", "numpy", "scipy", "opt_einsum", "networkx"},
     "figures": <the script's rows>}

and ``<name>.md``: the table's title, the same facts, then the table.
Results recorded before the harness carry ``machine: {"note": ...}`` and
``null`` versions.  :func:`figures` reads a results file of either kind.
"""

from __future__ import annotations

import os
import sys

#: The BLAS/OpenMP thread variables the harness sets to 1 unless set.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

for _var in THREAD_VARIABLES:
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import concurrent.futures as cf  # noqa: E402
import datetime  # noqa: E402
import importlib.metadata  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import platform  # noqa: E402
import shlex  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

#: The benchmarks folder, the checkout holding it, and the benchmark files beside the checkout.
BENCHMARKS = Path(__file__).resolve().parent
REPO = BENCHMARKS.parent
PROBLEMS = REPO.parent / "shared" / "problems"
#: Where the committed results live.
RESULTS = BENCHMARKS / "results"

#: The results schema written by :func:`write_results`.
SCHEMA = "decpomdp-benchmark/1"
#: The libraries whose versions a result records.
LIBRARIES = ("decpomdp", "numpy", "scipy", "opt_einsum", "networkx")

#: Whether numpy was already imported when the harness set the thread variables
#: (then they may not have taken effect: import the harness first).
NUMPY_BEFORE = "numpy" in sys.modules
if NUMPY_BEFORE and Path(getattr(sys.modules.get("__main__"), "__file__", "") or ".").resolve().parent == BENCHMARKS:
    import warnings  # a benchmark script imported numpy before the harness

    warnings.warn("benchmarks/harness.py imported after numpy: its thread settings may not apply", stacklevel=2)

if str(REPO) not in sys.path[:1]:
    sys.path.insert(0, str(REPO))


# -- facts of the run -----------------------------------------------------------------------------

def _git(*args) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def _start_facts() -> dict:
    head = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)benchmarks/results")
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        load = None
    return {
        "commit": head.strip() if head else None,
        "dirty": None if status is None else bool(status.strip()),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "processor": platform.processor() or platform.machine(), "load_average": load,
                    "threads": {v: os.environ.get(v) for v in THREAD_VARIABLES}},
        "python": platform.python_version(),
    }


#: The run's facts, taken when the harness was first imported (see :func:`facts`).
START = _start_facts()


def versions() -> dict:
    """The versions of :data:`LIBRARIES` (``None`` for one not installed).

    ``decpomdp``'s is that of the package imported (the checkout's, see the
    module notes), not of whatever copy is installed.

    Examples
    --------
    >>> sorted(versions()) == sorted(LIBRARIES)
    True
    """
    out = {}
    for name in LIBRARIES:
        module = sys.modules.get(name)
        version = getattr(module, "__version__", None)
        if version is None:
            try:
                version = importlib.metadata.version(name.replace("_", "-"))
            except importlib.metadata.PackageNotFoundError:
                version = None
        out[name] = version
    return out


def facts() -> dict:
    """The run's facts: commit, dirty, date, machine, python and versions.

    Commit, date and the machine's load are those at the start of the run
    (the harness's import); versions are read now.

    Examples
    --------
    >>> f = facts()
    >>> sorted(f)
    ['commit', 'date', 'dirty', 'machine', 'python', 'versions']
    >>> sorted(f["machine"])
    ['cpus', 'load_average', 'platform', 'processor', 'threads']
    """
    out = json.loads(json.dumps(START))
    out["versions"] = versions()
    return out


def command(argv=None, script=None) -> str:
    """The command line that reruns this benchmark: ``python benchmarks/<script>.py <args>``.

    ``argv`` defaults to ``sys.argv[1:]`` and ``script`` to the running
    script.  A thread variable set to anything but 1 is put in front of it.

    Examples
    --------
    >>> command(["--quick", "--out", "my dir"], script="benchmarks/em_speed.py")
    "python benchmarks/em_speed.py --quick --out 'my dir'"
    """
    argv = [str(a) for a in (sys.argv[1:] if argv is None else argv)]
    if script is None:
        script = sys.argv[0] or "benchmarks/?.py"
    path = Path(script).resolve()
    try:
        shown = path.relative_to(REPO).as_posix()
    except ValueError:
        shown = f"benchmarks/{path.name}"
    env = [f"{v}={os.environ[v]}" for v in THREAD_VARIABLES if os.environ.get(v, "1") != "1"]
    return " ".join(env + ["python", shown] + ([shlex.join(argv)] if argv else []))


# -- timing ---------------------------------------------------------------------------------------

@dataclass
class Timing:
    """One call's CPU and wall seconds, and what it returned."""

    cpu: float
    wall: float
    value: object = None


def timed(fn, *args, **kwargs) -> Timing:
    """Call ``fn(*args, **kwargs)``; its CPU time (``time.process_time``, this process's
    threads) and wall time (``time.perf_counter``), and its value.

    Examples
    --------
    >>> t = timed(sum, [1, 2, 3])
    >>> t.value, t.cpu >= 0.0, t.wall >= 0.0
    (6, True, True)
    """
    cpu, wall = time.process_time(), time.perf_counter()
    value = fn(*args, **kwargs)
    return Timing(time.process_time() - cpu, time.perf_counter() - wall, value)


@dataclass
class CaseTimes:
    """The timed calls of one case of :func:`side_by_side`.

    Attributes
    ----------
    name : str
    cpu, wall : list of float
        Seconds of each timed call, in the order they ran.
    values : list
        What each timed call returned.
    ratio_cpu, ratio_wall : float or None
        Median CPU (wall) time over the baseline case's median; ``None``
        without a baseline.
    """

    name: str
    cpu: list = field(default_factory=list)
    wall: list = field(default_factory=list)
    values: list = field(default_factory=list)
    ratio_cpu: float | None = None
    ratio_wall: float | None = None

    @property
    def best_cpu(self) -> float:
        """The least CPU seconds of a call."""
        return min(self.cpu)

    @property
    def median_cpu(self) -> float:
        """The median CPU seconds of a call."""
        return statistics.median(self.cpu)

    @property
    def best_wall(self) -> float:
        """The least wall seconds of a call."""
        return min(self.wall)

    @property
    def median_wall(self) -> float:
        """The median wall seconds of a call."""
        return statistics.median(self.wall)

    def as_dict(self) -> dict:
        """The figures of the case: calls, best and median CPU and wall seconds, ratios.

        Examples
        --------
        >>> sorted(CaseTimes("a", [1.0], [2.0]).as_dict())
        ['best_cpu', 'best_wall', 'calls', 'median_cpu', 'median_wall', 'ratio_cpu', 'ratio_wall']
        """
        return {"calls": len(self.wall), "best_cpu": self.best_cpu, "median_cpu": self.median_cpu,
                "best_wall": self.best_wall, "median_wall": self.median_wall,
                "ratio_cpu": self.ratio_cpu, "ratio_wall": self.ratio_wall}


def side_by_side(cases: dict, repeats: int = 1, rounds: int = 3, baseline: str | None = None,
                 warmup: bool = True, budget: float | None = None, min_rounds: int = 1) -> dict:
    """Time named cases interleaved in rounds, so that the machine's noise hits them all alike.

    Each round runs every case in turn (in the order of ``cases``), each
    ``repeats`` times in a row; ``rounds`` rounds.  With ``warmup`` every case
    is first called once, untimed (caches, compiled contractions).  With a
    ``budget`` (wall seconds), no further round starts once the timed calls
    have taken that long and ``min_rounds`` rounds are done.

    Parameters
    ----------
    cases : dict of str to callable
        Name to a function of no arguments.
    repeats, rounds : int
    baseline : str, optional
        The case the others' ratios refer to.
    warmup : bool
    budget : float, optional
    min_rounds : int

    Returns
    -------
    dict of str to CaseTimes
        In the order of ``cases``, with each case's best and median CPU and
        wall time (:class:`CaseTimes`) and, given a baseline, the ratio of its
        medians to the baseline's.

    Examples
    --------
    >>> order = []
    >>> times = side_by_side({"a": lambda: order.append("a"), "b": lambda: order.append("b")},
    ...                      repeats=2, rounds=2, baseline="a")
    >>> "".join(order)  # warm-up, then two rounds
    'abaabbaabb'
    >>> [t.name for t in times.values()], len(times["b"].wall), times["a"].ratio_wall
    (['a', 'b'], 4, 1.0)
    """
    if baseline is not None and baseline not in cases:
        raise ValueError(f"baseline {baseline!r} is not one of the cases {list(cases)}")
    out = {name: CaseTimes(name) for name in cases}
    if warmup:
        for fn in cases.values():
            fn()
    spent = 0.0
    for done in range(rounds):
        if budget is not None and done >= max(min_rounds, 1) and spent >= budget:
            break
        for name, fn in cases.items():
            for _ in range(repeats):
                t = timed(fn)
                out[name].cpu.append(t.cpu)
                out[name].wall.append(t.wall)
                out[name].values.append(t.value)
                spent += t.wall
    if baseline is not None:
        base = out[baseline]
        for case in out.values():
            case.ratio_cpu = case.median_cpu / base.median_cpu if base.median_cpu > 0 else float("nan")
            case.ratio_wall = case.median_wall / base.median_wall if base.median_wall > 0 else float("nan")
    return out


def in_processes(fn, jobs, workers: int = 2, on_result=None, fresh: bool = False) -> list:
    """Run ``fn(*job)`` for every job, ``workers`` at a time in separate processes: whole jobs side by side.

    Processes are spawned (each imports the script afresh, the harness first,
    so each has the thread settings).  ``on_result(job, result)`` is called as
    each job finishes (in the order they finish); the results are returned in
    the order of ``jobs``.  With ``workers`` <= 1 the jobs run one after
    another in this process, unless ``fresh``: then every job runs in a new
    process of its own (clean caches, its own peak memory).

    ``fn`` must be a module-level function of the script (the processes import
    it by name).

    Examples
    --------
    >>> in_processes(pow, [(2, 3), (3, 2)], workers=1)
    [8, 9]
    """
    jobs = [tuple(job) for job in jobs]
    results: list = [None] * len(jobs)
    if workers <= 1 and not fresh:
        for i, job in enumerate(jobs):
            results[i] = fn(*job)
            if on_result is not None:
                on_result(job, results[i])
        return results
    context = mp.get_context("spawn")
    if fresh and sys.version_info < (3, 11):  # no max_tasks_per_child: one pool per job
        for i, job in enumerate(jobs):
            with cf.ProcessPoolExecutor(1, mp_context=context) as pool:
                results[i] = pool.submit(fn, *job).result()
            if on_result is not None:
                on_result(job, results[i])
        return results
    extra = {"max_tasks_per_child": 1} if fresh else {}
    with cf.ProcessPoolExecutor(max(workers, 1), mp_context=context, **extra) as pool:
        futures = {pool.submit(fn, *job): i for i, job in enumerate(jobs)}
        for f in cf.as_completed(futures):
            i = futures[f]
            results[i] = f.result()
            if on_result is not None:
                on_result(jobs[i], results[i])
    return results


# -- options --------------------------------------------------------------------------------------

def parser(doc: str, out=None, quick: str | None = "a small run (seconds) that checks the script",
           repeats: int | None = None, rounds: int | None = None) -> argparse.ArgumentParser:
    """An argument parser with the benchmarks' common options.

    Parameters
    ----------
    doc : str
        The script's docstring: ``--help`` prints it as written.
    out : str, Path, None or False
        ``--out DIR``, the folder results are written to: a default folder
        (used unless ``--quick``), ``None`` (nothing written unless given) or
        ``False`` (no such option).
    quick : str or None
        The help of ``--quick``; ``None``: no such option.
    repeats, rounds : int, optional
        Defaults of ``--repeats`` (timed calls of a case in a row) and
        ``--rounds`` (rounds of :func:`side_by_side`); ``None``: no such option.

    Examples
    --------
    >>> args = parse_args(parser("A benchmark.", repeats=3), ["--quick"])
    >>> args.quick, args.repeats, args.out
    (True, 3, None)
    """
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    if out is not False:
        default = "" if out is None else f" (default: {_shown(out)}, none with --quick)"
        p.add_argument("--out", type=Path, default=None, metavar="DIR",
                       help="folder the results (.json in the harness's schema, .md) are written to" + default)
        p.set_defaults(_out_default=out)
    if quick is not None:
        p.add_argument("--quick", action="store_true", help=quick)
    if repeats is not None:
        p.add_argument("--repeats", type=int, default=repeats, metavar="R",
                       help=f"timed calls of each case in a row, per round (default {repeats})")
    if rounds is not None:
        p.add_argument("--rounds", type=int, default=rounds, metavar="K",
                       help=f"rounds in which every case takes its turn (default {rounds})")
    return p


def _shown(path) -> str:
    try:
        return Path(path).resolve().relative_to(REPO).as_posix()
    except ValueError:
        return str(path)


def parse_args(p: argparse.ArgumentParser, argv=None) -> argparse.Namespace:
    """Parse ``argv`` (default ``sys.argv[1:]``); ``args.argv`` keeps the arguments as given
    (for :func:`write_results`) and ``args.out`` takes the parser's default folder
    unless ``--quick`` was given.

    Examples
    --------
    >>> args = parse_args(parser("A benchmark.", out="results"), [])
    >>> args.out.name, args.argv
    ('results', [])
    """
    args = p.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    default = getattr(args, "_out_default", None)
    if hasattr(args, "_out_default"):
        del args._out_default
    if getattr(args, "out", None) is None and default and not getattr(args, "quick", False):
        args.out = Path(default)
    return args


def quick_defaults(p: argparse.ArgumentParser, args: argparse.Namespace, **values) -> argparse.Namespace:
    """With ``--quick``, the options still at their defaults take ``values`` (options given keep theirs).

    Examples
    --------
    >>> p = parser("A benchmark.", repeats=9)
    >>> _ = p.add_argument("--nodes", type=int, nargs="+", default=[2, 3])
    >>> args = quick_defaults(p, parse_args(p, ["--quick", "--nodes", "4"]), nodes=[2], repeats=1)
    >>> args.nodes, args.repeats
    ([4], 1)
    """
    if getattr(args, "quick", False):
        for key, value in values.items():
            if getattr(args, key) == p.get_default(key):
                setattr(args, key, value)
    return args


# -- results --------------------------------------------------------------------------------------

def document(name: str, figures, argv=None, script=None, **facts_) -> dict:
    """The results document of a benchmark in the schema :data:`SCHEMA`.

    ``facts_`` override the run's facts (``commit``, ``dirty``, ``date``,
    ``machine``, ``python``, ``versions``; for results recorded earlier);
    ``command`` overrides the command.

    Examples
    --------
    >>> doc = document("demo", [{"n": 1}], ["--quick"], script="benchmarks/demo.py")
    >>> doc["schema"], doc["benchmark"], doc["command"], doc["figures"]
    ('decpomdp-benchmark/1', 'demo', 'python benchmarks/demo.py --quick', [{'n': 1}])
    """
    run = facts()
    unknown = set(facts_) - set(run) - {"command"}
    if unknown:
        raise TypeError(f"unknown facts {sorted(unknown)}")
    run.update(facts_)
    return {"schema": SCHEMA, "benchmark": name, "command": facts_.get("command") or command(argv, script),
            "commit": run["commit"], "dirty": run["dirty"], "date": run["date"], "machine": run["machine"],
            "python": run["python"], "versions": run["versions"], "figures": figures}


def facts_markdown(doc: dict) -> str:
    """The facts of a results document as markdown lines (the top of its ``.md``).

    Examples
    --------
    >>> doc = document("demo", [], [], script="benchmarks/demo.py", commit="abc", dirty=False)
    >>> print(facts_markdown(doc).splitlines()[0])
    - command: `python benchmarks/demo.py`
    """
    machine = doc.get("machine") or {}
    if "note" in machine:
        machine_text = machine["note"]
    else:
        load = machine.get("load_average")
        threads = machine.get("threads") or {}
        machine_text = (f"{machine.get('cpus')} CPUs, {machine.get('platform')}, {machine.get('processor')}"
                        + (f"; load average {' / '.join(f'{x:.2f}' for x in load)} (1, 5, 15 min) at start"
                           if load else "")
                        + ("; " + ", ".join(f"{k}={v}" for k, v in threads.items()) if threads else ""))
    commit = doc.get("commit") or "unknown"
    dirty = {True: " (with uncommitted changes)", False: "", None: ""}[doc.get("dirty")]
    vers = doc.get("versions")
    libraries = "not recorded" if not vers else ", ".join(f"{k} {v}" for k, v in vers.items())
    return "\n".join([f"- command: `{doc['command']}`", f"- commit: `{commit}`{dirty}", f"- date: {doc['date']}",
                      f"- machine: {machine_text}",
                      f"- Python {doc.get('python') or 'not recorded'}; versions: {libraries}"])


def markdown(doc: dict, table_markdown: str) -> str:
    """The ``.md`` of a results document: the table's title (its first line, if a ``#``
    heading), the facts (:func:`facts_markdown`), then the rest of the table.

    Examples
    --------
    >>> doc = document("demo", [], [], script="benchmarks/demo.py")
    >>> md = markdown(doc, "# Demo\\n\\n| a |\\n|---|\\n| 1 |")
    >>> md.splitlines()[0], md.splitlines()[2].startswith("- command:"), md.rstrip().endswith("| 1 |")
    ('# Demo', True, True)
    """
    body = table_markdown.strip("\n")
    title = ""
    if body.startswith("# "):
        title, _, body = body.partition("\n")
        title += "\n\n"
    return title + facts_markdown(doc) + "\n\n" + body.strip("\n") + "\n"


def write_results(name: str, figures, table_markdown: str | None, out_dir, argv=None, script=None, indent=1,
                  **facts_) -> list:
    """Write ``<name>.json`` (:func:`document`) and, given a table, ``<name>.md`` (:func:`markdown`) into ``out_dir``.

    ``argv`` is the script's arguments as run (``args.argv`` of
    :func:`parse_args`); ``script`` defaults to the running script;
    ``indent`` is the JSON's (``None``: one line, for large figures).  Returns
    the paths written.  The folder is created if needed.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     paths = write_results("demo", {"rows": []}, "# Demo\\n", tmp, [], script="benchmarks/demo.py")
    ...     [p.name for p in paths], json.loads(paths[0].read_text())["figures"]
    (['demo.json', 'demo.md'], {'rows': []})
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = document(name, figures, argv, script, **facts_)
    paths = [out / f"{name}.json"]
    paths[0].write_text(json.dumps(doc, indent=indent) + "\n")
    if table_markdown is not None:
        paths.append(out / f"{name}.md")
        paths[1].write_text(markdown(doc, table_markdown))
    return paths


def is_document(data) -> bool:
    """Whether ``data`` (parsed JSON) is a results document of this harness."""
    return isinstance(data, dict) and data.get("schema") == SCHEMA


def figures(source):
    """The figures of a results file (a path) or of parsed JSON: the ``figures`` of a
    document in the schema, or the whole JSON of a file written before it.

    Examples
    --------
    >>> figures(document("demo", [1, 2], [], script="benchmarks/demo.py"))
    [1, 2]
    >>> figures({"rows": [1, 2]})  # a file from before the harness
    {'rows': [1, 2]}
    """
    data = json.loads(Path(source).read_text()) if isinstance(source, (str, Path)) else source
    return data["figures"] if is_document(data) else data


def _cell(value) -> str:
    return str(value).replace("|", "\\|")


class Table:
    """A markdown table printed row by row as it is filled (long benchmarks show progress).

    Examples
    --------
    >>> t = Table(["model", "ms"], title="Demo", echo=False)
    >>> t.add("dectiger", "0.25")
    >>> print(t.markdown())
    # Demo
    <BLANKLINE>
    | model | ms |
    |---|---|
    | dectiger | 0.25 |
    """

    def __init__(self, headers, title: str | None = None, note: str | None = None, echo: bool = True):
        self.lines = ([f"# {title}", ""] if title else []) + ([note, ""] if note else [])
        self.lines += ["| " + " | ".join(_cell(h) for h in headers) + " |", "|" + "---|" * len(headers)]
        self.echo = echo
        if echo:
            print("\n".join(self.lines), flush=True)

    def add(self, *cells) -> None:
        """Add (and print) a row."""
        line = "| " + " | ".join(_cell(c) for c in cells) + " |"
        self.lines.append(line)
        if self.echo:
            print(line, flush=True)

    def text(self, *lines) -> None:
        """Add (and print) lines below the table (a note, a fitted figure)."""
        self.lines += ["", *lines]
        if self.echo:
            print("\n" + "\n".join(lines), flush=True)

    def markdown(self) -> str:
        """The table so far."""
        return "\n".join(self.lines)


def seconds(x: float) -> str:
    """Seconds in a readable unit (us, ms or s), for tables.

    Examples
    --------
    >>> seconds(2.5e-5), seconds(0.0123), seconds(12.0)
    ('25.0 us', '12.30 ms', '12.00 s')
    """
    if x < 1e-3:
        return f"{x * 1e6:.1f} us"
    if x < 1.0:
        return f"{x * 1e3:.2f} ms"
    return f"{x:.2f} s"



# -- anytime curves -------------------------------------------------------------------------------
def best_so_far(result) -> list:
    """A solve's best value so far against its clock: ``[(seconds, value), ...]`` at each new best
    (every record of every restart carries the solve's clock).

    Examples
    --------
    >>> from types import SimpleNamespace as N
    >>> r = N(runs=[N(history=[N(seconds=1.0, value=2.0), N(seconds=3.0, value=1.0)]),
    ...             N(history=[N(seconds=2.0, value=5.0)])])
    >>> best_so_far(r)
    [(1.0, 2.0), (2.0, 5.0)]
    """
    records = sorted((r.seconds, r.value) for run in result.runs for r in run.history)
    out, best = [], float("-inf")
    for s, value in records:
        if value > best:
            best = value
            out.append((s, value))
    return out


#: The curves' styles: the pipeline (the default) black, plain EM orange.
CURVE_STYLES = (("pipeline", dict(color="black", lw=1.8)), ("em", dict(color="tab:orange", lw=1.2)))


def anytime_panel(ax, rows: dict, limit: float, title: str, labels=None) -> None:
    """One panel of best-so-far curves: ``rows[algorithm]`` with ``curve`` and ``best``, drawn as
    steps to ``limit`` seconds on a symlog time axis."""
    labels = labels or {"pipeline": "pipeline", "em": "plain EM"}
    for algorithm, style in CURVE_STYLES:
        row = rows[algorithm]
        xs = [s for s, _ in row["curve"]] + [limit]
        ys = [v for _, v in row["curve"]] + [row["best"]]
        ax.step(xs, ys, where="post", label=labels[algorithm], **style)
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlim(0, limit)
    ax.set_title(title, fontsize="medium")
    ax.set_xlabel("seconds")
    ax.set_ylabel("best value so far")
    ax.grid(True, alpha=0.3)


def save_panels(fig, axes, used: int, path) -> None:
    """The legend on the first panel, the unused panels hidden, the figure saved to ``path``."""
    from decpomdp.plot import save_figure

    axes[0].legend(fontsize="small", loc="lower right")
    for ax in axes[used:]:
        ax.set_visible(False)
    fig.tight_layout()
    save_figure(fig, path)
