"""Upper bounds beside every solve's value: in the result, the result file and the summary.

A solve computes, after its restarts, the MDP, QMDP and fast informed bounds
of its model (:mod:`decpomdp.inference.bounds`) at its discount.  Checked
here: the solve's value lies below every bound and the bounds are in order;
on a model where the optimum is known (one state: the best joint action,
forever) they are tight and the gap is zero; the file and the printed line
carry the same numbers, with ``gap = best - value``; what keeps a bound from
being computed (flat tables too large, the work limit, the time limit, an
interrupt, a failure) is its reason and never costs the solve; the bounds
change nothing else; files from before the bounds still load.
"""

import importlib
import itertools
import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import decpomdp as dp
from decpomdp import cli
from decpomdp.controllers import FSC, JointPolicy
from decpomdp.inference import Bounds, BoundsWarning, upper_bounds
from decpomdp.models.flat import from_joint_tables, make_agents
from decpomdp.runs import watching
from decpomdp.solver import Settings, check_result, read_result, result_document, result_runs, solve, write_result
from decpomdp.solver.document import bounds_document

#: The module (``decpomdp.solver.solve`` is also the function's name in ``decpomdp.solver``).
solve_module = importlib.import_module("decpomdp.solver.solve")
DATA = Path(__file__).resolve().parent / "data"
NAMES = ("mdp", "qmdp", "fib")
LINE = re.compile(r"^upper bounds: mdp (\S+), qmdp (\S+), fib (\S+) \(the optimum lies at most (\S+) above this "
                  r"value\)$")


def coordination_model():
    """One state, two agents, two actions each, one observation: the optimum is the best joint
    action forever, 3 / (1 - 0.9) = 30, and every relaxation has the same value."""
    agents = make_agents([2, 2], [1, 1])
    T = np.ones((1, 2, 2, 1))
    O = np.ones((2, 2, 1, 1, 1))
    R = np.array([[[1.0, -1.0], [0.0, 3.0]]])
    return from_joint_tables("coordinate", 1, agents, np.ones(1), T, O, R, discount=0.9)


def one_node_optimum(m) -> float:
    """The best deterministic one-node joint policy, by enumeration."""
    A = [a.action.size for a in m.agents]
    O = [a.observation.size for a in m.agents]
    return max(dp.evaluate(m, JointPolicy([FSC.deterministic([a], [[0] * o], n) for a, o, n in zip(joint, O, A)]))
               for joint in itertools.product(*(range(n) for n in A)))


def run_main(argv, capsys):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out.splitlines(), err


@pytest.fixture(scope="module")
def dectiger_solve():
    m = dp.models.dectiger()
    return m, solve(m, nodes=2, restarts=2, max_iter=30, seed=0)


# -- in the result ------------------------------------------------------------------------------
def test_the_solve_value_lies_below_every_bound_and_the_bounds_are_in_order(dectiger_solve):
    m, r = dectiger_solve
    b = r.bounds
    assert isinstance(b, Bounds) and set(b.values) == set(NAMES) and b.missing == {} and b.notes == {}
    assert b.values["mdp"] >= b.values["qmdp"] >= b.values["fib"] == b.best
    assert all(r.value <= v for v in b.values.values())
    assert b.gap(r.value) == b.best - r.value > 0
    # Those of upper_bounds at the solve's discount (Dec-Tiger is far below the work limit).
    assert b.values == upper_bounds(m, 0.9).values and b.discount == 0.9


def test_the_bounds_are_at_the_solves_discount():
    m = dp.models.dectiger()
    r = solve(m, nodes=1, restarts=1, max_iter=5, seed=0, discount=0.5, algorithm="em")
    assert r.bounds.discount == 0.5 and r.bounds.values == upper_bounds(m, 0.5).values
    assert r.bounds.values != upper_bounds(m, 0.9).values


def test_where_the_optimum_is_known_the_bounds_are_tight_and_the_gap_is_zero():
    m = coordination_model()
    optimum = one_node_optimum(m)
    assert optimum == pytest.approx(30.0, abs=1e-9)
    r = solve(m, nodes=1, restarts=2, max_iter=50, seed=0)
    assert r.value == pytest.approx(optimum, abs=1e-9)
    for name in NAMES:
        assert r.bounds.values[name] == pytest.approx(optimum, abs=1e-8), name
        assert r.bounds.values[name] >= optimum - 1e-12, name  # certified: never below
    assert 0 <= r.bounds.gap(r.value) < 1e-8


# -- in the result file -------------------------------------------------------------------------
def test_the_result_file_has_the_results_bounds(dectiger_solve, tmp_path):
    m, r = dectiger_solve
    path = tmp_path / "r.json"
    write_result(path, r, m, "dectiger", Settings(nodes=2, restarts=2))
    doc = read_result(path)
    b = doc["bounds"]
    assert {k: b[k] for k in NAMES} == r.bounds.values
    assert b["best"] == r.bounds.best and b["gap"] == r.bounds.best - r.value == r.bounds.gap(r.value)
    assert b["missing"] == {} and b["notes"] == {}
    assert "NaN" not in path.read_text() and "Infinity" not in path.read_text()


def test_a_policy_reader_knows_the_bounds_key(dectiger_solve, tmp_path):
    m, r = dectiger_solve
    path = tmp_path / "r.json"
    write_result(path, r, m, "dectiger")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an unknown key would be a PolicyWarning
        policy, doc = JointPolicy.load_document(path)
    assert "bounds" in doc and dp.evaluate(m, policy) == pytest.approx(r.value, rel=1e-12)


def test_a_bound_not_computed_is_null_in_the_file_with_its_reason():
    b = Bounds({"mdp": 3.0, "qmdp": float("inf")}, {"fib": "too large"}, 0.9)
    doc = bounds_document(b, 1.0)
    assert doc == {"mdp": 3.0, "qmdp": None, "fib": None, "best": 3.0, "gap": 2.0,
                   "missing": {"fib": "too large", "qmdp": "not a finite number (inf)"}, "notes": {}}
    json.dumps(doc, allow_nan=False)
    none = bounds_document(Bounds({}, {n: "no room" for n in NAMES}, 0.9), 1.0)
    assert (none["best"], none["gap"], none["mdp"]) == (None, None, None)


@pytest.mark.parametrize("bounds,message", [
    ([], r'"bounds" must be an object, not a list'),
    ({"mdp": "x"}, r'bounds: "mdp" is \'x\', not a finite number'),
    ({"gap": float("nan")}, r'bounds: "gap" is nan, not a finite number'),
    ({"missing": {"fib": 3}}, r'bounds: "missing" must be an object of strings'),
    ({"notes": []}, r'bounds: "notes" must be an object of strings'),
])
def test_a_malformed_bounds_entry_is_refused_naming_the_file(bounds, message):
    doc = {"value": 1.0, "history": [{"iteration": 0, "likelihood": 0.5, "value": 1.0, "seconds": 0.0}],
           "bounds": bounds}
    with pytest.raises(ValueError, match=f"^r.json: {message}"):
        check_result(doc, "r.json")


def test_an_old_result_file_without_bounds_still_loads(tmp_path, capsys):
    """tests/data/result-before-bounds.json: written by ``decpomdp solve`` before the bounds."""
    old = DATA / "result-before-bounds.json"
    doc = read_result(old)
    assert "bounds" not in doc and doc["model"] == "dectiger"
    check_result(doc, str(old))
    assert len(result_runs(doc)) == 2
    code, out, err = run_main(["evaluate", "dectiger", old], capsys)
    assert code == 0 and float(out[0]) == pytest.approx(doc["value"], rel=1e-9)


@pytest.mark.slow
def test_decpomdp_plot_draws_an_old_result_file(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    code, out, err = run_main(["plot", DATA / "result-before-bounds.json", "-o", tmp_path / "old.png"], capsys)
    assert code == 0 and (tmp_path / "old.png").stat().st_size > 0, err


# -- in the summary -----------------------------------------------------------------------------
@pytest.mark.slow
def test_decpomdp_solve_prints_the_bounds_after_the_best_value_with_the_files_numbers(tmp_path, capsys):
    path = tmp_path / "p.json"
    code, lines, err = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "2", "--out", path,
                                 "--progress", "lines", "--every", "0"], capsys)
    assert code == 0 and err == ""
    doc = json.loads(path.read_text())
    i = next(k for k, line in enumerate(lines) if line.startswith("best value "))
    assert lines[i] == f"best value {doc['value']:.10g}, policy written to {path}"  # unchanged
    match = LINE.match(lines[i + 1])
    assert match, lines[i + 1]
    mdp, qmdp, fib, gap = map(float, match.groups())
    b = doc["bounds"]
    assert (mdp, qmdp, fib) == pytest.approx((b["mdp"], b["qmdp"], b["fib"]), rel=1e-9)
    assert gap == pytest.approx(b["best"] - doc["value"], rel=1e-9) and gap == pytest.approx(b["gap"], rel=1e-9)
    assert fib <= qmdp <= mdp and doc["value"] <= fib


def test_the_bounds_line_names_what_was_left_out_and_why():
    r = dp.solve(dp.models.dectiger(), nodes=1, restarts=1, max_iter=3, algorithm="em")
    r.bounds = Bounds({"mdp": 200.0, "qmdp": 178.0}, {"fib": "too much work"}, 0.9,
                      {"qmdp": "stopped at the work limit after 3 sweeps of 36 products; at most 1 above the "
                                "converged bound"})
    line = cli._bounds_line(r)
    assert line == (f"upper bounds: mdp 200, qmdp 178 (the optimum lies at most {178.0 - r.value:.10g} above this "
                    "value; qmdp: stopped at the work limit after 3 sweeps of 36 products; at most 1 above the "
                    "converged bound; fib: not computed, too much work)")
    r.bounds = Bounds({}, {n: "no room" for n in NAMES}, 0.9)
    assert cli._bounds_line(r) == "upper bounds: none (mdp, qmdp, fib: not computed, no room)"
    r.bounds = None
    assert cli._bounds_line(r) is None


def test_no_bounds_leaves_them_out_of_the_result_the_file_and_the_summary(tmp_path, capsys):
    path = tmp_path / "p.json"
    code, lines, _ = run_main(["solve", "dectiger", "--nodes", "1", "--restarts", "1", "--max-iter", "3",
                               "--algorithm", "em", "--no-bounds", "--out", path, "--progress", "lines"], capsys)
    assert code == 0 and lines[-1].startswith("best value ")
    assert not any(line.startswith("upper bounds") for line in lines)
    assert "bounds" not in json.loads(path.read_text())
    assert dp.solve(dp.models.dectiger(), nodes=1, restarts=1, max_iter=3, bounds=False).bounds is None


# -- what keeps them from being computed --------------------------------------------------------
@pytest.mark.slow
def test_a_model_too_large_for_the_flat_tables_still_solves_and_says_why(tmp_path, capsys):
    path = tmp_path / "f.json"
    code, lines, err = run_main(["solve", "firefighting:10", "--nodes", "1", "--restarts", "1", "--max-iter", "2",
                                 "--episodes", "10", "--algorithm", "em", "--out", path, "--progress", "lines",
                                 "--every", "0"], capsys)
    assert code == 0, err
    doc = json.loads(path.read_text())
    b = doc["bounds"]
    assert (b["mdp"], b["qmdp"], b["fib"], b["best"], b["gap"]) == (None,) * 5
    assert set(b["missing"]) == set(NAMES)
    assert all("the flat joint tables of firefighting" in reason for reason in b["missing"].values())
    i = next(k for k, line in enumerate(lines) if line.startswith("best value "))
    assert lines[i + 1].startswith("upper bounds: none (mdp, qmdp, fib: not computed, ")
    assert "products per sweep of the flat joint tables of firefighting-10-11-3 exceed a solve's" in lines[i + 1]


def test_bounds_past_a_solve_s_sweep_are_left_out_before_any_table_is_built(monkeypatch):
    calls = []
    monkeypatch.setattr(solve_module, "upper_bounds", lambda *a, **k: calls.append(a))
    m = dp.models.get("firefighting:6")  # 2187 states, 64 joint actions: 306,110,016 products per sweep
    bounds, _ = solve_module.solve_bounds(m, Settings())
    assert calls == [] and bounds.values == {}
    assert all(r.startswith("306,110,016 products per sweep") for r in bounds.missing.values())


def test_bounds_past_the_memory_limit_are_missing_with_the_estimate(monkeypatch):
    m = dp.models.get("meeting:3")  # built first: its flat tables are what the limit refuses
    monkeypatch.setenv("DECPOMDP_MEMORY_LIMIT", "100K")
    bounds, _ = solve_module.solve_bounds(m, Settings())
    assert bounds.values == {} and set(bounds.missing) == set(NAMES)
    assert all("memory limit" in r for r in bounds.missing.values()), bounds.missing


def test_past_the_work_limit_the_bounds_are_missing_and_the_solve_goes_on(monkeypatch):
    monkeypatch.setattr(solve_module, "BOUNDS_WORK", 100)  # less than Dec-Tiger's tables and one sweep
    r = dp.solve(dp.models.dectiger(), nodes=1, restarts=1, max_iter=3, algorithm="em")
    assert r.bounds.values == {} and set(r.bounds.missing) == set(NAMES)
    assert r.bounds.missing["mdp"] == ("the flat tables (108 entries) and one sweep (36 products) take more than the "
                                       "100 products allowed")


def test_at_the_work_limit_an_iteration_stops_and_its_bound_is_looser_but_still_above(monkeypatch, tmp_path):
    m = dp.models.dectiger()
    monkeypatch.setattr(solve_module, "BOUNDS_WORK", 10 ** 5)  # 77 of the fast informed bound's 203 sweeps
    r = dp.solve(m, nodes=1, restarts=1, max_iter=3, algorithm="em")
    tight = upper_bounds(m)
    assert r.bounds.values["mdp"] == tight.values["mdp"] and set(r.bounds.notes) == {"fib"}
    assert tight.values["fib"] < r.bounds.values["fib"] < tight.values["fib"] + 0.119 <= r.bounds.values["qmdp"]
    assert r.bounds.notes["fib"].startswith("stopped at the work limit after 77 sweeps of 1,296 products")
    doc = result_document(r, m)
    assert doc["bounds"]["notes"] == r.bounds.notes and doc["bounds"]["fib"] == r.bounds.values["fib"]


def test_with_the_mdp_iteration_stopped_too_every_bound_is_looser_still_above_and_in_order(monkeypatch):
    m = dp.models.dectiger()
    # Dec-Tiger's tables (108 entries) and 50 sweeps of 36 products: the MDP's iteration stops
    # after 50 of its 203 sweeps, the fast informed bound's after one.
    monkeypatch.setattr(solve_module, "BOUNDS_WORK", 108 + 50 * 36)
    r = dp.solve(m, nodes=1, restarts=1, max_iter=3, algorithm="em")
    tight, b = upper_bounds(m), r.bounds
    assert set(b.notes) == set(NAMES) and b.notes["mdp"].startswith("stopped at the work limit after 50 sweeps of 36 ")
    assert all(b.values[n] > tight.values[n] for n in NAMES)
    assert b.values["mdp"] >= b.values["qmdp"] >= b.values["fib"] >= r.value


@pytest.mark.slow
def test_a_time_limited_solve_computes_its_bounds_first_so_the_deadline_leaves_them_in():
    r = dp.solve(dp.models.dectiger(), nodes=2, restarts=1, max_iter=10 ** 6, tol=-1, algorithm="em",
                 time_limit=0.3)
    assert r.best.stopped == "time_limit"
    untimed = dp.solve(dp.models.dectiger(), nodes=2, restarts=1, max_iter=2, algorithm="em")
    assert r.bounds.values == untimed.bounds.values and r.bounds.missing == {}
    assert r.value <= r.bounds.best


class _Deadline:
    """A clock not yet late when the solve asks, whose deadline has passed when the bounds poll."""

    deadline = 0.0

    def late(self):
        return False


def test_a_deadline_that_passes_while_they_are_computed_cuts_them():
    bounds, interrupted = solve_module.solve_bounds(dp.models.dectiger(), Settings(discount=0.9), _Deadline())
    assert not interrupted and bounds.missing == {n: "the time limit passed" for n in NAMES}


def test_an_interrupt_while_they_are_computed_leaves_them_out_and_marks_the_solve_interrupted():
    with watching(stop=lambda: True):  # a Ctrl-C asked for, reaching into the iteration (decpomdp.runs.poll)
        bounds, interrupted = solve_module.solve_bounds(dp.models.dectiger(), Settings(discount=0.9))
    assert interrupted and bounds.missing == {n: "the solve was interrupted" for n in NAMES}
    bounds, interrupted = solve_module.solve_bounds(dp.models.dectiger(), Settings(), interrupted=True)
    assert interrupted and bounds.values == {}


def test_a_failure_of_the_bounds_is_a_warning_and_a_reason_never_a_failed_solve(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("a bug")

    monkeypatch.setattr(solve_module, "upper_bounds", broken)
    with pytest.warns(BoundsWarning, match="upper bounds of dectiger not computed: RuntimeError: a bug"):
        r = dp.solve(dp.models.dectiger(), nodes=1, restarts=1, max_iter=3, algorithm="em")
    assert r.bounds.missing == {n: "failed: RuntimeError: a bug" for n in NAMES} and np.isfinite(r.value)


# -- they change nothing else -------------------------------------------------------------------
def test_the_bounds_change_nothing_else_in_the_solve(dectiger_solve):
    m, with_bounds = dectiger_solve
    without = solve(m, nodes=2, restarts=2, max_iter=30, seed=0, bounds=False)
    assert without.bounds is None
    assert without.value == with_bounds.value and without.likelihood == with_bounds.likelihood
    for a, b in zip(with_bounds.runs, without.runs):
        assert (a.value, a.planner, a.stopped) == (b.value, b.planner, b.stopped)
        assert [(h.iteration, h.value, h.likelihood, h.phase) for h in a.history] == [
            (h.iteration, h.value, h.likelihood, h.phase) for h in b.history]
    for ca, cb in zip(with_bounds.policy.controllers, without.policy.controllers):
        for name in ca.tables:
            assert np.array_equal(ca.tables[name].data, cb.tables[name].data)


def test_the_bounds_setting_is_checked_and_free_on_resume(tmp_path):
    with pytest.raises(dp.SettingsError, match="bounds must be True or False, got 'no'"):
        Settings(bounds="no")
    with pytest.raises(dp.SettingsError, match="bounds must be True or False, got 1"):
        dp.solve(dp.models.dectiger(), bounds=1)
    old = Settings().to_dict()
    del old["bounds"]  # a checkpoint from before the bounds
    assert Settings.from_dict(old).bounds is True
    # A checkpoint made with the bounds resumes without them (they decide nothing the restarts compute).
    m = dp.models.dectiger()
    path = tmp_path / "ck.json"
    first = solve(m, nodes=1, restarts=1, max_iter=3, algorithm="em", checkpoint=path)
    again = solve(m, Settings.from_dict({**first_settings(path), "bounds": False}), resume=path)
    assert again.bounds is None and again.value == first.value


def first_settings(path) -> dict:
    return json.loads(Path(path).read_text())["settings"]


@pytest.mark.slow
def test_decpomdp_solve_resume_takes_no_bounds(tmp_path, capsys):
    ck = tmp_path / "ck.json"
    code, _, _ = run_main(["solve", "dectiger", "--nodes", "1", "--restarts", "1", "--max-iter", "3", "--algorithm",
                           "em", "--checkpoint", ck, "--progress", "none"], capsys)
    assert code == 0
    code, lines, err = run_main(["solve", "--resume", ck, "--no-bounds", "--progress", "lines"], capsys)
    assert code == 0, err
    assert lines[-1].startswith("best value ") and not any(line.startswith("upper bounds") for line in lines)
