"""The ``decpomdp solve`` command line: real signals to a real process, resuming,
result files, ``plot`` and ``draw``."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import decpomdp as dp
from builders import env_with_repo
from decpomdp import cli
from decpomdp.solver import load_checkpoint, start_policy
from decpomdp.em import run_em


REPO = Path(__file__).resolve().parent.parent
MODEL = dp.models.dectiger()
LINE = re.compile(r"^restart (\d+) iteration (\d+) \((\S+)\): value (\S+) likelihood (\S+) best (\S+)$")


def start_solve(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "decpomdp.cli", "solve", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)


def signal_when(proc, pattern: str, signum, timeout=60.0):
    """Read progress lines until one matches ``pattern``, then send ``signum``; return all output."""
    lines = []
    deadline = time.monotonic() + timeout
    for line in proc.stdout:
        lines.append(line.rstrip("\n"))
        if re.search(pattern, line):
            proc.send_signal(signum)
            break
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"no progress line matching {pattern!r} within {timeout} s: {lines[-3:]}")
    else:
        pytest.fail(f"solve ended before {pattern!r}: {lines[-3:]} {proc.stderr.read()}")
    out, err = proc.communicate(timeout=60)
    return lines + out.splitlines(), err


def load_tables(path):
    doc = json.loads(Path(path).read_text())
    return doc, [(np.array(a["nu"]), np.array(a["pi"]), np.array(a["lam"])) for a in doc["agents"]]


def same_tables(t, policy):
    return all(np.array_equal(nu, c.nu) and np.array_equal(pi, c.pi) and np.array_equal(lam, c.lam)
               for (nu, pi, lam), c in zip(t, policy.controllers))


@pytest.mark.slow
def test_sigint_mid_run_writes_the_best_policy_reported(tmp_path):
    # Runs long enough (about a second each) that the signal lands mid-run however fast EM is.
    proc = start_solve("dectiger", "--nodes", "4", "--restarts", "50", "--tol", "-1", "--max-iter", "3000",
                       "--every", "20", "--accelerate", "none", "--algorithm", "em", "--out", "best.json",
                       cwd=tmp_path)
    lines, err = signal_when(proc, r"^restart 1 iteration 60 ", signal.SIGINT)
    assert proc.returncode == cli.EXIT_INTERRUPTED == 130
    assert "SIGINT: stopping after the current iteration" in err
    reported = float(re.search(r"best policy so far has value (\S+) \(restart", err).group(1))
    progress = [LINE.match(line) for line in lines if LINE.match(line)]
    bests = [float(m.group(6)) for m in progress]
    assert bests and bests == sorted(bests)  # "best" never goes down
    # The last progress line (printed on the way out) shows the best so far.
    assert reported == pytest.approx(bests[-1], rel=1e-10)

    doc, _ = load_tables(tmp_path / "best.json")
    assert doc["interrupted"] is True and doc["value"] == reported
    policy = dp.JointPolicy.load(tmp_path / "best.json")
    assert dp.evaluate(MODEL, policy) == pytest.approx(reported, rel=1e-10, abs=1e-10)
    assert [r["restart"] for r in doc["runs"]] == [0, 1]
    assert doc["runs"][0]["stopped"] == "max_iter" and len(doc["runs"][0]["history"]["value"]) == 3001
    assert doc["runs"][1]["stopped"] == "interrupted"
    assert len(doc["runs"][1]["history"]["value"]) > 60


@pytest.mark.slow
def test_sigterm_then_resume_continues_the_uninterrupted_trajectory(tmp_path):
    # Runs that cannot finish before the signal (10^8 iterations, never stopped by
    # the tolerance): the signal lands mid-run by construction, however fast EM
    # is and however late the progress lines are read.
    settings = ["--nodes", "2", "--restarts", "3", "--seed", "0", "--max-iter", "100000000", "--tol", "-1",
                "--algorithm", "em"]
    proc = start_solve("dectiger", *settings, "--every", "10", "--checkpoint", "ck.json", "--checkpoint-every", "7",
                       cwd=tmp_path)
    _, err = signal_when(proc, r"^restart 0 iteration 10 ", signal.SIGTERM)
    assert proc.returncode == 130 and "interrupted by SIGTERM" in err and "--resume ck.json" in err
    ck = json.loads((tmp_path / "ck.json").read_text())
    assert ck["finished"] == [] and [p["restart"] for p in ck["partial"]] == [0]
    assert ck["meta"] == {"model": "dectiger"}
    first = load_checkpoint(tmp_path / "ck.json").partial[0]
    assert first.iteration > 10

    # MODEL and the settings come from the checkpoint; stopped again at its first progress line.
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "decpomdp.cli", "solve", "--resume", "ck.json", "--out",
                             "resumed.json", "--every", "10"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, bufsize=1)
    lines, err = signal_when(proc, r"^restart 0 iteration \d+ ", signal.SIGTERM)
    assert proc.returncode == 130 and "interrupted by SIGTERM" in err
    assert any(line.startswith("resuming ck.json: 0 restarts finished, 1 in progress") for line in lines)
    second = load_checkpoint(tmp_path / "ck.json").partial[0]
    assert second.iteration > first.iteration

    # Both pieces are the uninterrupted run's trajectory, bit for bit.
    start = start_policy(MODEL, 2, seed=0, k=0, restarts=3)
    reference = run_em(MODEL, start, max_iter=10**8, tol=-1,
                       callback=lambda record, policy: record.iteration == second.iteration - 1)
    likelihoods = [r.likelihood for r in reference.history]
    assert [r.likelihood for r in second.records] == likelihoods
    assert [r.likelihood for r in first.records] == likelihoods[:first.iteration]
    assert all(np.array_equal(a, b) for c, d in zip(second.policy.controllers, reference.state.policy.controllers)
               for a, b in ((c.nu, d.nu), (c.pi, d.pi), (c.lam, d.lam)))
    seconds = [r.seconds for r in second.records]
    assert all(b >= a for a, b in zip(seconds, seconds[1:]))  # the clock continues across the resume
    doc, resumed = load_tables(tmp_path / "resumed.json")
    assert doc["interrupted"] is True and same_tables(resumed, second.best_policy)
    assert doc["value"] == pytest.approx(dp.evaluate(MODEL, second.best_policy), rel=1e-12)


def run_main(argv, capsys):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_resume_refuses_other_settings(tmp_path, capsys):
    ck = tmp_path / "ck.json"
    code, _, _ = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "1", "--max-iter", "5",
                           "--checkpoint", ck, "--quiet"], capsys)
    assert code == 0
    code, _, err = run_main(["solve", "--resume", ck, "--nodes", "3"], capsys)
    assert code == cli.EXIT_INPUT and "--nodes 3 (checkpoint: 2)" in err
    code, _, err = run_main(["solve", "broadcast", "--resume", ck], capsys)
    assert code == cli.EXIT_INPUT and "another model" in err
    (tmp_path / "junk.json").write_text("{")
    code, _, err = run_main(["solve", "--resume", tmp_path / "junk.json"], capsys)
    assert code == cli.EXIT_INPUT and "not valid JSON" in err


def test_plain_progress_lines_and_quiet(tmp_path, capsys):
    code, out, err = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "2", "--max-iter", "20",
                               "--tol", "-1", "--every", "10", "--progress", "lines", "--accelerate", "none",
                               "--algorithm", "em"], capsys)
    assert code == 0 and err == ""
    matches = [LINE.match(line) for line in out.splitlines() if LINE.match(line)]
    assert [(int(m.group(1)), int(m.group(2))) for m in matches] == [(0, 0), (0, 10), (0, 20), (1, 0), (1, 10),
                                                                      (1, 20)]
    assert {m.group(3) for m in matches} == {"em"}
    assert re.search(r"^restart 1: value \S+ after 21 E-steps; records em 21 \(em, max_iter\)$", out, re.M)
    code, out, err = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "1", "--max-iter", "5",
                               "--quiet"], capsys)
    assert (code, out, err) == (0, "", "")
    # No progress, but the plan and the summary.
    code, out, err = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "2", "--max-iter", "5",
                               "--algorithm", "em", "--progress", "none"], capsys)
    assert code == 0 and err == ""
    assert not re.search(r"^restart \d", out, re.M)
    assert out.startswith("solving dectiger: ") and "\nengine dense (auto)" in out
    assert re.search(r"^best value \S+$", out, re.M) and re.search(r"^upper bounds: mdp 200", out, re.M)


def test_exit_statuses_are_documented():
    text = cli.build_parser()._subparsers._group_actions[0].choices["solve"].format_help()
    assert "130  solve stopped by Ctrl-C (SIGINT) or SIGTERM" in text
    assert f"{cli.EXIT_INPUT}    bad input" in text


@pytest.mark.slow
def test_workers_and_scheduler_give_the_sequential_policy(tmp_path, capsys):
    args = ["solve", "dectiger", "--nodes", "2", "--restarts", "4", "--max-iter", "30", "--tol", "-1", "--quiet"]
    assert run_main(args + ["--out", tmp_path / "seq.json"], capsys)[0] == 0
    assert run_main(args + ["--out", tmp_path / "par.json", "--workers", "2"], capsys)[0] == 0
    seq, par = load_tables(tmp_path / "seq.json")[1], load_tables(tmp_path / "par.json")[1]
    assert all(np.array_equal(a, b) for x, y in zip(seq, par) for a, b in zip(x, y))
    distributed = pytest.importorskip("distributed", reason="dask[distributed] is not installed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        code, _, err = run_main(args + ["--out", tmp_path / "dask.json", "--scheduler", cluster.scheduler_address],
                                capsys)
    assert code == 0, err
    dask = load_tables(tmp_path / "dask.json")[1]
    assert all(np.array_equal(a, b) for x, y in zip(seq, dask) for a, b in zip(x, y))


def assert_picture(path, width, height):
    image = pytest.importorskip("matplotlib.image")
    pixels = image.imread(str(path))
    assert pixels.shape[:2] == (height, width)
    rgb = pixels[..., :3]
    assert 0.01 < np.mean(np.any(rgb < 0.95, axis=-1)) < 0.9 and rgb.std() > 0.05


@pytest.mark.slow
def test_result_file_plot_and_draw(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    result = tmp_path / "r.json"
    code, _, _ = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "3", "--seed", "3", "--max-iter", "30",
                           "--tol", "-1", "--accelerate", "none", "--algorithm", "em", "--out", result, "--quiet"],
                          capsys)
    assert code == 0
    doc = json.loads(result.read_text())
    for key in ("format", "discount", "agents", "value", "likelihood", "history", "runs"):
        assert key in doc
    assert doc["format"] == "decpomdp-fsc/1" and doc["discount"] == 0.9 and len(doc["history"]) == 31
    assert [len(r["history"]["likelihood"]) for r in doc["runs"]] == [31, 31, 31]
    # The written policy's exact value, which is the best E-step's (Theorem 1) value over the restarts.
    assert dp.evaluate(MODEL, dp.JointPolicy.load(result)) == pytest.approx(doc["value"], rel=1e-12)
    assert doc["value"] == pytest.approx(max(v for r in doc["runs"] for v in r["history"]["value"]), rel=1e-10)

    code, out, _ = run_main(["plot", result, "-o", tmp_path / "r.png", "--width", "800", "--height", "500"], capsys)
    assert code == 0 and out == f"figure written to {tmp_path / 'r.png'}\n"
    assert_picture(tmp_path / "r.png", 800, 500)
    assert run_main(["draw", "dectiger", "-o", tmp_path / "dbn.png", "--width", "900", "--height", "600"],
                    capsys)[0] == 0
    assert_picture(tmp_path / "dbn.png", 900, 600)
    assert run_main(["draw", result, "-o", tmp_path / "fsc.png", "--width", "1200", "--height", "600"], capsys)[0] == 0
    assert_picture(tmp_path / "fsc.png", 1200, 600)
    # Without a size, as large as the layout needs.
    from decpomdp.draw import draw_dbn
    natural = draw_dbn(MODEL).get_size_inches() * 100
    assert run_main(["draw", "dectiger", "-o", tmp_path / "dbn2.png"], capsys)[0] == 0
    assert_picture(tmp_path / "dbn2.png", *natural.round().astype(int))

    code, out, _ = run_main(["draw", "dectiger", "-o", "-"], capsys)
    assert code == 0 and out.startswith("digraph dbn {") and out.count(" -> ") == 12
    assert run_main(["draw", result, "-o", tmp_path / "fsc.dot"], capsys)[0] == 0
    dot = (tmp_path / "fsc.dot").read_text()
    # Names come from the model the result file names.
    assert "subgraph cluster_agent1" in dot and "listen" in dot and "hear-" in dot

    code, _, err = run_main(["plot", tmp_path / "fsc.dot", "-o", tmp_path / "x.png"], capsys)
    assert code == cli.EXIT_INPUT and "not valid JSON" in err


# -- Ctrl-C with --workers --------------------------------------------------------------------------
def session_processes(sid):
    """Pids of the processes still in session ``sid`` (Linux /proc)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid:
                pids.append(int(entry.name))
    return pids


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to list the workers")
def test_ctrl_c_with_workers_writes_the_best_policy_and_leaves_no_worker(tmp_path):
    # A solve that cannot finish: the signal lands mid-run by construction.
    proc = subprocess.Popen([sys.executable, "-m", "decpomdp.cli", "solve", "dectiger", "--nodes", "2", "--restarts",
                             "4", "--max-iter", "100000000", "--tol", "-1", "--every", "50", "--workers", "2",
                             "--out", "best.json"], cwd=tmp_path, env=env_with_repo(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if re.match(r"^restart \d+ iteration [1-9]\d* ", line):
                proc.send_signal(signal.SIGINT)
                break
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == cli.EXIT_INTERRUPTED, err
    assert "SIGINT: stopping after the current iteration" in err and "2 workers" in lines[0]
    reported = float(re.search(r"best policy so far has value (\S+) \(restart", err).group(1))
    doc = json.loads((tmp_path / "best.json").read_text())
    assert doc["interrupted"] is True and doc["value"] == reported
    policy = dp.JointPolicy.load(tmp_path / "best.json")
    assert dp.evaluate(dp.models.dectiger(), policy) == pytest.approx(reported, rel=1e-10, abs=1e-10)
    assert all(r["stopped"] == "interrupted" for r in doc["runs"]) and doc["runs"]
    # The best of every E-step (Theorem 1 values) of the runs that reached the caller.
    progress = [float(x) for x in re.findall(r"^restart \d+ iteration \d+ \(\S+\): .* best (\S+)$", "".join(lines) + out, re.M)]
    assert progress and reported >= max(progress) - 1e-9
    assert reported == pytest.approx(max(v for r in doc["runs"] for v in r["history"]["value"]), rel=1e-10)
    # The workers went with the solve.
    deadline = time.monotonic() + 10
    while session_processes(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert session_processes(proc.pid) == []
