"""Time limits and stop requests hold everywhere: between restarts, with workers, inside one long
E-step and inside a Monte Carlo estimate.

A long E-step is made by slowing every planned contraction a little (the series engine's message
steps on Dec-Tiger), so the tests do not depend on how fast the machine is: the deadline or the
stop request must cut the step in progress, where before they waited for it to end.
"""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import decpomdp as dp
from decpomdp import cli
from decpomdp.dbn.contraction.compiled import Contraction
from decpomdp.em import run_em
from decpomdp.inference import CostWarning
from decpomdp.runs import Clock, StopReason, TimeUp, graced, watching

REPO = Path(__file__).resolve().parent.parent
#: Seconds added to every planned contraction: a series E-step on Dec-Tiger makes about 440.
DELAY = 0.003


@pytest.fixture
def slow_contractions(monkeypatch):
    real = Contraction.__call__

    def slow(self, *arrays):
        time.sleep(DELAY)
        return real(self, *arrays)

    monkeypatch.setattr(Contraction, "__call__", slow)


def one_e_step_seconds(m, start) -> float:
    t0 = time.perf_counter()
    dp.e_step(m, start, method="series")
    return time.perf_counter() - t0


# -- inside one E-step -----------------------------------------------------------------------------
@pytest.mark.slow
def test_the_deadline_cuts_a_long_e_step_in_progress(slow_contractions):
    m = dp.models.dectiger()
    start = dp.random_policy(m, 2, seed=0)
    step = one_e_step_seconds(m, start)
    assert step > 0.5
    t0 = time.perf_counter()
    clock = Clock.started(time_limit=1.5 * step)  # in the second E-step
    run = run_em(m, start, method="series", accelerate="none", max_iter=50, clock=clock)
    seconds = time.perf_counter() - t0
    assert run.stopped == StopReason.TIME_LIMIT and not run.interrupted
    assert len(run.history) == 1  # the first E-step's record; the second was cut
    assert seconds < 1.9 * step + 0.3 * step  # not 2 steps and a final evaluation
    assert run.value == dp.evaluate(m, run.policy)


@pytest.mark.slow
def test_a_stop_request_cuts_a_long_e_step_in_progress(slow_contractions):
    m = dp.models.dectiger()
    start = dp.random_policy(m, 2, seed=0)
    step = one_e_step_seconds(m, start)
    asked = []

    def record(rec, policy):
        asked.append(time.perf_counter())  # a stop asked for as soon as the first record is in

    t0 = time.perf_counter()
    with watching(stop=graced(lambda: bool(asked), grace=0.2 * step)):
        run = run_em(m, start, method="series", accelerate="none", max_iter=50, callback=record)
    seconds = time.perf_counter() - t0
    assert run.interrupted and run.stopped == StopReason.INTERRUPTED
    assert len(run.history) == 1
    assert seconds < step + 0.2 * step + 0.6 * step  # within the grace, not at the second step's end


def test_a_stop_request_waits_its_grace_for_a_short_iteration_to_end():
    calls = iter([False, True, True, True])
    now = [0.0]
    check = graced(lambda: next(calls), grace=1.0)
    orig = time.monotonic
    try:
        time.monotonic = lambda: now[0]
        assert check() is False  # not asked yet
        assert check() is False  # asked: the grace begins
        now[0] = 0.5
        assert check() is False
        now[0] = 1.0
        assert check() is True   # honoured once
        assert check() is False  # and never again (the run is ending)
    finally:
        time.monotonic = orig


@pytest.mark.slow
def test_the_first_signal_of_the_command_line_cuts_a_long_e_step(tmp_path):
    out = tmp_path / "p.json"
    script = f"""
import sys, time
sys.path.insert(0, {str(REPO)!r})
from decpomdp.dbn.contraction.compiled import Contraction
real = Contraction.__call__
def slow(self, *a):
    time.sleep({DELAY * 4})
    return real(self, *a)
Contraction.__call__ = slow
from decpomdp.cli import main
sys.exit(main(["solve", "dectiger", "--method", "series", "--algorithm", "em", "--accelerate", "none",
               "--nodes", "2", "--restarts", "1", "--every", "1", "--out", {str(out)!r}]))
"""
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    guard = threading.Timer(120, proc.kill)  # a missed line fails the test instead of hanging it
    guard.start()
    while True:  # the plan's lines, then the first record's
        line = proc.stdout.readline()
        assert line, proc.stderr.read()
        if line.startswith("  dectiger:"):
            planned = time.perf_counter()
        if line.startswith("restart 0 iteration 0 "):
            break
    e_step = time.perf_counter() - planned
    time.sleep(0.2 * e_step)  # well inside the second E-step
    proc.send_signal(signal.SIGTERM)
    t1 = time.perf_counter()
    out_text, err = proc.communicate(timeout=300)
    guard.cancel()
    after = time.perf_counter() - t1
    assert proc.returncode == 130, err
    assert "SIGTERM: stopping after the current iteration" in err
    assert "restart 0 iteration 1 " not in out_text  # the second E-step was cut, never finished
    assert after < cli.STOP_GRACE + 0.5 * e_step, (after, e_step)  # within the grace, not at the step's end
    assert out.exists()


# -- the Monte Carlo estimate ------------------------------------------------------------------------
@pytest.mark.slow
def test_the_deadline_cuts_a_monte_carlo_estimate():
    m = dp.models.dectiger()
    pol = dp.random_policy(m, 2, seed=0)
    t0 = time.perf_counter()
    with pytest.raises(TimeUp):
        with watching(Clock.started(time_limit=0.3)):
            dp.simulate(m, pol, episodes=1000, horizon=10**7, seed=0)
    assert time.perf_counter() - t0 < 3


@pytest.mark.slow
def test_a_solve_past_its_time_limit_leaves_the_estimate_out_and_says_why(tmp_path):
    m = dp.models.get("firefighting:10")  # approximate values: the best policy's value would be simulated
    t0 = time.perf_counter()
    with pytest.warns(CostWarning, match="the first E-step runs all the same"):
        r = dp.solve(m, nodes=1, restarts=1, max_iter=2, time_limit=0.01)
    assert r.estimate is None and r.estimate_note == "not simulated: the time limit passed"
    assert len(r.runs) == 1 and not r.exact
    doc = dp.solver.result_document(r, m)
    assert doc["estimate"] is None and doc["estimate_note"] == "not simulated: the time limit passed"
    assert time.perf_counter() - t0 < 30


@pytest.mark.slow
def test_a_time_limited_solve_with_approximate_values_keeps_time_for_its_estimate():
    from decpomdp.solver.solve import ESTIMATE_SHARE, estimate_reserve

    m = dp.models.get("firefighting:10")
    settings = dp.Settings(nodes=1, max_iter=3, algorithm="em", episodes=2000).resolved(m)
    reserve = estimate_reserve(m, settings, 12.0)
    assert 0.0 < reserve <= ESTIMATE_SHARE * 12.0
    assert estimate_reserve(dp.models.dectiger(), dp.Settings().resolved(dp.models.dectiger()), 8.0) == 0.0
    # Exact at the start's size, but larger controllers (periodic starts, growth) may take the
    # reported values to the factored engine: the reserve is kept wherever the model splits.
    small = dp.models.get("firefighting:3")
    assert dp.plan(small, dp.random_policy(small, 1, seed=0)).exact
    assert estimate_reserve(small, dp.Settings(nodes=1, episodes=2000).resolved(small), 8.0) > 0.0
    t0 = time.perf_counter()
    # 20 s: the first reported value also tries (and refuses, past EXACT_VALUE_WORK) the exact engine,
    # seconds on a slow machine, before restarts of seconds each.
    limit = 20.0
    r = dp.solve(m, nodes=1, max_iter=3, algorithm="em", episodes=2000, time_limit=limit, bounds=False)
    # The restarts ran until their (earlier) deadline (it may cut the last of them, or pass while the
    # last reports its value: no restart begins after it), and the estimate came after it.
    assert not r.exact and r.runs
    assert r.estimate is not None and r.estimate.episodes == settings.episodes and r.estimate_note is None
    # Past the deadline a restart's E-step in progress is cut: the solve ends within about its limit.
    assert time.perf_counter() - t0 < limit + 5.0


# -- an E-step that cannot fit the time limit, engines that are not asked for ------------------------
@pytest.mark.slow
def test_an_e_step_longer_than_the_time_limit_is_refused_before_the_solve():
    m = dp.models.get("firefighting:6")
    with pytest.raises(dp.SettingsError, match=r"one E-step of the series engine on firefighting-6-7-3 \(1,594,323 "
                                               r"interface entries\) would take at least about .*, more than the 5 s "
                                               r"of the time limit: nothing would be evaluated in time"):
        dp.solve(m, nodes=3, method="series", time_limit=5)


def test_an_e_step_estimated_to_take_long_is_warned_of_without_a_time_limit(monkeypatch):
    solve_module = sys.modules["decpomdp.solver.solve"]
    monkeypatch.setattr(solve_module, "LONG_E_STEP", 0.0)
    with pytest.warns(CostWarning, match="one E-step of the dense engine on dectiger .* would take "
                                                           "at least about"):
        solve_module.check_solve(dp.models.dectiger(), dp.Settings(nodes=2))


@pytest.mark.slow
def test_clusters_given_never_fall_back_to_another_engine_silently():
    m = dp.models.get("firefighting:8")
    with pytest.raises(dp.EngineError, match="the factored engine over the clusters given cannot be built for model "
                                             "firefighting-8-9-3: .* would need about"):
        dp.plan(m, dp.random_policy(m, 2, seed=0), clusters="joint")


# -- workers ----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_a_time_limit_with_workers_and_no_restarts_stops(tmp_path):
    out = tmp_path / "p.json"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "decpomdp.cli", "solve", "dectiger", "--nodes", "2", "--time-limit",
                           "3", "--workers", "2", "--quiet", "--out", str(out)], capture_output=True, text=True,
                          timeout=240, env=env, cwd=tmp_path)
    seconds = time.perf_counter() - t0
    assert done.returncode == 0, done.stderr
    import json
    doc = json.loads(out.read_text())
    starts = [r["history"]["seconds"][0] for r in doc["runs"]]
    assert 1 <= len(starts) < 100  # not thousands of restarts stopped at their first record
    assert min(starts) < 3 and sorted(starts)[1:] == [s for s in sorted(starts)[1:] if s < 3 + 2]
    assert seconds < 120
