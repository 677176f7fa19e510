"""Memory: everything that scales with the input is estimated before it is allocated.

Built-in specs (``meeting:10``, ``dectiger:1000000000``, every family at ``:1000000000``), the
restarts of a solve (also a checkpoint's), the final estimate's episodes, pictures, and reads of
files that are not regular files (a FIFO that never ends stands in for ``/dev/zero``) are refused
within ``DECPOMDP_MEMORY_LIMIT``, with the estimate and what to do instead.  The cases that
would allocate without limit before these checks run in a child process under a 2 GiB
address-space limit, so that a regression fails instead of exhausting the machine.
"""

import json
import os
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import decpomdp as dp
from decpomdp import cli, files
from decpomdp.draw import check_drawing, draw_policy, policy_dot

REPO = Path(__file__).resolve().parent.parent
ADDRESS_SPACE = 2 * 2**30


def _limited():
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


def run_limited(args, memory_limit="1G", timeout=60, cwd=None):
    """The command line in a child process with at most 2 GiB of address space: ``(status, stderr, seconds)``."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               DECPOMDP_MEMORY_LIMIT=memory_limit)
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "decpomdp.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, preexec_fn=_limited, cwd=cwd)
    return done.returncode, done.stderr, time.perf_counter() - t0


def run(capsys, *args):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


# -- built-in specs ---------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("spec,advice", [
    ("meeting:10", "use a smaller grid side (meeting:K)"),
    ("meeting:1000", "use a smaller grid side (meeting:K)"),
    ("dectiger:40", "use a smaller number of agents (dectiger:K)"),
    ("firefighting:1000000000", "use a smaller number of agents (firefighting:K)"),
    ("sensors-grid:1000", "use a smaller grid side (sensors-grid:K)"),
    ("sensors-chain:1000000000", "use a smaller number of sensors (sensors-chain:K)"),
    ("sensors-random:1000000000", "use a smaller number of sensors (sensors-random:K)"),
    ("random-ndpomdp:1000000000", "use a smaller number of agents (random-ndpomdp:K)"),
    ("recycling-team:1000000000", "use a smaller number of robots (recycling-team:K)"),
    ("random-coupled:1000000000", "use a smaller number of agents (random-coupled:K)"),
])
def test_a_built_in_spec_is_refused_with_its_estimate_before_it_is_built(spec, advice):
    code, err, seconds = run_limited(["info", spec])
    assert code == 2, err
    assert f"error: the built-in model {spec} (" in err and "would need about" in err
    assert "more than the memory limit of 1 GiB (DECPOMDP_MEMORY_LIMIT=1G" in err and err.rstrip().endswith(advice)
    assert "out of memory" not in err and "Traceback" not in err
    assert seconds < 30


@pytest.mark.slow
def test_a_built_in_spec_whose_tables_numpy_cannot_hold_says_so():
    code, err, _ = run_limited(["info", "dectiger:1000000000"], memory_limit="none")
    assert code == 2, err
    assert "built-in model dectiger:1000000000: the number of agents 1000000000 needs tables of 1,000,000,002 " \
           "axes; numpy arrays have at most" in err
    with pytest.raises(dp.ModelError, match="dectiger:1000: the number of agents 1000 needs tables of 1,002 axes"):
        dp.models.get("dectiger:1000")


@pytest.mark.slow
def test_a_built_in_spec_within_the_limit_is_built(monkeypatch):
    monkeypatch.setenv("DECPOMDP_MEMORY_LIMIT", "1G")
    assert dp.models.get("meeting:3").n_states == 81 and dp.models.get("dectiger:5").n_agents == 5
    # The estimates bound the builders' real peaks.
    from decpomdp.models.registry import BUILTINS
    import tracemalloc
    for name, k in (("meeting", 4), ("dectiger", 8), ("firefighting", 60), ("recycling-team", 40)):
        tracemalloc.start()
        BUILTINS[name](k)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak <= BUILTINS[name].memory(k), (name, k, peak)


# -- files that are not regular files ---------------------------------------------------------------
def _endless_writer(path: Path, stop: threading.Event):
    """A writer that sends until the reader goes away: a FIFO standing in for /dev/zero."""
    def write():
        try:
            with open(path, "wb") as fh:
                chunk = b"0" * 2**20
                while not stop.is_set():
                    fh.write(chunk)
        except (BrokenPipeError, OSError):
            pass
    thread = threading.Thread(target=write, daemon=True)
    thread.start()
    return thread


@pytest.mark.slow
@pytest.mark.parametrize("name,command,what", [
    ("z.dpomdp", lambda p: ["info", p], "a model file"),
    ("z.ndpomdp", lambda p: ["info", p], "a model file"),
    ("z.json", lambda p: ["evaluate", "dectiger", p], "a policy file"),
    ("ck.json", lambda p: ["solve", "--resume", p], "a checkpoint"),
    ("r.json", lambda p: ["plot", p, "-o", Path(p).with_name("fig.png")], "a result file"),
])
def test_an_endless_special_file_is_read_within_the_limit(tmp_path, name, command, what):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    stop = threading.Event()
    writer = _endless_writer(fifo, stop)
    try:
        code, err, seconds = run_limited(command(str(fifo)), memory_limit="64M")
    finally:
        stop.set()
    writer.join(timeout=10)
    assert code == 2, err
    assert f"{fifo} (a FIFO (named pipe)): {what} of more than" in err and "would need about" in err
    assert "out of memory" not in err and seconds < 30


@pytest.mark.slow
def test_a_fifo_without_a_writer_is_refused_not_waited_for(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(files, "FIFO_WAIT", 0.3)
    fifo = tmp_path / "m.dpomdp"
    os.mkfifo(fifo)
    t0 = time.perf_counter()
    code, out, err = run(capsys, "info", fifo)
    assert code == 2 and f"{fifo}: a FIFO (named pipe) that nothing wrote to within 0.3 s, not a model file" in err
    assert time.perf_counter() - t0 < 5
    # A FIFO that is written is read like a file.
    dp.save(dp.models.dectiger(), tmp_path / "real.dpomdp")
    text = (tmp_path / "real.dpomdp").read_bytes()
    fed = tmp_path / "fed.dpomdp"
    os.mkfifo(fed)
    threading.Thread(target=lambda: fed.write_bytes(text), daemon=True).start()
    assert dp.load(fed).n_states == 2


def test_a_character_device_is_read_in_bounded_pieces(tmp_path, monkeypatch):
    """Its size shows 0, so only reading in pieces bounds it (a stand-in: a file os.stat calls a device)."""
    import stat
    path = tmp_path / "dev.json"
    path.write_text("[" + "1, " * 400_000 + "1]")
    real = os.stat

    def fake(p, *args, **kwargs):
        st = real(p, *args, **kwargs)
        if os.fspath(p) == os.fspath(path):
            return os.stat_result((stat.S_IFCHR | 0o666,) + tuple(st)[1:6] + (0,) + tuple(st)[7:])
        return st

    monkeypatch.setattr(files.os, "stat", fake)
    with pytest.raises(files.ResourceError, match=r"dev.json \(a character device\): a file of more than 1,048,576 "
                                                   r"bytes would need about"):
        files.read_input(path, per_byte=1, limit="1M")
    assert files.read_json(path)[:2] == [1, 1]  # within the limit it is read whole


# -- restarts, episodes, pictures -------------------------------------------------------------------
@pytest.mark.slow
def test_a_huge_number_of_restarts_is_refused_before_any_is_run(tmp_path):
    code, err, seconds = run_limited(["solve", "dectiger", "--restarts", "1000000000000", "--quiet"])
    assert code == 2, err
    assert "error: 1,000,000,000,000 restarts (their results, each with a policy of 60 entries) would need about" \
           in err and "use fewer restarts, or a time limit without a number of restarts" in err
    assert seconds < 30
    # The same through a checkpoint's settings.
    ck = tmp_path / "ck.json"
    dp.solve(dp.models.dectiger(), nodes=2, restarts=1, max_iter=3, checkpoint=ck)
    doc = json.loads(ck.read_text())
    doc["settings"]["restarts"] = 10**12
    ck.write_text(json.dumps(doc))
    code, err, _ = run_limited(["solve", "dectiger", "--resume", ck, "--quiet"])
    assert code == 2 and "1,000,000,000,000 restarts (their results" in err, err


@pytest.mark.slow
def test_too_many_episodes_are_refused_before_the_solve():
    m = dp.models.get("firefighting:10")  # approximate values: the best policy's value is estimated
    seen = []
    with pytest.raises(files.ResourceError, match="simulating 1,000,000,000,000 episodes at once would need about .* "
                                                  "use fewer episodes"):
        dp.solve(m, nodes=1, restarts=1, max_iter=2, episodes=10**12, callback=lambda *a: seen.append(a))
    assert seen == []  # nothing was solved
    # Exact values are never simulated: no refusal there.
    assert dp.solve(dp.models.dectiger(), nodes=1, restarts=1, max_iter=2, episodes=10**12).estimate is None


@pytest.mark.slow
def test_a_picture_of_too_many_nodes_is_refused_before_drawing(tmp_path, capsys):
    m = dp.models.dectiger()
    n = 700
    big = dp.JointPolicy([dp.FSC.deterministic([0] * n, [[(k + 1) % n, k] for k in range(n)], 3)] * 2)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="the policy's controllers: 4,200 nodes and edges to draw, more than 2,000 "
                                         "in one picture; write DOT instead"):
        draw_policy(big, model=m)
    assert time.perf_counter() - t0 < 5
    path = tmp_path / "big.json"
    big.save(path, discount=0.9)
    code, out, err = run(capsys, "draw", path, "-o", tmp_path / "big.png")
    assert code == 2 and "4,200 nodes and edges to draw" in err and not (tmp_path / "big.png").exists()
    assert policy_dot(big, m).count("->") == 4 * n  # DOT has no such limit
    check_drawing(2000, "a picture")  # at the limit: drawn
