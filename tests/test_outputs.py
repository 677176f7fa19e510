"""Outputs: a write never destroys what it does not own, and a finished result always reaches ``--out``.

Every writer (``solve --out`` and ``--checkpoint``, ``plot -o``, ``draw -o``, :func:`decpomdp.save`,
:meth:`JointPolicy.save`) goes through :func:`decpomdp.files.check_output`: an empty path, a
directory, a FIFO, a device and an input file are refused before the work; a symbolic link is
written through, atomically, to its target.  Result files are strict JSON, and plotting reads
them back with messages that name the file.  Nothing here touches a real device: FIFOs,
symbolic links and stand-ins live in ``tmp_path`` (a "device" is a path whose ``os.stat``
says ``S_IFCHR``, monkeypatched).
"""

import errno
import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

import decpomdp as dp
from decpomdp import cli, files
from decpomdp.files import check_output

REPO = Path(__file__).resolve().parent.parent
SOLVE = ["solve", "dectiger", "--nodes", "2", "--restarts", "2", "--max-iter", "10", "--quiet"]


def run(capsys, *args):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def result_file(tmp_path, capsys):
    path = tmp_path / "result.json"
    assert run(capsys, *SOLVE, "--out", path)[0] == 0
    return path


@pytest.fixture
def fake_device(tmp_path, monkeypatch):
    """A regular file that ``os.stat`` reports as a character device (as ``/dev/null`` is)."""
    path = tmp_path / "null"
    path.write_text("")
    real = os.stat

    def fake(p, *args, **kwargs):
        st = real(p, *args, **kwargs)
        if os.fspath(p) == os.fspath(path):
            return os.stat_result((stat.S_IFCHR | 0o666,) + tuple(st)[1:])
        return st

    monkeypatch.setattr(files.os, "stat", fake)
    return path


# -- the one checker ------------------------------------------------------------------------------
def test_check_output_refuses_what_a_write_would_destroy(tmp_path, fake_device):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    model = tmp_path / "m.dpomdp"
    model.write_text("x")
    link_to_model = tmp_path / "link.json"
    link_to_model.symlink_to(model)
    loop = tmp_path / "loop.json"
    loop.symlink_to(tmp_path / "loop.json")
    cases = [("", "--out: an empty path (give a file name)"),
             (tmp_path, "is a directory, not a file"),
             (fifo, "is a FIFO (named pipe), not a regular file; writing there would not make a file"),
             (fake_device, "is a character device, not a regular file"),
             (model, f"is the input file {model}; writing there would destroy it"),
             (link_to_model, f"is the input file {model}"),
             (loop, "a symbolic link that loops")]
    for path, message in cases:
        with pytest.raises(ValueError) as info:
            check_output(path, "--out", inputs=[model])
        assert message in str(info.value), (path, str(info.value))
    # A symbolic link elsewhere is written through: the target is what will be replaced.
    target = tmp_path / "real.json"
    link = tmp_path / "alias.json"
    link.symlink_to(target)
    assert check_output(link, "--out") == target


def test_every_writer_refuses_a_fifo_and_leaves_it(tmp_path, capsys, result_file):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    policy = dp.JointPolicy.load(result_file)
    writers = {
        "--out": lambda: run(capsys, *SOLVE, "--out", fifo),
        "--checkpoint": lambda: run(capsys, *SOLVE, "--checkpoint", fifo),
        "plot -o": lambda: run(capsys, "plot", result_file, "-o", fifo),
        "draw -o": lambda: run(capsys, "draw", "dectiger", "-o", fifo, "--format", "dot"),
    }
    for name, write in writers.items():
        code, out, err = write()
        assert code == 2 and "is a FIFO (named pipe), not a regular file" in err, (name, err)
        assert stat.S_ISFIFO(os.lstat(fifo).st_mode), name  # still the FIFO: nothing renamed over it
    for write in (lambda: dp.save(dp.models.dectiger(), fifo), lambda: policy.save(fifo)):
        with pytest.raises(ValueError, match="is a FIFO"):
            write()
        assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_a_device_is_refused_before_the_work(capsys, fake_device):
    code, out, err = run(capsys, "solve", "dectiger", "--nodes", "2", "--restarts", "50", "--tol", "-1",
                         "--out", fake_device)
    assert code == 2 and out == ""  # refused at once: no progress line
    assert f"--out {fake_device}: is a character device, not a regular file" in err


@pytest.mark.slow
def test_every_writer_writes_through_a_symbolic_link_to_its_target(tmp_path, capsys, result_file):
    writes = {
        "out.json": lambda p: run(capsys, *SOLVE, "--out", p),
        "ck.json": lambda p: run(capsys, *SOLVE, "--checkpoint", p),
        "fig.png": lambda p: run(capsys, "plot", result_file, "-o", p, "--width", "640", "--height", "480"),
        "dbn.dot": lambda p: run(capsys, "draw", "dectiger", "-o", p),
        "m.dpomdp": lambda p: dp.save(dp.models.dectiger(), p),
        "policy.json": lambda p: dp.JointPolicy.load(result_file).save(p),
    }
    elsewhere = tmp_path / "targets"
    elsewhere.mkdir()
    for name, write in writes.items():
        target = elsewhere / name
        target.write_text("old")
        link = tmp_path / f"link-{name}"
        link.symlink_to(target)
        outcome = write(link)
        assert outcome is None or outcome[0] == 0, (name, outcome)
        assert link.is_symlink() and os.readlink(link) == str(target), name  # still the link
        assert target.read_bytes() != b"old" and target.stat().st_size > 10, name  # the target was replaced
        leftovers = [p.name for p in elsewhere.iterdir() if p.name.endswith(".tmp")]
        assert not leftovers, (name, leftovers)


def test_solve_never_writes_over_its_model_file(tmp_path, capsys):
    model = tmp_path / "m.dpomdp"
    dp.save(dp.models.dectiger(), model)
    before = model.read_bytes()
    for option in ("--out", "--checkpoint"):
        code, out, err = run(capsys, "solve", model, "--discount", "0.9", "--nodes", "2", "--restarts", "1",
                             "--max-iter", "5", "--quiet", option, model)
        assert code == 2 and f"{option} {model}: is the input file {model}" in err
        assert model.read_bytes() == before
    # The same file under another name (a hard link) is the input too.
    twin = tmp_path / "twin.json"
    os.link(model, twin)
    code, _, err = run(capsys, "solve", model, "--discount", "0.9", "--quiet", "--out", twin)
    assert code == 2 and "is the input file" in err and model.read_bytes() == before
    # plot and draw do not write over what they read either.
    code, _, err = run(capsys, "draw", model, "-o", model, "--format", "dot")
    assert code == 2 and "is the input file" in err and model.read_bytes() == before


@pytest.mark.parametrize("option", ["--out", "--checkpoint"])
def test_an_empty_path_is_refused_not_ignored(tmp_path, capsys, option):
    code, out, err = run(capsys, *SOLVE, option, "")
    assert code == 2 and f"{option}: an empty path (give a file name)" in err
    code, out, err = run(capsys, "plot", tmp_path / "r.json", "-o", "")
    assert code == 2 and "-o: an empty path" in err
    assert sorted(os.listdir(tmp_path)) == []  # nothing written anywhere (not ./.png)


# -- the result reaches --out, whatever happens to the other outputs -------------------------------
@pytest.mark.slow
def test_the_result_reaches_out_when_the_reader_of_stdout_goes_away(tmp_path):
    out = tmp_path / "p.json"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "decpomdp.cli", "solve", "dectiger", "--nodes", "2",
                             "--restarts", "3", "--max-iter", "200", "--every", "1", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path)
    proc.stdout.readline()  # | head -1
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141, err
    assert "Traceback" not in err
    doc = json.loads(out.read_text())
    assert len(doc["runs"]) == 3 and doc["value"] == max(r["value"] for r in doc["runs"])


class _Full:
    """A standard output on a full disk."""

    def write(self, text):
        raise OSError(errno.ENOSPC, "No space left on device")

    def flush(self):
        pass

    def isatty(self):
        return False


def test_the_result_reaches_out_when_stdout_is_full(tmp_path, monkeypatch, capsys):
    out = tmp_path / "p.json"
    monkeypatch.setattr(sys, "stdout", _Full())
    monkeypatch.setattr(cli, "_discard_stdout", lambda: None)
    code = cli.main(["solve", "dectiger", "--nodes", "2", "--restarts", "2", "--max-iter", "20", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert f"error: standard output: No space left on device (what was solved is in {out})" in err
    assert len(json.loads(out.read_text())["runs"]) == 2


def test_the_result_reaches_out_when_checkpoints_cannot_be_written(tmp_path, capsys, monkeypatch):
    out, ck = tmp_path / "p.json", tmp_path / "ck.json"
    real = files.atomic_write

    def full_disk(path, text, option="output", inputs=()):
        if Path(path) == ck:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, text, option, inputs)

    monkeypatch.setattr("decpomdp.solver.checkpoint.atomic_write", full_disk)
    code, _, err = run(capsys, *SOLVE, "--checkpoint", ck, "--checkpoint-every", "1", "--out", out)
    assert code == 0, err
    assert f"warning: checkpoint {ck} not written ([Errno 28] No space left on device); the solve goes on" in err
    assert err.count("warning: checkpoint") == 1  # said once, then no more tries
    assert len(json.loads(out.read_text())["runs"]) == 2 and not ck.exists()


# -- result files are strict JSON ------------------------------------------------------------------
def strict(text):
    def refuse(name):
        raise ValueError(f"{name} in the file")
    return json.loads(text, parse_constant=refuse)


@pytest.mark.slow
def test_an_estimate_from_one_episode_is_written_as_null_with_its_reason(tmp_path, capsys):
    out = tmp_path / "p.json"
    # Fire fighting with 10 agents: too large for the exact engines, so the value is estimated too.
    code, _, err = run(capsys, "solve", "firefighting:10", "--algorithm", "em", "--nodes", "1", "--restarts", "1",
                       "--max-iter", "1", "--episodes", "1", "--quiet", "--out", out)
    assert code == 0, err
    doc = strict(out.read_text())
    e = doc["estimate"]
    assert e["stderr"] is None and e["interval"] is None and e["note"] == "one episode: no standard error"
    assert e["episodes"] == 1 and isinstance(e["mean"], float)
    with pytest.raises(ValueError, match="not JSON: runs\\[0\\].value is nan"):
        files.dumps({"runs": [{"value": float("nan")}]})


def test_simulate_and_evaluate_say_one_episode_has_no_standard_error(tmp_path, capsys, result_file):
    code, out, err = run(capsys, "simulate", "dectiger", result_file, "--episodes", "1")
    assert code == 0 and "nan" not in out
    assert out.startswith("mean ") and out.rstrip().endswith("(one episode: no standard error; 1 episodes, horizon 88)")
    code, out, err = run(capsys, "evaluate", "dectiger", result_file, "--episodes", "1")
    assert code == 0 and "nan" not in out and "(one episode: no standard error; 1 episodes" in out


# -- result files read back: malformed ones are refused by name -------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("change,message", [
    (lambda d: d["runs"][0]["history"].__setitem__("value", [1.0]), 'run 0: history column "value" has 1 entries'),
    (lambda d: d.__setitem__("runs", "x"), '"runs" must be a list of runs, not a str'),
    (lambda d: (d.__setitem__("runs", []), d.__setitem__("history", [])), "an empty history (no records to plot)"),
    (lambda d: d["runs"][1].__setitem__("history", 7), "run 1: history must be a list of records or an object"),
    (lambda d: d.__setitem__("value", "high"), '"value" is \'high\', not a finite number'),
])
def test_plot_refuses_a_malformed_result_file_by_name(tmp_path, capsys, result_file, change, message):
    doc = json.loads(result_file.read_text())
    change(doc)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    code, out, err = run(capsys, "plot", bad, "-o", tmp_path / "fig.png")
    assert code == 2 and "Traceback" not in err
    assert err.strip() == f"decpomdp plot: error: {bad}: {message}" or f"{bad}: {message}" in err, err
    assert not (tmp_path / "fig.png").exists()
