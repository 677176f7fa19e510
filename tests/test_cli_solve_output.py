"""What ``decpomdp solve`` prints: each restart's planner, start and phases; the best policy's
origin, kind and sizes; the time limit; progress at least every few seconds; no time estimate.

The output is captured from the command line (``decpomdp.cli.main``)."""

import json
import re

import pytest

import decpomdp as dp
from decpomdp import cli
from decpomdp.runs import Record

PROGRESS = re.compile(r"^restart (\d+) iteration (\d+) \((\S+)\): value (\S+) likelihood (\S+) best (\S+)$")
STARTS = re.compile(r"^restart (\d+) starts: (\S+), (.*)$")
DONE = re.compile(r"^restart (\d+): value (\S+) after (\d+) E-steps; records (.*) \((\S+), (\S+)\)$")


def run_main(argv, capsys):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out.splitlines(), err


@pytest.fixture(scope="module")
def recycling(tmp_path_factory):
    """``decpomdp solve recycling --nodes 2 --restarts 3``, the README's first command: its lines and its file."""
    path = tmp_path_factory.mktemp("solve") / "policy.json"
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(["solve", "recycling", "--nodes", "2", "--restarts", "3", "--progress", "lines",
                         "--every", "20", "--out", str(path)])
    assert code == 0 and err.getvalue() == ""
    return out.getvalue().splitlines(), json.loads(path.read_text())


@pytest.mark.slow
def test_each_restart_names_its_planner_and_start(recycling):
    lines, doc = recycling
    starts = [STARTS.match(line).groups() for line in lines if STARTS.match(line)]
    assert starts == [
        ("0", "improve", "EM from a random Moore controller of 2 nodes, then rounding and greedy sweeps, growing "
                         "each controller by up to 2 nodes where that helps"),
        ("1", "periodic", "a periodic controller of 3 layers of 2 nodes from an MBDP search, then EM and greedy "
                          "sweeps, growing each controller by up to 2 nodes where that helps"),
        ("2", "mealy", "EM from a random Mealy controller of 1 node"),
    ]
    assert [s[1] for s in starts] == [r["planner"] for r in doc["restarts"]]
    # Each restart's start comes before its first progress line.
    first = {k: min(i for i, line in enumerate(lines) if line.startswith(f"restart {k} iteration")) for k in "012"}
    assert all(lines.index(f"restart {k} starts: {p}, {t}") < first[k] for k, p, t in starts)


def test_progress_lines_number_records_as_the_result_file_does(recycling):
    lines, doc = recycling
    for k, run in enumerate(doc["runs"]):
        shown = [(int(m.group(2)), m.group(3), float(m.group(4))) for m in map(PROGRESS.match, lines)
                 if m and int(m.group(1)) == k]
        iterations = [i for i, _, _ in shown]
        assert iterations == sorted(set(iterations)), f"restart {k}: an iteration shown twice or out of order"
        history = run["history"]
        for i, phase, value in shown:
            assert (history["phase"][i], history["value"][i]) == (phase, pytest.approx(value, rel=1e-9))
    # Restart 1 is the periodic start: the MBDP search's policy, then EM from it (iteration 1, not 0 again).
    restart1 = [m.groups()[1:3] for m in map(PROGRESS.match, lines) if m and m.group(1) == "1"]
    assert restart1[:2] == [("0", "mbdp"), ("1", "em")]


def test_each_restart_ends_with_its_phases_and_why_it_stopped(recycling):
    lines, doc = recycling
    done = [DONE.match(line).groups() for line in lines if DONE.match(line)]
    assert [d[0] for d in done] == ["0", "1", "2"]
    for (k, value, e_steps, records, planner, stopped), run in zip(done, doc["runs"]):
        phases = run["history"]["phase"]
        counts = ", ".join(f"{p} {phases.count(p)}" for p in dict.fromkeys(phases))
        assert records == counts and float(value) == pytest.approx(run["value"], rel=1e-9)
        assert (planner, stopped) == (run["planner"], run["stopped"])
    assert done[1][3].startswith("mbdp 1, em ")


def test_the_summary_names_the_best_start_its_kind_and_why_its_sizes_differ(recycling):
    lines, doc = recycling
    best = max(doc["runs"], key=lambda r: r["value"])
    assert best["restart"] == 2 and doc["sizes"] == [1, 1]
    i = lines.index("best policy: restart 2, mealy: EM from a random Mealy controller of 1 node")
    assert lines[i + 1] == ("  its controllers: Mealy controllers, 1 node each; not the 2 nodes asked: this Mealy "
                            "start has 1 node whatever the nodes asked (a Mealy node also acts on the last "
                            "observation, so it needs fewer nodes)")
    # The best value, then the upper bounds (tests/test_solver_bounds.py checks their numbers).
    assert lines[-2] == f"best value {doc['value']:.10g}, policy written to " + lines[-2].split("written to ")[1]
    assert lines[-1].startswith("upper bounds: mdp ")


def test_sizes_that_are_the_ones_asked_need_no_reason(capsys):
    code, lines, _ = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "2", "--algorithm", "em",
                               "--max-iter", "20", "--progress", "lines", "--every", "0"], capsys)
    assert code == 0
    assert any(line == "  its controllers: Moore controllers, 2 nodes each" for line in lines), lines[-4:]
    assert any(re.match(r"^best policy: restart \d, em: EM from a random Moore controller of 2 nodes$", line)
               for line in lines)


@pytest.mark.slow
def test_a_periodic_best_says_layers_times_width(capsys):
    code, lines, _ = run_main(["solve", "dectiger", "--nodes", "3", "--restarts", "2", "--max-iter", "300",
                               "--progress", "lines", "--every", "0"], capsys)
    assert code == 0
    assert "  its controllers: periodic Moore (3 layers x 3) controllers, 9 nodes each; not the 3 nodes asked: a " \
           "periodic controller has layers x width nodes, here 3 x 3 = 9 (the width is the nodes asked); this start " \
           "grows each controller by up to 2 nodes beyond the nodes asked where that raises the value" in lines


@pytest.mark.slow
def test_a_time_limited_solve_says_restarts_until_the_time_limit(capsys):
    code, lines, _ = run_main(["solve", "dectiger", "--nodes", "2", "--time-limit", "1.5", "--progress", "lines",
                               "--every", "0"], capsys)
    assert code == 0
    assert lines[0].startswith("solving dectiger: 2 agents, 2 states, 2 nodes, restarts until the time limit (1.5 s), ")
    assert str(dp.solver.TIME_LIMIT_RESTARTS) not in lines[0]
    done = [line for line in lines if DONE.match(line)]
    assert f"{len(done)} restart{'s' if len(done) != 1 else ''} ran until the time limit (1.5 s)" in lines
    # With --restarts the count is the one asked, and the limit is named beside it.
    code, lines, _ = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "2", "--time-limit", "60",
                               "--max-iter", "20", "--progress", "lines", "--every", "0"], capsys)
    assert ", 2 restarts or the time limit (60 s), " in lines[0] and "2 of the 2 restarts ran within the time " \
                                                                    "limit (60 s)" in lines


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_progress_lines_come_at_least_every_few_seconds_whatever_the_iteration_count(capsys):
    clock = FakeClock()
    progress = cli._Progress("lines", 1, every=100, clock=clock)
    printed = []
    for i in range(1, 60):  # slow iterations: 0.5 s each, never a multiple of --every
        clock.now += 0.5
        progress.record(0, Record(i, 0.5, 1.0, clock.now))
        out = capsys.readouterr().out
        if out:
            printed.append(clock.now)
    gaps = [b - a for a, b in zip([0.0] + printed, printed)]
    assert printed and max(gaps) <= cli.PROGRESS_SECONDS and len(printed) >= 59 * 0.5 / cli.PROGRESS_SECONDS - 1
    # A new phase gets its line at once.
    clock.now += 0.1
    progress.record(0, Record(60, 0.5, 1.0, clock.now, phase="sweep"))
    assert capsys.readouterr().out.startswith("restart 0 iteration 60 (sweep): ")


def test_the_command_line_shows_progress_by_the_clock_with_every_0(capsys, monkeypatch):
    monkeypatch.setattr(cli, "PROGRESS_SECONDS", 0.0)
    code, lines, _ = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "1", "--algorithm", "em",
                               "--max-iter", "5", "--tol", "-1", "--progress", "lines", "--every", "0"], capsys)
    assert code == 0
    assert [int(m.group(2)) for m in map(PROGRESS.match, lines) if m] == [0, 1, 2, 3, 4, 5]


def test_the_bar_shows_no_time_estimate(tmp_path, capsys):
    pytest.importorskip("tqdm")
    code, _, err = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "3", "--max-iter", "30",
                             "--progress", "bar"], capsys)
    assert code == 0
    bar = err.replace("\r", "\n")
    assert re.search(r"dectiger: 100%\|.*\| 3/3 restarts \[", bar), err
    assert not re.search(r"<\d\d:\d\d|<\?|\?it/s|restart/s", bar), err
