"""Planners as plug-ins: a planner from outside the package runs through the solver like EM does.

The planners live in a module written to a temporary directory and put on
``sys.path`` (not inside ``decpomdp/``), as a researcher's own code would be.
Each test checks numbers against ``dp.evaluate`` or against the same solve
run another way (sequentially, resumed, on workers).
"""

import importlib
import json
import re
import subprocess
import sys
import time

import numpy as np
import pytest

import decpomdp as dp
from builders import CtrlC
from decpomdp import cli
from decpomdp.planners import Context, PlannerError, run_planner
from decpomdp.runs import StopReason

PLANNERS = '''
import time

import decpomdp as dp


def random_search(context):
    """Yield 12 random deterministic controllers (every one: the solver keeps the best)."""
    for _ in range(12):
        yield dp.planners.round_policy(dp.random_policy(context.model, context.settings.nodes, seed=context.rng))


def one_policy(context):
    return dp.random_policy(context.model, 1, seed=context.rng)


def endless(context):
    while True:
        time.sleep(0.02)
        yield dp.random_policy(context.model, 1, seed=context.rng)


def fails_at_restart_1(context):
    if context.restart == 1:
        raise ZeroDivisionError("boom")
    return dp.random_policy(context.model, 1, seed=context.rng)


def wrong_model_at_restart_1(context):
    if context.restart == 1:
        return dp.random_policy(dp.models.broadcast_channel(), 1, seed=0)  # 2 actions, not 3
    return dp.random_policy(context.model, 1, seed=context.rng)


def nothing(context):
    return None


def not_a_policy(context):
    return 42
'''

NAMES = {"outside-search": "random_search", "outside-one": "one_policy", "outside-endless": "endless",
         "outside-fails": "fails_at_restart_1", "outside-wrong": "wrong_model_at_restart_1",
         "outside-nothing": "nothing", "outside-number": "not_a_policy"}


@pytest.fixture
def outside(tmp_path, monkeypatch):
    """The module of planners, importable from a directory outside the package, registered by name."""
    (tmp_path / "outside_planners.py").write_text(PLANNERS)
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("outside_planners")
    for name, function in NAMES.items():
        dp.register_planner(name, getattr(module, function))
    yield module
    for name in NAMES:
        dp.planners.unregister_planner(name)
    sys.modules.pop("outside_planners", None)


def _rows(run):
    return [(r.iteration, r.likelihood, r.value, r.e_steps, r.phase) for r in run.history]


MODEL = dp.models.dectiger()


@pytest.mark.slow
def test_a_registered_planner_s_values_are_evaluate_s_and_workers_change_nothing(outside):
    fields = dict(algorithm="outside-search", nodes=2, restarts=3, seed=4)
    here = dp.solve(MODEL, **fields)
    assert [r.restart for r in here.runs] == [0, 1, 2] and all(r.planner == "outside-search" for r in here.runs)
    for run in here.runs:
        assert run.value == pytest.approx(dp.evaluate(MODEL, run.policy), abs=1e-12)
        assert run.value == max(r.value for r in run.history) and len(run.history) == 12
        assert run.stopped == StopReason.FINISHED and run.state is None
        assert {r.phase for r in run.history} == {"outside-search"}
    assert here.value == max(r.value for r in here.runs) == pytest.approx(dp.evaluate(MODEL, here.policy), abs=1e-12)
    there = dp.solve(MODEL, **fields, workers=2)
    assert [_rows(r) for r in there.runs] == [_rows(r) for r in here.runs]
    assert [r.value for r in there.runs] == [r.value for r in here.runs]


def test_a_planner_s_restarts_do_not_depend_on_how_many_there_are(outside):
    three = dp.solve(MODEL, algorithm="outside-search", nodes=2, restarts=3, seed=4)
    five = dp.solve(MODEL, algorithm="outside-search", nodes=2, restarts=5, seed=4)
    assert [_rows(r) for r in five.runs[:3]] == [_rows(r) for r in three.runs]
    assert _rows(five.runs[3]) != _rows(five.runs[4])  # each restart draws from its own seed


def test_a_registered_planner_checkpoints_and_resumes_to_the_uninterrupted_result(outside, tmp_path):
    fields = dict(algorithm="outside-search", nodes=2, restarts=3, seed=1)
    full = dp.solve(MODEL, **fields)
    path = tmp_path / "ck.json"

    cut = dp.solve(MODEL, **fields, checkpoint=path, callback=CtrlC(1, 5))
    assert cut.interrupted and [r.restart for r in cut.runs] == [0, 1]
    assert cut.runs[1].stopped == StopReason.INTERRUPTED and len(cut.runs[1].history) == 6
    assert cut.runs[1].value == pytest.approx(dp.evaluate(MODEL, cut.runs[1].policy), abs=1e-12)
    saved = json.loads(path.read_text())
    assert [f["restart"] for f in saved["finished"]] == [0] and saved["finished"][0]["planner"] == "outside-search"
    again = dp.solver.resume(MODEL, path)
    assert [_rows(r) for r in again.runs] == [_rows(r) for r in full.runs]
    assert again.value == full.value
    there = dp.solver.resume(MODEL, path, workers=2)  # the checkpoint is complete now: nothing to rerun
    assert [r.value for r in there.runs] == [r.value for r in full.runs]


@pytest.mark.slow
def test_the_time_limit_stops_pulling_and_keeps_the_best_so_far(outside):
    for workers in (1, 2):
        began = time.perf_counter()
        r = dp.solve(MODEL, algorithm="outside-endless", restarts=2, time_limit=1.0, workers=workers)
        assert time.perf_counter() - began < 1.0 + 12  # worker processes take seconds to start on a loaded machine
        assert r.runs and all(run.stopped == StopReason.TIME_LIMIT for run in r.runs)
        assert all(len(run.history) >= 1 for run in r.runs)
        assert r.value == pytest.approx(dp.evaluate(MODEL, r.policy), abs=1e-12)


def test_a_planner_returning_one_policy_has_one_record(outside):
    r = dp.solve(MODEL, algorithm="outside-one", restarts=2, seed=0)
    assert [len(run.history) for run in r.runs] == [1, 1]
    assert [run.value for run in r.runs] == [dp.evaluate(MODEL, run.policy) for run in r.runs]


@pytest.mark.slow
@pytest.mark.parametrize("name,message", [
    ("outside-fails", r"planner 'outside-fails' at restart 1 failed: ZeroDivisionError: boom \(at .*outside_planners"),
    ("outside-wrong", r"planner 'outside-wrong' at restart 1 returned a policy that does not fit model dectiger"),
])
@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_planner_names_itself_and_the_restart_and_the_others_are_kept(outside, name, message, workers,
                                                                               tmp_path):
    path = tmp_path / "ck.json"
    with pytest.raises(PlannerError, match=message) as info:
        dp.solve(MODEL, algorithm=name, restarts=3, seed=0, workers=workers, checkpoint=path)
    kept = info.value.result
    assert [r.restart for r in kept.runs] == [0, 2] and list(info.value.failures) == [1]
    assert all(r.value == dp.evaluate(MODEL, r.policy) for r in kept.runs)
    assert "the other 2 restarts' results are kept" in str(info.value)
    assert [f["restart"] for f in json.loads(path.read_text())["finished"]] == [0, 2]


@pytest.mark.parametrize("name,message", [
    ("outside-nothing", "planner 'outside-nothing' at restart 0 returned nothing"),
    ("outside-number", "planner 'outside-number' at restart 0 returned a int, not a JointPolicy"),
])
def test_a_planner_returning_no_policy_is_refused(outside, name, message):
    with pytest.raises(PlannerError, match=message) as info:
        dp.solve(MODEL, algorithm=name, restarts=2)
    assert info.value.result is None and "no restart has a result" in str(info.value)


def test_unknown_and_reserved_names_are_clear_errors():
    with pytest.raises(dp.SettingsError, match=r"unknown planner or algorithm 'nope'; known: .*em, improve"):
        dp.solve(MODEL, algorithm="nope")
    with pytest.raises(PlannerError, match="'pipeline' is a built-in planner or schedule"):
        dp.register_planner("pipeline", lambda c: None)
    with pytest.raises(PlannerError, match="is not callable"):
        dp.register_planner("not-callable", 3)
    with pytest.raises(PlannerError, match="a planner's name must be"):
        dp.register_planner("has space", lambda c: None)
    dp.register_planner("twice", lambda c: None)
    try:
        with pytest.raises(PlannerError, match="registered already; pass replace=True"):
            dp.register_planner("twice", lambda c: None)
        dp.register_planner("twice", print, replace=True)
    finally:
        dp.planners.unregister_planner("twice")


@pytest.mark.slow
def test_a_lambda_runs_on_workers_by_value(monkeypatch):
    """A planner pickle cannot send by reference (a lambda, a notebook's function) goes by value
    with cloudpickle; without cloudpickle the error says what to do, before any work."""
    pytest.importorskip("cloudpickle")
    dp.register_planner("a-lambda", lambda c: dp.random_policy(c.model, 1, seed=c.rng))
    try:
        here = dp.solve(MODEL, algorithm="a-lambda", restarts=2, seed=3)
        there = dp.solve(MODEL, algorithm="a-lambda", restarts=2, seed=3, workers=2)
        assert [r.value for r in there.runs] == [r.value for r in here.runs]
        monkeypatch.setattr(dp.solver.parallel, "_cloudpickle", lambda: None)
        with pytest.raises(PlannerError, match="'a-lambda' cannot be sent to worker processes"):
            dp.solve(MODEL, algorithm="a-lambda", restarts=2, workers=2)
    finally:
        dp.planners.unregister_planner("a-lambda")


def test_the_context_gives_what_the_protocol_promises():
    settings = dp.Settings(nodes=2, seed=9, method="series")
    seen = {}

    def look(context):
        seen.update(model=context.model, settings=context.settings, restart=context.restart,
                    deadline=context.deadline, first=context.rng.random())
        policy = dp.random_policy(context.model, 2, seed=context.rng)
        seen["value"] = context.evaluate(policy)
        seen["plan"] = context.engines.plan(context.model, policy).name
        return policy

    ctx = Context(MODEL, settings, 3, dp.solver.restart_seed(9, 3), name="look")
    run = run_planner(look, ctx)
    assert seen["model"] is MODEL and seen["settings"] is settings and seen["restart"] == 3
    assert seen["deadline"] is None and seen["plan"] == "series"
    assert seen["first"] == np.random.default_rng(np.random.SeedSequence(9).spawn(4)[3]).random()
    assert seen["value"] == pytest.approx(dp.evaluate(MODEL, run.policy), abs=1e-10)
    assert run.seed == (9, 3) and run.restart == 3 and run.planner == "look"


ENTRY_POINT_MODULE = '''
import decpomdp as dp


def plugin_search(context):
    for _ in range(4):
        yield dp.random_policy(context.model, 1, seed=context.rng)
'''


@pytest.fixture
def installed_plugin(tmp_path, monkeypatch):
    """A distribution on sys.path declaring a planner under the decpomdp.planners entry points."""
    (tmp_path / "decpomdp_test_plugin.py").write_text(ENTRY_POINT_MODULE)
    info = tmp_path / "decpomdp_test_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: decpomdp-test-plugin\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[decpomdp.planners]\nplugin-search = decpomdp_test_plugin:plugin_search\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    yield tmp_path
    dp.planners.registry._LOADED.pop("plugin-search", None)
    sys.modules.pop("decpomdp_test_plugin", None)


def test_an_installed_planner_is_found_through_its_entry_point(installed_plugin):
    assert "plugin-search" in dp.planner_names() and "decpomdp_test_plugin" not in sys.modules
    r = dp.solve(MODEL, algorithm="plugin-search", restarts=2, seed=0)
    assert [len(run.history) for run in r.runs] == [4, 4]
    assert r.value == dp.evaluate(MODEL, r.policy)


@pytest.mark.slow
def test_the_command_line_lists_and_runs_an_installed_planner(installed_plugin, tmp_path):
    env = {**__import__("os").environ, "PYTHONPATH": str(installed_plugin)}
    shown = subprocess.run([sys.executable, "-m", "decpomdp.cli", "solve", "--help"], capture_output=True, text=True,
                           env=env, timeout=120)
    assert shown.returncode == 0 and "plugin-search" in shown.stdout and "open-loop" in shown.stdout
    out = tmp_path / "r.json"
    done = subprocess.run([sys.executable, "-m", "decpomdp.cli", "solve", "dectiger", "--algorithm", "plugin-search",
                           "--restarts", "2", "--out", str(out), "--quiet"], capture_output=True, text=True, env=env,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert [r["planner"] for r in doc["restarts"]] == ["plugin-search"] * 2
    assert doc["value"] == pytest.approx(dp.evaluate(MODEL, dp.JointPolicy.load(out)), abs=1e-12)


def test_the_command_line_refuses_an_unknown_algorithm(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["solve", "dectiger", "--algorithm", "nope"])
    assert info.value.code == 2 and "invalid choice: 'nope'" in capsys.readouterr().err


def test_the_command_line_reports_a_failing_planner_and_writes_the_others(outside, tmp_path, capsys):
    out = tmp_path / "r.json"
    code = cli.main(["solve", "dectiger", "--algorithm", "outside-fails", "--restarts", "3", "--out", str(out),
                     "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "planner 'outside-fails' at restart 1 failed: ZeroDivisionError: boom" in err
    doc = json.loads(out.read_text())
    assert [r["restart"] for r in doc["restarts"]] == [0, 2]
    assert doc["value"] == pytest.approx(dp.evaluate(MODEL, dp.JointPolicy.load(out)), abs=1e-12)


@pytest.mark.slow
def test_every_built_in_planner_runs_by_name():
    m = dp.models.get("meeting")
    for name in dp.planner_names():
        if name in ("baseline", "transfer"):
            continue  # a family's own policy, a family's smaller member: checked on the families below
        r = dp.solve(m, algorithm=name, nodes=2, restarts=1, max_iter=30)
        assert r.runs[0].planner in (name, "improve")  # the periodic start falls back to improve where MBDP cannot run
        assert r.value == pytest.approx(dp.evaluate(m, r.policy), abs=1e-9), name
    base = dp.solve(dp.models.get("firefighting:2"), algorithm="baseline", restarts=1)
    assert base.value == dp.evaluate(dp.models.get("firefighting:2"), dp.planners.baseline_policy("firefighting:2"))
    with pytest.raises(PlannerError, match="planner 'baseline' at restart 0 failed: PolicyError: no baseline"):
        dp.solve(MODEL, algorithm="baseline", restarts=1)
    tiger = dp.models.get("dectiger:3")
    r = dp.solve(tiger, algorithm="transfer", nodes=2, restarts=1, max_iter=30)
    assert r.runs[0].planner == "transfer" and r.value == pytest.approx(dp.evaluate(tiger, r.policy), abs=1e-9)
    with pytest.raises(PlannerError, match="model meeting has no smaller member of a built-in family"):
        dp.solve(m, algorithm="transfer", restarts=1)


@pytest.mark.slow
def test_the_example_planner_is_one_file_and_runs_on_two_workers(tmp_path):
    """examples/random_search.py: a planner in under 40 lines, registered and run with restarts on
    two workers; its printed best equals dp.evaluate's."""
    from conftest import REPO

    script = REPO / "examples" / "random_search.py"
    source = script.read_text()
    planner = source[source.index("def random_search"):source.index('if __name__ == "__main__"')].strip()
    assert len(planner.splitlines()) < 40 and len(source.splitlines()) < 40
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    last = done.stdout.strip().splitlines()[-1]
    best, evaluated = (float(x) for x in re.findall(r"-?\d+\.\d+", last))
    assert best == pytest.approx(evaluated, abs=1e-4)
