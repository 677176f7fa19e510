"""The ``decpomdp`` command line.

Subcommands: ``info``, ``evaluate``, ``simulate``, ``solve``, ``plot`` and
``draw``.  MODEL is a built-in name (``decpomdp info --list``)
or a model file (``.dpomdp``, ``.dpomdp.gz``, ``.ndpomdp``).

Exit status: 0 success; 1 an unexpected error (with a traceback); 2 bad
input (unreadable or malformed model, policy, result or checkpoint file, bad
arguments, a planner that failed at some restart); 3 a missing optional dependency; 130 a solve stopped by Ctrl-C
(SIGINT) or SIGTERM, after writing the best policy so far to ``--out`` and
the state to ``--checkpoint`` (and any command stopped by Ctrl-C before its
work began, with one line on stderr); 141 the reader of the output went away
(``decpomdp info X | head -1``), as for Unix tools stopped by SIGPIPE.
Warnings of the library (a defect of an ``.ndpomdp`` file, a policy file made
for another model) are one line each on stderr.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import signal
import sys
import time
import warnings
from pathlib import Path

from .controllers import FSC, JointPolicy, Mealy, PolicyError, random_policy
from .controllers.periodic import periodic_width
from .controllers.joint import file_notes
from .draw import dbn_dot, draw_dbn, draw_policy, policy_dot
from .em import ACCELERATORS
from .files import atomic_write, check_output, format_bytes, memory_limit
from .inference import METHODS, evaluate, plan, simulate, value_plan
from .inference.clusters import parse_clusters
from .models import registry as models
from .planners import PlannerError
from .plot import check_picture, plot_result
from .runs import watching
from .solver import (RESUME_FREE, TIME_LIMIT_RESTARTS, Checkpointer, Execution, Settings, algorithm_names,
                     describe_restart, load_checkpoint, read_result, solve, write_result)

#: Exit status for bad input (unreadable file, malformed model or policy).
EXIT_INPUT = 2
#: Exit status when an optional dependency is missing (matplotlib, dask).
EXIT_DEPENDENCY = 3
#: Exit status of a solve stopped by Ctrl-C or SIGTERM (best policy kept).
EXIT_INTERRUPTED = 130
#: Exit status when the output's reader went away (128 + SIGPIPE, as a shell reports a Unix tool's).
EXIT_BROKEN_PIPE = 141
#: Seconds after the first Ctrl-C or SIGTERM when a computation still running is cut (see ``_Stop``).
STOP_GRACE = 1.0

EXIT_STATUS_HELP = f"""exit status:
  0    success
  1    unexpected error (a traceback follows)
  {EXIT_INPUT}    bad input: unreadable or malformed model, policy, result or checkpoint file, bad arguments;
       a planner that failed at some restart (the other restarts' best is written to --out)
  {EXIT_DEPENDENCY}    a missing optional dependency (matplotlib: [plot], dask: [distributed])
  {EXIT_INTERRUPTED}  solve stopped by Ctrl-C (SIGINT) or SIGTERM: the best policy so far was written to
       --out and the state to --checkpoint (continue with --resume); any command stopped by Ctrl-C
  {EXIT_BROKEN_PIPE}  the reader of the output went away (decpomdp info X | head -1)"""


def _sizes(values) -> str:
    """Per-agent sizes, one each, with runs written ``3 (x998)`` when there are many agents."""
    if len(values) <= 24:
        return " ".join(map(str, values))
    out, k = [], 0
    while k < len(values):
        j = k
        while j < len(values) and values[j] == values[k]:
            j += 1
        out.append(f"{values[k]} (x{j - k})" if j - k > 2 else " ".join([str(values[k])] * (j - k)))
        k = j
    return " ".join(out)


def _cmd_info(args) -> int:
    if args.list:
        for name in models.names():
            print(f"{name:16s} {models.BUILTINS[name].summary}")
        return 0
    if not args.model:
        print("decpomdp info: MODEL is required (or --list)", file=sys.stderr)
        return EXIT_INPUT
    m = models.get(args.model, args.discount)
    lo, hi = m.reward_range()
    print(f"model:        {m.name}")
    print(f"agents:       {m.n_agents}")
    n = m.n_states
    parts = [f"{v.name}:{v.size}" for v in m.states]
    if len(parts) > 12:
        parts = parts[:8] + [f"... ({len(parts)} variables)"] + parts[-2:]
    print(f"states:       {n if n < 10 ** 15 else f'about 10^{len(str(n)) - 1}'}"
          + (f" ({' x '.join(parts)})" if len(m.states) > 1 else ""))
    print(f"actions:      {_sizes([a.action.size for a in m.agents])}")
    print(f"observations: {_sizes([a.observation.size for a in m.agents])}")
    print(f"discount:     {m.discount:g}")
    print(f"reward range: [{lo:g}, {hi:g}]" + (f" ({len(m.rewards)} factors)" if len(m.rewards) > 1 else ""))
    return 0


def _load_policy(args, model, verb):
    """The policy file of ``evaluate``/``simulate`` and the model to use it on: with a line on
    stderr where it was made for another model, and a note where it says another discount than
    the one used (its own, where the model's is 1 and no --discount is given: a discount of 1
    has no infinite-horizon value)."""
    policy, doc = JointPolicy.load_document(args.policy)
    try:
        policy.bind(model)
    except PolicyError as exc:
        raise PolicyError(f"{args.policy}: does not fit model {model.name}: {exc}") from None
    notes = file_notes(doc, model, args.policy)
    if notes["model"]:
        print(f"decpomdp {args.command}: warning: {notes['model']}", file=sys.stderr)
    recorded = notes["discount"]
    if recorded is not None and args.discount is None:
        if model.discount >= 1.0 and 0.0 < recorded < 1.0:
            print(f"decpomdp {args.command}: note: {verb} with the discount {recorded:g} that {args.policy} "
                  f"records (the model's is {model.discount:g}, which has no infinite-horizon value; pass "
                  "--discount to choose)", file=sys.stderr)
            return policy, model.with_discount(recorded)
        print(f"decpomdp {args.command}: note: {args.policy} says discount {recorded:g}; {verb} with the "
              f"model's discount {model.discount:g} (pass --discount to choose)", file=sys.stderr)
    return policy, model


def _cmd_evaluate(args) -> int:
    m = models.get(args.model, args.discount)
    pol, m = _load_policy(args, m, "evaluating")
    clusters = None if args.clusters is None else parse_clusters(args.clusters)
    print(f"{evaluate(m, pol, method=args.method, clusters=clusters):.12g}")
    how = value_plan(m, pol, args.method, clusters)  # the same plan evaluate used (kept per structure)
    if not how.exact:
        clusters = how.sizes.get("clusters")
        over = f" over {clusters} clusters" if clusters else ""
        print(f"decpomdp evaluate: note: approximate value (the {how.name} engine{over}; {how.reason})"
              + ("" if args.episodes else "; --episodes N adds a Monte Carlo estimate"), file=sys.stderr)
    if args.episodes:
        r = simulate(m, pol, episodes=args.episodes, seed=args.seed)
        print(f"simulated {r.describe()[:-1]}, seed {args.seed})")
    return 0


def _cmd_simulate(args) -> int:
    m = models.get(args.model, args.discount)
    pol, m = _load_policy(args, m, "simulating")
    r = simulate(m, pol, episodes=args.episodes, horizon=args.horizon, seed=args.seed)
    print(f"mean {r.describe()}")
    return 0


def _nodes(text: str):
    """``--nodes 3`` (every agent) or ``--nodes 2,3`` (per agent)."""
    parts = [int(p) for p in text.split(",")]
    if any(p < 1 for p in parts):
        raise argparse.ArgumentTypeError(f"controller sizes must be >= 1, got {text}")
    return parts[0] if len(parts) == 1 else tuple(parts)


#: A plain progress line at least this often (seconds), whatever ``--every`` says.
PROGRESS_SECONDS = 5.0


def _phases(history) -> str:
    """``em 31, polish 1, sweep 2``: the records of each phase, in the order they came."""
    counts: dict = {}
    for r in history:
        counts[r.phase] = counts.get(r.phase, 0) + 1
    return ", ".join(f"{phase} {n}" for phase, n in counts.items())


class _Progress:
    """A solve's progress: a tqdm bar on a terminal, plain lines otherwise, or none.

    ``mode`` is ``"bar"``, ``"lines"``, ``"none"`` (the header, the plan and
    the summary without any progress) or ``"quiet"`` (nothing at all).

    Each restart announces its planner and start when its first record comes,
    and ends with a line of its value, its phases (records per phase) and why
    it stopped.  Plain lines go to stdout, one every ``every`` records of a
    restart, one where the phase changes and one at least every
    :data:`PROGRESS_SECONDS`::

        restart 1 starts: periodic, a periodic controller of 3 layers of 2 nodes from an MBDP search, then ...
        restart 1 iteration 1 (em): value 25.24711474 likelihood 0.7212512921 best 31.4960629921
        restart 1: value 30.30587025 after 42 E-steps; records mbdp 1, em 40, sweep 1 (periodic, tolerance)

    ``iteration`` is the record's index in the restart's history (the result
    file's), its phase in parentheses.  The bar counts restarts and shows no
    estimate of the time left: restarts of different planners take very
    different times.
    """

    def __init__(self, mode: str, restarts: int | None, every: int, done: int = 0, name: str = "", describe=None,
                 seconds: float | None = None, clock=time.perf_counter):
        self.mode, self.every = mode, every
        self.seconds = PROGRESS_SECONDS if seconds is None else seconds
        self.describe, self.clock = describe, clock
        self.best = float("-inf")
        self.last = None
        self.last_printed = None
        self.bar = None
        self._shown = 0.0
        self._line_at = clock()
        self._phase: dict = {}
        if mode == "bar":
            from tqdm import tqdm

            form = ("{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} restarts [{elapsed}{postfix}]"
                    if restarts is not None else "{desc}: {n_fmt} restarts [{elapsed}{postfix}]")
            self.bar = tqdm(total=restarts, initial=done, desc=name, unit="restart", file=sys.stderr,
                            dynamic_ncols=True, bar_format=form)

    def status(self, k, record) -> str:
        return (f"restart {k} iteration {record.iteration} ({record.phase}): value {record.value:.10g} "
                f"likelihood {record.likelihood:.10g} best {self.best:.12g}")

    def say(self, message: str) -> None:
        if self.mode == "quiet":
            return
        if self.bar is not None:
            self.bar.write(message, file=sys.stdout)
        else:
            print(message, flush=True)

    def progress_line(self, message: str) -> None:
        """A line about the restarts' progress: left out with ``--progress none``, unlike the summary."""
        if self.mode != "none":
            self.say(message)

    def record(self, k, record) -> None:
        if k not in self._phase and self.describe is not None:
            start = self.describe(k)
            self.progress_line(f"restart {k} starts: {start.name}, {start.text}")
        changed = self._phase.get(k) != record.phase
        self._phase[k] = record.phase
        self.best = max(self.best, record.value)
        self.last = (k, record)
        now = self.clock()
        if self.mode == "lines":
            due = self.every and record.iteration % self.every == 0
            if due or changed or now - self._line_at >= self.seconds:
                print(self.status(k, record), flush=True)
                self.last_printed = self.last
                self._line_at = now
        elif self.bar is not None:
            if now - self._shown >= 0.1:
                self._shown = now
                self.bar.set_postfix_str(self.short(k, record), refresh=True)

    def short(self, k, record) -> str:
        return (f"restart {k} it {record.iteration} {record.phase} value {record.value:.7g} "
                f"lik {record.likelihood:.7g} best {self.best:.8g}")

    def restart_done(self, k, run) -> None:
        self.best = max(self.best, run.value)
        if self.bar is not None:
            if self.last is not None:
                self.bar.set_postfix_str(self.short(*self.last), refresh=False)
            self.bar.update(1)
        self.progress_line(f"restart {k}: value {run.value:.10g} after {run.e_steps} E-steps; records {_phases(run.history)} "
                 f"({run.planner}, {run.stopped})")

    def close(self, interrupted: bool) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        # The last record may not have had its line: show it, so the last
        # "best" printed is the best of the policy written.
        if interrupted and self.mode == "lines" and self.last is not None and self.last_printed is not self.last:
            print(self.status(*self.last), flush=True)


def _kind(c) -> str:
    """A controller's kind in words: Moore, periodic Moore (layers x width), Mealy, ..."""
    if isinstance(c, Mealy):
        return "Mealy"
    if isinstance(c, FSC):
        width = periodic_width(c)
        return f"periodic Moore ({c.size // width} layers x {width})" if width else "Moore"
    return type(c).__name__


def _summary(result, model, settings) -> list:
    """The lines saying where the best policy came from, what it is and why its sizes are what they are."""
    best = result.best
    start = describe_restart(model, settings, best.restart, best.planner)
    kinds = sorted({_kind(c) for c in best.policy.controllers})
    sizes = [c.size for c in best.policy.controllers]
    asked = [settings.nodes] * model.n_agents if isinstance(settings.nodes, int) else list(settings.nodes)
    what = (f"{' and '.join(kinds)} controllers, " + (f"{sizes[0]} node{'s' if sizes[0] != 1 else ''} each"
                                                      if len(set(sizes)) == 1 else f"nodes {_sizes(sizes)}"))
    lines = [f"best policy: restart {best.restart}, {start.name}: {start.text}",
             f"  its controllers: {what}"]
    if sizes != asked:
        why = start.sizes or f"the planner {start.name!r} made them so"
        lines[-1] += f"; not the {asked[0] if len(set(asked)) == 1 else _sizes(asked)} nodes asked: {why}"
    tied = [c for c in best.policy.ties if len(c) > 1]
    if tied:
        lines.append("  tied: " + "; ".join(f"agents {', '.join(model.agents[i].name for i in c)} share one controller" for c in tied))
    return lines


def _bounds_line(result) -> str | None:
    """The solve's upper bounds in one line (None where none were asked for): each bound computed,
    how far the optimum may lie above the value, which bounds the work limit made looser and why
    any bound is missing::

        upper bounds: mdp 200, qmdp 178, fib 84.21052647 (the optimum lies at most 90.9778749 above this value)
    """
    b = result.bounds
    if b is None:
        return None
    shown = [f"{name} {b.values[name]:.10g}" for name in ("mdp", "qmdp", "fib") if name in b.values]
    notes = []
    if b.best is not None:
        notes.append(f"the optimum lies at most {b.gap(result.value):.10g} above this value"
                     if result.exact else f"the optimum lies at most about {b.gap(result.value):.10g} above this "
                                          "approximate value")
    by_reason: dict = {}
    for name, reason in b.missing.items():  # one note per reason: often all three share it
        by_reason.setdefault(reason, []).append(name)
    notes += [f"{name}: {note}" for name, note in b.notes.items()]  # stopped at the work limit: looser
    notes += [f"{', '.join(names)}: not computed, {reason}" for reason, names in by_reason.items()]
    return f"upper bounds: {', '.join(shown) if shown else 'none'} ({'; '.join(notes)})"


class _Stop:
    """SIGINT and SIGTERM during a solve.

    The first signal asks EM to stop after the iteration in progress (every
    finished iteration is kept: the run's state is committed before it is
    reported), or, where that iteration is still running :data:`STOP_GRACE`
    seconds later (one long E-step, a Monte Carlo estimate), at the next
    step of its computation (:func:`decpomdp.runs.poll`; the iteration is
    dropped); a second one interrupts at once (the last finished iteration
    is kept); later ones are ignored while the results are written, so the
    policy file is always complete.
    """

    def __init__(self):
        self.count = 0
        self.name = None
        self.when = None
        self.armed = True
        self.raised = False
        self.previous = {}

    def handler(self, signum, frame):
        self.count += 1
        if self.count == 1:
            self.name = signal.Signals(signum).name
            self.when = time.monotonic()
            # os.write, not print: a handler may run while print holds stderr's buffer.
            os.write(2, f"\n{self.name}: stopping after the current iteration and keeping the best policy "
                        f"(send it again to stop at once)\n".encode())
        elif self.count == 2 and self.armed and not self.raised:
            self.raised = True
            raise KeyboardInterrupt

    def check(self) -> None:
        """In EM's callback: turn a pending stop request into an interrupt of the run."""
        if self.count and self.armed and not self.raised:
            self.raised = True
            raise KeyboardInterrupt

    def requested(self) -> bool:
        """For :func:`decpomdp.runs.watching`: a stop asked for :data:`STOP_GRACE` seconds ago and not
        yet honoured (an iteration that ends sooner stops at its end, through :meth:`check`)."""
        if self.count and self.armed and not self.raised and time.monotonic() - self.when >= STOP_GRACE:
            self.raised = True
            return True
        return False

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, self.handler)

    def restore(self) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def _progress_mode(args) -> str:
    if args.quiet:
        return "quiet"
    mode = args.progress
    if mode in ("auto", "bar"):
        has_tqdm = importlib.util.find_spec("tqdm") is not None
    if mode == "auto":
        if not has_tqdm:
            return "lines"
        return "bar" if sys.stderr.isatty() else "lines"
    if mode == "bar":
        if not has_tqdm:
            print("decpomdp solve: tqdm is not installed (pip install 'decpomdp[progress]'); plain lines instead",
                  file=sys.stderr)
            return "lines"
    return mode


class _Guarded:
    """Standard output during a solve: the first failure to write (a closed pipe, a full disk) is
    kept and later writes are dropped, so that no progress line can cost the finished result."""

    def __init__(self, stream):
        self.stream, self.error = stream, None

    def write(self, text):
        if self.error is None:
            try:
                return self.stream.write(text)
            except OSError as exc:
                self.error = exc
        return len(text)

    def flush(self) -> None:
        if self.error is None:
            try:
                self.stream.flush()
            except OSError as exc:
                self.error = exc

    def __getattr__(self, name):
        return getattr(self.stream, name)


def _cmd_solve(args) -> int:
    stop = _Stop()
    stop.install()
    guarded = sys.stdout = _Guarded(sys.stdout)
    try:
        with watching(stop=stop.requested):  # the first signal reaches into a long E-step
            status = _solve(args, stop)
    except KeyboardInterrupt:
        print("decpomdp solve: interrupted before any policy was evaluated; nothing written", file=sys.stderr)
        status = EXIT_INTERRUPTED
    finally:
        sys.stdout = guarded.stream
        stop.restore()
    if guarded.error is None or status != 0:
        return status
    _discard_stdout()  # what is still buffered would fail again at exit
    if isinstance(guarded.error, BrokenPipeError):
        return EXIT_BROKEN_PIPE
    print(f"decpomdp solve: error: standard output: {guarded.error.strerror or guarded.error} (what was solved is "
          + (f"in {args.out})" if args.out is not None else "lost: no --out)"), file=sys.stderr)
    return EXIT_INPUT


def _model_meta(spec: str) -> dict:
    """What a checkpoint keeps of the MODEL argument: as given, and a file's absolute path (for a
    resume from another directory)."""
    meta = {"model": spec}
    if Path(spec).is_file():
        meta["model_file"] = str(Path(spec).resolve())
    return meta


def _checkpoint_model(ck):
    """The model a checkpoint names: its MODEL argument, or where that was a file that is not
    found from here, the file by its absolute path."""
    spec, absolute = ck.meta.get("model"), ck.meta.get("model_file")
    if isinstance(absolute, str) and isinstance(spec, str) and not Path(spec).exists() and Path(absolute).is_file():
        return absolute
    return spec if isinstance(spec, str) else None


def _solve(args, stop) -> int:
    # Every Settings field is an option of the same name (--max-iter for max_iter).
    given = {k: getattr(args, k) for k in Settings.fields() if getattr(args, k) is not None}
    if "clusters" in given:
        given["clusters"] = parse_clusters(given["clusters"])
    ck = None
    if args.resume is not None:
        ck = load_checkpoint(args.resume)
        saved = ck.settings.to_dict()
        spec = args.model or _checkpoint_model(ck)
        if not spec:
            print("decpomdp solve: MODEL is required (the checkpoint does not name it)", file=sys.stderr)
            return EXIT_INPUT
        clash = [f"--{k.replace('_', '-')} {getattr(args, k)} (checkpoint: {saved[k]})" for k, v in given.items()
                 if k not in RESUME_FREE and Settings(**{k: v}).to_dict()[k] != saved[k]]
        if clash:
            print(f"decpomdp solve: {args.resume} was made with other settings: {', '.join(clash)}", file=sys.stderr)
            return EXIT_INPUT
        # What decides nothing the restarts compute (the final estimate's episodes) may change.
        settings = ck.settings.replace(**{k: v for k, v in given.items() if k in RESUME_FREE})
    else:
        spec = args.model
        if not spec:
            print("decpomdp solve: MODEL is required (or --resume CHECKPOINT)", file=sys.stderr)
            return EXIT_INPUT
        settings = Settings.build(args.time_limit, **given)  # a time limit alone: restarts until then
    # Fail now, not after hours of solving: where results go, and how often progress is shown.
    ck_path = args.checkpoint if args.checkpoint is not None else args.resume
    if args.every < 0:
        raise ValueError(f"--every must be >= 0 (0: no progress lines), got {args.every}")
    # Nothing the command reads may be written over (a checkpoint continues into its own file).
    if args.out is not None and ck_path is not None and Path(args.out).resolve() == Path(ck_path).resolve():
        which = "--checkpoint" if args.checkpoint is not None else "--resume (where checkpoints continue)"
        raise ValueError(f"--out {args.out} and {which} {ck_path} name the same file: the result would overwrite "
                         "the checkpoint; give them different names")
    model_file = [spec] if Path(spec).exists() else []
    if args.out is not None:
        check_output(args.out, "--out", model_file + [args.resume])
    if ck_path is not None:
        check_output(ck_path, "--checkpoint", model_file)
    model = models.get(spec, settings.discount)
    settings = settings.resolved(model)
    # The plan depends only on the policy's structure: any start shows it (and the
    # solve reuses it); an engine that cannot be built is refused here, before the work.
    solve_plan = plan(model, random_policy(model, settings.nodes, seed=0), settings.method, settings.clusters)
    mode = _progress_mode(args)
    # Restarts not given, a time limit: as many restarts as the time allows (TIME_LIMIT_RESTARTS at most).
    until_limit = args.time_limit is not None and settings.restarts == TIME_LIMIT_RESTARTS and (
        args.restarts is None)
    progress = _Progress(mode, None if until_limit else settings.restarts, args.every,
                         done=len(ck.finished) if ck else 0, name=model.name,
                         describe=lambda k: describe_restart(model, settings, k))
    where = [f"{args.workers} workers"] if args.workers > 1 else []
    where += [f"Dask scheduler {args.scheduler}"] if args.scheduler else []
    restarts = (f"restarts until the time limit ({args.time_limit:g} s)" if until_limit else
                f"{settings.restarts} restarts" + (f" or the time limit ({args.time_limit:g} s)"
                                                   if args.time_limit is not None else ""))
    nodes = settings.nodes if isinstance(settings.nodes, int) else _sizes(list(settings.nodes))
    progress.say(f"solving {model.name}: {model.n_agents} agents, {model.n_states} states, "
                 f"{nodes} nodes, {restarts}, seed {settings.seed}, algorithm {settings.algorithm}, "
                 f"discount {model.discount:g}" + (f" ({', '.join(where)})" if where else ""))
    if mode != "quiet":
        for line in solve_plan.lines():
            progress.say(line)
    if ck is not None:
        progress.say(f"resuming {args.resume}: {len(ck.finished)} restarts finished, "
                     f"{len(ck.partial)} in progress, {ck.elapsed:.1f} s so far")
    writer = None
    if ck_path is not None:
        every = args.checkpoint_every if args.checkpoint_every is not None else (
            ck.every if ck is not None else Checkpointer(ck_path).every)
        writer = Checkpointer(ck_path, every, meta=_model_meta(spec))

    def on_record(k, record, policy):
        progress.record(k, record)
        stop.check()
        return False

    failure = None
    try:
        result = solve(model, settings, callback=on_record, workers=args.workers, scheduler=args.scheduler,
                       checkpoint=writer, resume=ck, on_restart=progress.restart_done, time_limit=args.time_limit)
    except ImportError as exc:
        progress.close(False)
        print(f"decpomdp solve: error: {exc}", file=sys.stderr)
        return EXIT_DEPENDENCY
    except PlannerError as exc:
        if exc.result is None:
            raise
        failure, result = exc, exc.result
    # From here on a signal is only counted: the results are written whole.
    stop.armed = False
    interrupted = result.interrupted or stop.count > 0
    if args.out is not None:  # first: nothing printed below can cost the result
        write_result(args.out, result, model, spec, settings)
    progress.close(interrupted)
    if failure is not None:
        print(f"decpomdp solve: error: {failure}", file=sys.stderr)
        print(f"decpomdp solve: the best of the restarts that ran has value {result.value!r}"
              + (f", written to {args.out}" if args.out else "") + (f"; the finished restarts are in {ck_path}"
              if ck_path else ""), file=sys.stderr)
        return EXIT_INPUT
    if interrupted:
        best = result.best
        what = "best policy so far" if result.interrupted else "solve had finished; best policy"
        print(f"decpomdp solve: interrupted by {stop.name or 'KeyboardInterrupt'}: {what} has value "
              f"{result.value!r} (restart {best.restart}, {len(result.runs)} of {settings.restarts} restarts "
              f"with results)" + (f", written to {args.out}" if args.out else ", not written (no --out)")
              + (f"; state saved to {ck_path} (continue with --resume {ck_path})" if ck_path else ""),
              file=sys.stderr)
        return EXIT_INTERRUPTED
    for line in _summary(result, model, settings):
        progress.say(line)
    if args.time_limit is not None:
        ran = len(result.runs)
        progress.say(f"{ran} restart{'s' if ran != 1 else ''} ran until the time limit ({args.time_limit:g} s)"
                     if until_limit else f"{ran} of the {settings.restarts} restarts ran within the time limit "
                     f"({args.time_limit:g} s)")
    progress.say(f"best value {result.value:.10g}" + ("" if result.exact else " (approximate: the factored engine)")
                 + (f", policy written to {args.out}" if args.out else ""))
    line = _bounds_line(result)
    if line is not None:
        progress.say(line)
    if result.estimate is not None:
        e = result.estimate
        progress.say(f"simulated value {e.describe()[:-1]}, seed {settings.seed})")
    return 0


def _size(args):
    return (args.width, args.height)


def _cmd_plot(args) -> int:
    check_output(args.out, "-o", [args.result])
    check_picture(_size(args), args.dpi)
    doc = read_result(args.result)
    try:
        plot_result(doc, args.out, size=_size(args), dpi=args.dpi, title=args.title)
    except ImportError as exc:
        print(f"decpomdp plot: error: needs matplotlib (pip install 'decpomdp[plot]'): {exc}", file=sys.stderr)
        return EXIT_DEPENDENCY
    print(f"figure written to {args.out}")
    return 0


def _is_policy_file(target: str) -> bool:
    path = Path(target)
    if not path.is_file():
        return False
    if path.suffix.lower() == ".json":
        return True
    with open(path, "rb") as fh:
        return fh.read(64).lstrip().startswith(b"{")


def _cmd_draw(args) -> int:
    if args.out != "-":
        check_output(args.out, "-o", [args.target])
    if args.width is not None or args.height is not None or args.dpi != 100:
        check_picture((1 if args.width is None else args.width, 1 if args.height is None else args.height), args.dpi)
    fmt = args.format or (Path(args.out).suffix.lower().lstrip(".") if args.out != "-" else "dot")
    if fmt == "gv":
        fmt = "dot"
    if _is_policy_file(args.target):
        policy, doc = JointPolicy.load_document(args.target)
        model = None
        if args.model:
            model = models.get(args.model)
        else:
            spec = doc.get("model")
            try:
                # Only for labels: a result file names its model; never fail over it.
                model = models.get(spec) if isinstance(spec, str) else None
            except (ValueError, KeyError, OSError):
                model = None
        if model is not None:
            try:
                policy.bind(model)
            except ValueError:
                model = None
        if fmt == "dot":
            return _write_text(args.out, policy_dot(policy, model, args.threshold))
        size = _size(args) if args.width and args.height else None
        kwargs = dict(model=model, threshold=args.threshold, size=size, dpi=args.dpi)
        render = lambda: draw_policy(policy, args.out, **kwargs)  # noqa: E731
    else:
        model = models.get(args.target)
        if fmt == "dot":
            return _write_text(args.out, dbn_dot(model))
        size = _size(args) if args.width and args.height else None
        render = lambda: draw_dbn(model, args.out, size=size, dpi=args.dpi)  # noqa: E731
    try:
        render()
    except ImportError as exc:
        print(f"decpomdp draw: error: needs matplotlib (pip install 'decpomdp[plot]'), or write DOT with "
              f"-o FILE.dot: {exc}", file=sys.stderr)
        return EXIT_DEPENDENCY
    print(f"figure written to {args.out}")
    return 0


def _write_text(out: str, text: str) -> int:
    if out == "-":
        sys.stdout.write(text)
    else:
        atomic_write(out, text, "-o")
    return 0


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Help whose lines break between words only, never inside a name such as ``best-response``."""

    def _split_lines(self, text, width):
        import textwrap

        return textwrap.wrap(self._whitespace_matcher.sub(" ", text).strip(), width, break_on_hyphens=False)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="decpomdp", description="DEC-POMDP planning as probabilistic inference",
                                     formatter_class=_HelpFormatter, epilog=EXIT_STATUS_HELP)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="describe a model")
    p.add_argument("model", nargs="?", help="built-in name or model file")
    p.add_argument("--discount", type=float, default=None, help="override the discount")
    p.add_argument("--list", action="store_true", help="list the built-in models")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("evaluate", help="value of a policy (exact, or the factored engine's approximation where the "
                                        "model is too large)")
    p.add_argument("model", help="built-in name or model file")
    p.add_argument("policy", help="policy JSON (decpomdp-fsc/1)")
    p.add_argument("--discount", type=float, default=None, help="override the discount")
    p.add_argument("--method", choices=METHODS, default="auto", help="the engine (default auto: the plan's choice)")
    p.add_argument("--clusters", default=None, metavar="SPEC",
                   help="the factored engine's clusters: 'h1,1;h2,2;h3' (';' between clusters, ',' between state "
                        "variables, node variables or agents), 'joint' or 'default'")
    p.add_argument("--episodes", type=int, default=0,
                   help="also a Monte Carlo estimate over this many episodes, printed on a second line (default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo estimate (default 0)")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("simulate", help="Monte Carlo value of a policy")
    p.add_argument("model")
    p.add_argument("policy")
    p.add_argument("--discount", type=float, default=None)
    p.add_argument("--episodes", type=int, default=10000, help="episodes, at least 1 (default 10000)")
    p.add_argument("--horizon", type=int, default=None,
                   help="steps per episode, at least 1 (default: until discount^H < 1e-4; required for discount 1)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_cmd_simulate)

    default = Settings.default
    p = sub.add_parser(
        "solve", help="plan controllers: restarts of EM, the pipeline or any planner; keep the best",
        formatter_class=_HelpFormatter,
        description="Plan finite-state controllers with restarts of the algorithm's planners (default: the "
                    "pipeline, EM of Kumar & Zilberstein 2010 among its starts); keep the best.",
        epilog="""progress:
  On a terminal (and with tqdm installed) a progress bar on stderr shows the restart, iteration,
  value, likelihood and best value so far; otherwise a plain line on stdout every --every
  iterations and one per finished restart.  --quiet prints nothing but errors.

interruption:
  The first Ctrl-C or SIGTERM stops EM after the iteration in progress (within about a second
  inside one long E-step), a second one at once;
  either way the best policy so far (the exact value printed on stderr) is written to --out,
  the state to --checkpoint, and the exit status is 130.  With --checkpoint FILE the state is
  also saved every --checkpoint-every iterations and after each restart (replaced atomically);
  --resume FILE continues it to exactly the policy an uninterrupted run gives.

""" + EXIT_STATUS_HELP)
    p.add_argument("model", nargs="?", help="built-in name or model file (optional with --resume)")
    # Defaults live in Settings; None here means "not given" (and, with --resume, the checkpoint's).
    p.add_argument("--nodes", type=_nodes, default=None,
                   help=f"controller nodes per agent, or per agent as 2,3 (default {default('nodes')})")
    p.add_argument("--restarts", type=int, default=None, help=f"random restarts (default {default('restarts')})")
    p.add_argument("--seed", type=int, default=None, help=f"seed of the restarts (default {default('seed')})")
    p.add_argument("--discount", type=float, default=None, help="override the model's discount")
    p.add_argument("--max-iter", type=int, default=None,
                   help=f"E-steps per restart, less one: plain EM's iterations (default {default('max_iter')})")
    p.add_argument("--tol", type=float, default=None,
                   help=f"relative likelihood change that stops a run (default {default('tol'):g}; negative: never)")
    p.add_argument("--floor", type=float, default=None,
                   help="probability floor for controller tables, in [0, 1) (default 0: off)")
    p.add_argument("--algorithm", choices=algorithm_names(), default=None, metavar="NAME",
                   help=f"what runs the restarts (default {default('algorithm')}): pipeline (restarts take turns "
                        "among EM with sweeps or best responses, periodic MBDP, Mealy and open-loop starts), em (EM alone, the "
                        "paper's), improve (EM, then improvement sweeps), or any planner by name: "
                        f"{', '.join(n for n in algorithm_names() if n not in ('pipeline', 'em', 'improve'))} "
                        "(and those installed under the decpomdp.planners entry points)")
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                   help="stop the whole solve after SECONDS with the best policy so far (exit status 0); "
                        "without --restarts, restarts go on until then")
    p.add_argument("--accelerate", choices=list(ACCELERATORS), default=None,
                   help=f"accelerate the EM map (default {default('accelerate')}; none: the paper's plain EM)")
    p.add_argument("--method", choices=METHODS, default=None,
                   help=f"the engine computing E-steps (default {default('method')}: the plan's choice, printed "
                        "before the solve)")
    p.add_argument("--clusters", default=None, metavar="SPEC",
                   help="the factored engine's clusters, where it is chosen: 'h1,1;h2,2;h3' (';' between "
                        "clusters, ',' between state variables, node variables or agents), 'joint' or 'default' "
                        "(one per state variable with the nodes of the agents acting on it)")
    p.add_argument("--episodes", type=int, default=None,
                   help=f"Monte Carlo episodes estimating the best policy's value where it is approximate "
                        f"(default {default('episodes')}; 0: none)")
    p.add_argument("--bounds", action=argparse.BooleanOptionalAction, default=None,
                   help="compute upper bounds on the optimum (MDP, QMDP, fast informed bound) after the restarts, "
                        "printed after the best value and written to --out (default: yes; they are left out, with "
                        "the reason, where the flat joint model does not fit or takes too long)")
    p.add_argument("--out", help="write the best policy (decpomdp-fsc/1 JSON with value, likelihood, history, "
                                 "bounds, and every restart's history under \"runs\")")
    p.add_argument("--every", type=int, default=100, help="plain progress line every K iterations (0: never; "
                                                          "default 100)")
    p.add_argument("--progress", choices=["auto", "bar", "lines", "none"], default="auto",
                   help="progress display (default auto: a bar on a terminal, lines otherwise; "
                   "none: the plan and the summary only)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument("--checkpoint", metavar="FILE", help="save the solve's state to FILE (atomically)")
    p.add_argument("--checkpoint-every", type=int, default=None, metavar="K",
                   help=f"iterations between checkpoints (default {Execution.checkpoint_every}; with --workers the "
                        "checkpoint is written as restarts finish)")
    p.add_argument("--resume", metavar="FILE", help="continue the checkpointed solve in FILE (its settings are "
                                                     "used; checkpointing continues to FILE unless --checkpoint)")
    p.add_argument("--workers", type=int, default=1, help="run restarts on K local processes (default 1: here, "
                                                          "sequentially); the result does not depend on K")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run restarts on the Dask distributed cluster at "
                                                          "ADDRESS (needs decpomdp[distributed])")
    p.set_defaults(func=_cmd_solve)

    p = sub.add_parser("plot", help="plot a solve result: value and likelihood against iteration and time")
    p.add_argument("result", help="result JSON written by decpomdp solve --out")
    p.add_argument("-o", "--out", required=True, help="picture file (PNG, PDF, SVG... by extension)")
    p.add_argument("--width", type=int, default=1000, help="pixels (default 1000)")
    p.add_argument("--height", type=int, default=700, help="pixels (default 700)")
    p.add_argument("--dpi", type=int, default=100, help="resolution (default 100)")
    p.add_argument("--title", default=None, help="figure title (default: model and best value)")
    p.set_defaults(func=_cmd_plot)

    p = sub.add_parser("draw", help="draw a model's two-slice DBN or a policy's controllers (picture or DOT)")
    p.add_argument("target", help="built-in model name or model file (the DBN), or a policy JSON (controllers)")
    p.add_argument("-o", "--out", required=True, help="output file (.png, .pdf, .svg, or .dot; - for DOT on stdout)")
    p.add_argument("--format", choices=["png", "pdf", "svg", "dot"], default=None,
                   help="output format (default: from the extension of --out)")
    p.add_argument("--model", default=None, help="model of a policy, for action and observation names "
                                                 "(default: the result file's \"model\")")
    p.add_argument("--threshold", type=float, default=0.01,
                   help="leave out actions and edges below this probability (default 0.01)")
    p.add_argument("--width", type=int, default=None, help="pixels (default, with --height: as large as the "
                                                           "picture's layout needs)")
    p.add_argument("--height", type=int, default=None, help="pixels (with --width; the fonts shrink where the "
                                                            "layout does not fit)")
    p.add_argument("--dpi", type=int, default=100, help="resolution (default 100)")
    p.set_defaults(func=_cmd_draw)

    return parser


def _plain_warnings(command, fallback):
    """``warnings.showwarning`` for the command line: the library's warnings as one line
    (no Python source line), others as Python shows them."""
    def show(message, category, filename, lineno, file=None, line=None):
        if category.__module__.split(".")[0] == "decpomdp":
            print(f"decpomdp {command}: warning: {message}", file=sys.stderr if file is None else file)
        else:
            fallback(message, category, filename, lineno, file, line)
    return show


def _discard_stdout() -> None:
    """After a broken pipe: send what is left of stdout to the null device, so that
    flushing it at exit does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass  # not a real file descriptor (captured output): nothing to protect


def _out_of_memory(exc) -> str:
    """What to do when the system refused memory that no estimate refused first."""
    try:
        bound, source = memory_limit()
    except ValueError:
        bound, source = None, "an unreadable DECPOMDP_MEMORY_LIMIT"
    limit = "no limit" if bound is None else f"{format_bytes(bound)}, {source}"
    return (f"out of memory{f' ({exc})' if str(exc) else ''}: the system has less memory free than the memory limit "
            f"lets the estimates use ({limit}); set DECPOMDP_MEMORY_LIMIT to what is free (e.g. 2G) and every "
            "estimated allocation is refused at once, with its size; if that limit is already below what is free, "
            "this allocation had no estimate: please report it")


def main(argv=None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("decpomdp: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    with warnings.catch_warnings():
        warnings.showwarning = _plain_warnings(args.command, warnings.showwarning)
        try:
            status = int(args.func(args) or 0)
            sys.stdout.flush()  # a closed pipe shows here, not at exit
            return status
        except BrokenPipeError:
            _discard_stdout()
            return EXIT_BROKEN_PIPE
        except KeyboardInterrupt:
            print(f"decpomdp {args.command}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except MemoryError as exc:
            print(f"decpomdp {args.command}: error: {_out_of_memory(exc)}", file=sys.stderr)
            return EXIT_INPUT
        except (ValueError, KeyError, FileNotFoundError, OSError) as exc:
            message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            print(f"decpomdp {args.command}: error: {message}", file=sys.stderr)
            return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
