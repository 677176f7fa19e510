"""Fuzzing the commands: built-in specs, option values, output paths and special files.

Each case is one command line (``info``, ``evaluate``, ``simulate``, ``solve``, ``plot`` or
``draw``) drawn by hypothesis: a built-in spec with a hostile size (``meeting:1000``,
``dectiger:-1``, ``firefighting:10**18``), hostile option values, an output path that is empty,
a directory, a FIFO, a stand-in device, a symbolic link (to an input, in a loop, dangling) or
the input itself, and inputs that are FIFOs (fed, endless or without a writer), directories,
links or empty files.  It runs in a fresh directory of a child process under an address-space
limit (4 GiB) with ``DECPOMDP_MEMORY_LIMIT=1G``, and:

* the command exits with 0 or 2 (argparse's own refusals are 2), never a traceback, and a
  refusal prints an error;
* nothing it reads is changed: the model, policy and result files keep their bytes, FIFOs
  stay FIFOs, links stay links (to the same target), directories stay directories;
* what it writes is a regular file, and a written result or policy is strict JSON;
* no case reaches a ``MemoryError`` ("out of memory") or takes more than 10 seconds.

The suite runs 150 cases; ``python tests/fuzz_inputs.py --kind commands --cases 2000``
runs the long version and prints the counts.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import stat
import tempfile
import threading
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, seed as fixed_seed, settings
from hypothesis import strategies as st

import fuzzing

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

#: The child's address-space limit and the memory limit its estimates use.
#: Seconds one case may take (a FIFO without a writer is waited for FIFO_WAIT).
CASE_SECONDS = 10.0
FIFO_WAIT = 0.2
#: Cases in the suite's run.
SUITE_CASES = 150

#: Sizes of built-in specs: small ones, malformed ones and ones no family builds within the limit.
SIZES = ["-1", "0", "1", "2", "3", "x", "", "2.0", " 2", "1000000000", str(10**18), "1e3"]
NAMES = ["dectiger", "meeting", "firefighting", "sensors-chain", "sensors-grid", "sensors-random",
         "random-ndpomdp", "recycling-team", "random-coupled", "broadcast", "recycling", "sensors-5P", "nosuchmodel"]
VALUES = ["-1", "0", "1", "2", "nan", "inf", "1e309", "abc", "", "2.5", str(10**20), "1,2", "0.9", "1e-400"]
OUTPUTS = ["new", "empty", "directory", "fifo", "device", "link to input", "link to new", "loop", "dangling",
           "missing directory", "input", "hard link to input", "existing"]
INPUTS = ["regular", "regular", "regular", "fed fifo", "endless fifo", "silent fifo", "directory", "empty", "missing",
          "loop", "link"]

#: Options per command, with values that keep a valid run short.
OPTIONS = {
    "info": {"--discount": ["0.9", "0.5", "1", "0", "1.5"]},
    "evaluate": {"--discount": ["0.9", "0.5", "1"], "--method": ["auto", "dense", "series", "factored", "typo"],
                 "--episodes": ["0", "1", "10", "1000000000000"], "--seed": ["0", "3", "-1"],
                 "--clusters": ["joint", "default", "s", "x,y"]},
    "simulate": {"--episodes": ["1", "2", "50", "1000000000000"], "--horizon": ["1", "5", "0", "-3"],
                 "--seed": ["0", "-1", "7"], "--discount": ["0.9", "1"]},
    "solve": {"--nodes": ["1", "2", "1,2", "0", "100000"], "--restarts": ["1", "2", "1000000000000"],
              "--max-iter": ["0", "1", "3"], "--seed": ["0", "-3"], "--tol": ["-1", "1e-8"],
              "--method": ["auto", "series", "dense"], "--time-limit": ["0.5", "2", "0", "-1", "nan"],
              "--episodes": ["0", "1", "1000000000000"], "--every": ["0", "1"], "--algorithm": ["em", "pipeline"],
              "--clusters": ["joint", "default"]},
    "plot": {"--width": ["300", "0", "-5"], "--height": ["200", "1"], "--dpi": ["50", "0"], "--title": ["t", ""]},
    "draw": {"--format": ["dot", "png", "svg"], "--threshold": ["0.01", "0", "1", "-1", "nan"],
             "--width": ["300", "0"], "--height": ["200"]},
}


# -- the working directory of one case -----------------------------------------------------------------
class Workspace:
    """A fresh directory with a model, a policy and a result file, and the special files a case asks for."""

    def __init__(self, root: Path, template: Path):
        self.root = root
        for name in ("model.dpomdp", "policy.json", "result.json"):
            shutil.copy(template / name, root / name)
        self.writers: list = []
        self.fifos: list = []

    def fifo(self, name: str, content: bytes | None, endless: bool = False) -> Path:
        path = self.root / name
        os.mkfifo(path)
        self.fifos.append(path)
        if content is None and not endless:
            return path  # nobody writes

        def write():
            try:
                with open(path, "wb") as fh:
                    if endless:
                        chunk = b"1 " * 2**19
                        while True:
                            fh.write(chunk)
                    fh.write(content)
            except OSError:
                pass

        thread = threading.Thread(target=write, daemon=True)
        thread.start()
        self.writers.append(thread)
        return path

    def input(self, kind: str, name: str) -> Path:
        """The input ``name`` (a file of the workspace) as ``kind`` asks: itself or a stand-in."""
        real = self.root / name
        path = self.root / f"in-{kind.replace(' ', '-')}-{name}"
        if kind == "regular":
            return real
        if kind == "fed fifo":
            return self.fifo(path.name, real.read_bytes())
        if kind == "endless fifo":
            return self.fifo(path.name, None, endless=True)
        if kind == "silent fifo":
            return self.fifo(path.name, None)
        if kind == "directory":
            path.mkdir()
        elif kind == "empty":
            path.write_bytes(b"")
        elif kind == "loop":
            path.symlink_to(path.name)
        elif kind == "link":
            path.symlink_to(real)
        return path  # "missing": nothing there

    def output(self, kind: str, suffix: str, source: Path) -> str:
        path = self.root / f"out{suffix}"
        if kind == "empty":
            return ""
        if kind == "directory":
            path.mkdir()
        elif kind == "fifo":
            os.mkfifo(path)
            self.fifos.append(path)
        elif kind == "device":
            path = self.root / f"out.device{suffix}"
            path.write_bytes(b"")
        elif kind == "link to input":
            path.symlink_to(source)
        elif kind == "link to new":
            path.symlink_to(self.root / f"target{suffix}")
        elif kind == "loop":
            path.symlink_to(path.name)
        elif kind == "dangling":
            path.symlink_to(self.root / "no" / "where")
        elif kind == "missing directory":
            path = self.root / "no" / f"out{suffix}"
        elif kind == "input":
            return str(source)
        elif kind == "hard link to input":
            if source.is_file() and not source.is_symlink():
                os.link(source, path)
        elif kind == "existing":
            path.write_text("old")
        return str(path)

    def snapshot(self) -> dict:
        """What must not change: every entry's type, a link's target and a regular file's bytes."""
        out = {}
        for p in sorted(self.root.rglob("*")):
            st_ = os.lstat(p)
            if stat.S_ISLNK(st_.st_mode):
                out[p.name] = ("link", os.readlink(p))
            elif stat.S_ISREG(st_.st_mode):
                out[p.name] = ("file", hashlib.sha1(p.read_bytes()).hexdigest())
            else:
                out[p.name] = (stat.S_IFMT(st_.st_mode), None)
        return out

    def close(self) -> None:
        """Unblock the writers of FIFOs nobody read (an open for reading lets their open return)."""
        for path in self.fifos:
            try:
                fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
                os.close(fd)
            except OSError:
                pass
        for thread in self.writers:
            thread.join(timeout=2)


@st.composite
def commands(draw):
    """``(command, input kinds, output kind, options)`` for one case."""
    command = draw(st.sampled_from(sorted(OPTIONS)))
    spec = draw(st.one_of(st.sampled_from(["file"] * 3), st.sampled_from(NAMES).flatmap(
        lambda n: st.one_of(st.just(n), st.sampled_from(SIZES).map(lambda k: f"{n}:{k}")))))
    chosen = draw(st.lists(st.sampled_from(sorted(OPTIONS[command])), max_size=3, unique=True))
    options = []
    for option in chosen:
        options += [option, draw(st.one_of(st.sampled_from(OPTIONS[command][option]), st.sampled_from(VALUES)))]
    return {"command": command, "spec": spec, "model input": draw(st.sampled_from(INPUTS)),
            "file input": draw(st.sampled_from(INPUTS)), "output": draw(st.sampled_from(OUTPUTS)),
            "options": options}


def argv_of(case: dict, ws: Workspace):
    """The command line of ``case`` in ``ws``; the paths written and the inputs."""
    command = case["command"]
    model = str(ws.input(case["model input"], "model.dpomdp")) if case["spec"] == "file" else case["spec"]
    if command == "info":
        return ["info", model, *case["options"]], None
    if command in ("evaluate", "simulate"):
        policy = ws.input(case["file input"], "policy.json")
        return [command, model, str(policy), *case["options"]], None
    if command == "solve":
        out = ws.output(case["output"], ".json", Path(model) if case["spec"] == "file" else ws.root / "model.dpomdp")
        return ["solve", model, "--quiet", "--max-iter", "3", "--restarts", "1", *case["options"], "--out", out], out
    if command == "plot":
        result = ws.input(case["file input"], "result.json")
        out = ws.output(case["output"], ".png", result)
        return ["plot", str(result), "-o", out, "--width", "300", "--height", "200", *case["options"]], out
    target = str(ws.input(case["file input"], "policy.json")) if case["spec"] == "file" else model
    suffix = ".dot" if "png" not in case["options"] and "svg" not in case["options"] else ".png"
    out = ws.output(case["output"], suffix, Path(target))
    return ["draw", target, "-o", out, *case["options"]], out


def run_cli(argv):
    from decpomdp.cli import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            status = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse refusing an option's form
            status = exc.code
    return status, out.getvalue(), err.getvalue()


def strict_json(path: Path) -> bool:
    def refuse(name):
        raise ValueError(name)
    try:
        json.loads(path.read_text(), parse_constant=refuse)
    except ValueError:
        return False
    return True


def check_case(case: dict, template: Path, stats: dict) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        ws = Workspace(Path(tmp), template)
        here = os.getcwd()
        os.chdir(tmp)  # a relative path (a spec's name as -o) lands in the workspace
        try:
            argv, out = argv_of(case, ws)
            before = ws.snapshot()
            start = time.perf_counter()
            status, stdout, err = run_cli(argv)
            seconds = time.perf_counter() - start
            after = ws.snapshot()
        finally:
            os.chdir(here)
            ws.close()
        where = f"{argv}: status {status}\n{err[-2000:]}"
        assert status in (0, 2), where
        assert "Traceback" not in err and "out of memory" not in err, where
        if status == 2:
            assert "error" in err or "usage" in err or "required" in err, where
        assert seconds < CASE_SECONDS, (where, seconds)
        # Nothing read was changed; what was written is a regular file (through a link: its target).
        written = set()
        if out:
            target = Path(tmp) / out
            written = {target.name}
            if target.is_symlink():
                written.add(Path(os.path.realpath(target)).name)
        for name, entry in before.items():
            if name in written and entry[0] in ("file", "link"):
                continue
            assert after.get(name) == entry, (where, name, entry, after.get(name))
        if out and status == 0 and case["command"] in ("solve", "plot", "draw") and (Path(tmp) / out).exists():
            real = Path(os.path.realpath(Path(tmp) / out))
            assert stat.S_ISREG(os.stat(real).st_mode), where
            if case["command"] == "solve":
                assert strict_json(real), where
        stats["exit 0" if status == 0 else "exit 2"] += 1
        stats[case["command"]] = stats.get(case["command"], 0) + 1


def _stand_in_devices():
    """In the child: paths named ``*.device*`` are character devices to ``os.stat`` (as /dev/null is)."""
    import decpomdp.files as files

    real = os.stat

    def fake(path, *args, **kwargs):
        st_ = real(path, *args, **kwargs)
        if ".device" in os.fspath(path) and stat.S_ISREG(st_.st_mode):
            return os.stat_result((stat.S_IFCHR | 0o666,) + tuple(st_)[1:])
        return st_

    files.os.stat = fake


def run_all(cases: int, seed=None) -> dict:
    """Run ``cases`` command lines (raises at the first failure); the counts."""
    import decpomdp as dp
    import decpomdp.files as files

    files.FIFO_WAIT = FIFO_WAIT
    _stand_in_devices()
    stats = {"exit 0": 0, "exit 2": 0}
    with tempfile.TemporaryDirectory() as tmp:
        template = Path(tmp)
        m = dp.models.dectiger()
        dp.save(m, template / "model.dpomdp")
        dp.random_policy(m, 2, seed=0).save(template / "policy.json", discount=0.9)
        dp.solver.write_result(template / "result.json", dp.solve(m, nodes=2, restarts=2, max_iter=5), m, "dectiger")
        config = settings(max_examples=max(cases, 1), deadline=None, database=None, derandomize=seed is None,
                          suppress_health_check=list(HealthCheck))

        @config
        @given(commands())
        def case(c):
            check_case(c, template, stats)

        if seed is not None:
            case = fixed_seed(seed)(case)
        case()
    return stats


def run_child(cases: int, seed=None, timeout=600):
    """:func:`run_all` in a child process under the address-space limit (:func:`fuzzing.run_child`)."""
    pythonpath = str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")
    return fuzzing.run_child("test_fuzz_commands", cases, seed, timeout,
                             env={"PYTHONPATH": pythonpath, "MPLBACKEND": "Agg"})


@pytest.mark.slow
def test_hostile_command_lines_exit_0_or_2_and_never_destroy_an_input():
    status, stats, err = run_child(SUITE_CASES, timeout=900)
    assert status == 0, err[-4000:]
    assert stats["exit 0"] + stats["exit 2"] >= SUITE_CASES - 5, stats
    assert stats["exit 0"] > 0 and stats["exit 2"] > 0, stats


def test_the_checks_catch_a_destroyed_input(tmp_path):
    """A writer that replaced its input, or one that left a FIFO a plain file, must fail the checks."""
    import decpomdp.cli as cli

    template = tmp_path / "template"
    template.mkdir()
    import decpomdp as dp
    m = dp.models.dectiger()
    dp.save(m, template / "model.dpomdp")
    dp.random_policy(m, 2, seed=0).save(template / "policy.json", discount=0.9)
    (template / "result.json").write_text("{}")
    case = {"command": "info", "spec": "file", "model input": "regular", "file input": "regular", "output": "new",
            "options": []}
    stats = {"exit 0": 0, "exit 2": 0}
    check_case(case, template, stats)
    real = cli._cmd_info

    def vandal(args):
        Path(args.model).write_text("gone")
        return real(args)

    cli._cmd_info = vandal
    try:
        try:
            check_case(case, template, stats)
        except AssertionError:
            pass
        else:
            raise AssertionError("an input written over went unnoticed")
    finally:
        cli._cmd_info = real
    assert stats["exit 0"] == 1
