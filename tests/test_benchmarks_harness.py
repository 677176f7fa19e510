"""The benchmarks' harness (``benchmarks/harness.py``) on tiny cases, and the committed results it describes.

The schema of a written results file, the order in which :func:`harness.side_by_side`
runs its cases, CPU against wall time, the thread variables, jobs in processes; every
committed result in ``benchmarks/results`` is in the schema with a command its script
accepts; two scripts' quick modes run.
"""

import datetime
import doctest
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
BENCHMARKS = REPO / "benchmarks"
RESULTS = BENCHMARKS / "results"
sys.path.append(str(BENCHMARKS))

import harness  # noqa: E402

KEYS = {"schema", "benchmark", "command", "commit", "dirty", "date", "machine", "python", "versions", "figures"}


def test_the_harness_examples_hold():
    failed, tried = doctest.testmod(harness)
    assert tried >= 10 and failed == 0


def test_a_written_result_has_the_schema_keys_and_types(tmp_path):
    table = "# Demo\n\n| a | b |\n|---|---|\n| 1 | 2 |"
    paths = harness.write_results("demo", {"rows": [{"a": 1, "b": 2}]}, table, tmp_path / "out", ["--quick", "x y"],
                                  script=BENCHMARKS / "demo.py")
    assert [p.name for p in paths] == ["demo.json", "demo.md"]
    doc = json.loads(paths[0].read_text())
    assert set(doc) == KEYS
    assert doc["schema"] == "decpomdp-benchmark/1" and doc["benchmark"] == "demo"
    assert doc["command"] == "python benchmarks/demo.py --quick 'x y'"
    assert doc["commit"] is None or re.fullmatch(r"[0-9a-f]{40}", doc["commit"])
    assert doc["dirty"] in (True, False, None)
    date = datetime.datetime.fromisoformat(doc["date"])
    assert date.utcoffset() == datetime.timedelta(0)
    machine = doc["machine"]
    assert isinstance(machine["cpus"], int) and machine["cpus"] >= 1
    assert isinstance(machine["platform"], str) and isinstance(machine["processor"], str)
    assert len(machine["load_average"]) == 3 and all(isinstance(x, float) for x in machine["load_average"])
    assert machine["threads"] == {v: os.environ[v] for v in harness.THREAD_VARIABLES}
    assert re.fullmatch(r"\d+\.\d+\.\d+\S*", doc["python"])
    assert set(doc["versions"]) == {"decpomdp", "numpy", "scipy", "opt_einsum", "networkx"}
    assert all(isinstance(v, str) for v in doc["versions"].values())  # all installed here
    assert doc["figures"] == {"rows": [{"a": 1, "b": 2}]}
    md = paths[1].read_text().splitlines()
    assert md[0] == "# Demo"
    facts = "\n".join(md[1:8])
    for fact in (f"command: `{doc['command']}`", f"date: {doc['date']}", f"Python {doc['python']}",
                 f"numpy {doc['versions']['numpy']}"):
        assert fact in facts
    assert md[-1] == "| 1 | 2 |"
    assert harness.figures(paths[0]) == doc["figures"]
    assert harness.figures({"rows": [1]}) == {"rows": [1]}  # a file from before the harness


def test_side_by_side_interleaves_the_cases_round_robin():
    order = []

    def case(name):
        return lambda: order.append(name) or name

    times = harness.side_by_side({"a": case("a"), "b": case("b"), "c": case("c")}, repeats=2, rounds=3,
                                 baseline="b")
    assert "".join(order) == "abc" + "aabbcc" * 3  # a warm-up call each, then the rounds
    assert list(times) == ["a", "b", "c"]
    for name, t in times.items():
        assert len(t.cpu) == len(t.wall) == 6 and t.values == [name] * 6
        assert t.best_wall <= t.median_wall and t.best_cpu <= t.median_cpu
    assert times["b"].ratio_wall == 1.0 and times["b"].ratio_cpu == 1.0
    assert times["a"].ratio_wall == pytest.approx(times["a"].median_wall / times["b"].median_wall)

    order.clear()
    harness.side_by_side({"a": case("a"), "b": case("b")}, repeats=1, rounds=2, warmup=False)
    assert "".join(order) == "abab"
    with pytest.raises(ValueError, match="baseline"):
        harness.side_by_side({"a": case("a")}, baseline="z")


def test_side_by_side_stops_starting_rounds_past_the_budget():
    order = []
    harness.side_by_side({"a": lambda: order.append("a") or time.sleep(0.02)}, repeats=1, rounds=50, warmup=False,
                         budget=0.05, min_rounds=2)
    assert 2 <= len(order) < 10


@pytest.mark.slow
def test_a_sleeping_call_takes_wall_time_but_almost_no_cpu_time():
    t = harness.timed(time.sleep, 0.2)
    assert t.wall >= 0.2
    assert t.cpu < 0.05 < 0.2 <= t.wall
    times = harness.side_by_side({"sleep": lambda: time.sleep(0.05)}, repeats=2, rounds=1)["sleep"]
    assert times.median_wall >= 0.05 and times.median_cpu < 0.02


@pytest.mark.slow
def test_importing_the_harness_sets_the_thread_variables_unless_set():
    probe = ("import sys; sys.path.insert(0, 'benchmarks'); import harness, os, json; "
             "print(json.dumps([{v: os.environ.get(v) for v in harness.THREAD_VARIABLES}, 'numpy' in sys.modules, "
             "harness.command(['--quick'], 'benchmarks/x.py')]))")
    env = {k: v for k, v in os.environ.items() if k not in harness.THREAD_VARIABLES}
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, env=env, capture_output=True, text=True, check=True)
    threads, numpy_loaded, command = json.loads(out.stdout)
    assert threads == dict.fromkeys(harness.THREAD_VARIABLES, "1")
    assert not numpy_loaded  # the harness imports no numpy: a script's own import comes after the variables
    assert command == "python benchmarks/x.py --quick"
    env["OPENBLAS_NUM_THREADS"] = "4"
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, env=env, capture_output=True, text=True, check=True)
    threads, _, command = json.loads(out.stdout)
    assert threads["OPENBLAS_NUM_THREADS"] == "4" and threads["OMP_NUM_THREADS"] == "1"
    assert command == "OPENBLAS_NUM_THREADS=4 python benchmarks/x.py --quick"  # the command says so


@pytest.mark.slow
def test_jobs_run_in_processes_side_by_side_or_each_in_a_fresh_one():
    seen = []
    results = harness.in_processes(pow, [(2, 3), (3, 2), (2, 5)], workers=2, on_result=lambda job, r: seen.append(r))
    assert results == [8, 9, 32] and sorted(seen) == [8, 9, 32]
    pids = harness.in_processes(os.getpid, [(), ()], workers=1, fresh=True)
    assert len(set(pids)) == 2 and os.getpid() not in pids
    assert harness.in_processes(pow, [(2, 2)], workers=1) == [4]  # in this process


def test_quick_defaults_apply_only_to_options_not_given():
    p = harness.parser("A benchmark.", out="somewhere", repeats=9, rounds=3)
    p.add_argument("--models", nargs="+", default=["a", "b"])
    args = harness.quick_defaults(p, harness.parse_args(p, ["--quick", "--rounds", "5"]), models=["a"], rounds=1,
                                  repeats=1)
    assert (args.models, args.rounds, args.repeats, args.out) == (["a"], 5, 1, None)  # --quick writes nothing
    args = harness.quick_defaults(p, harness.parse_args(p, []), models=["a"])
    assert args.models == ["a", "b"] and args.out == Path("somewhere")


def committed_results():
    return sorted(RESULTS.glob("*.json"))


@pytest.mark.parametrize("path", committed_results(), ids=lambda p: p.name)
def test_every_committed_result_is_in_the_schema_with_its_command(path):
    doc = json.loads(path.read_text())
    assert set(doc) == KEYS and doc["schema"] == harness.SCHEMA
    assert doc["benchmark"] == path.stem
    assert re.fullmatch(r"[0-9a-f]{40}", doc["commit"]) and datetime.datetime.fromisoformat(doc["date"])
    script = re.match(r"python (benchmarks/\w+\.py)( |$)", doc["command"])
    assert script and (REPO / script.group(1)).is_file(), doc["command"]
    md = path.with_suffix(".md")
    if md.exists():
        head = md.read_text().splitlines()[:8]
        assert f"- command: `{doc['command']}`" in head and f"- commit: `{doc['commit']}`" in "\n".join(head)


def test_every_committed_command_is_accepted_by_its_script(capsys):
    """Each recorded command's arguments parse (``--help`` after them exits 0 once they did)."""
    import importlib.util

    commands = {json.loads(p.read_text())["command"] for p in committed_results()}
    for command in sorted(commands):
        words = command.split()
        script = BENCHMARKS / Path(words[1]).name
        spec = importlib.util.spec_from_file_location(f"bench_{script.stem}", script)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        with pytest.raises(SystemExit) as stop:
            module.main(words[2:] + ["--help"])
        assert stop.value.code == 0, command
    capsys.readouterr()


def run_script(*args, timeout=60):
    return subprocess.run([sys.executable, *map(str, args)], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.slow
def test_a_timing_script_quick_mode_writes_its_results(tmp_path):
    out = run_script(BENCHMARKS / "evaluation_speed.py", "--quick", "--out", tmp_path)
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "evaluation_speed.json").read_text())
    assert set(doc) == KEYS and doc["command"] == f"python benchmarks/evaluation_speed.py --quick --out {tmp_path}"
    assert {r["model"] for r in doc["figures"]} == {"dectiger", "broadcast"}
    assert all(r["calls"] == 2 and r["median_wall"] > 0 and r["median_cpu"] > 0 for r in doc["figures"])
    assert (tmp_path / "evaluation_speed.md").read_text().startswith("# Exact evaluation")


@pytest.mark.slow
def test_the_behaviour_fingerprint_quick_mode_reads_the_committed_file():
    out = run_script(BENCHMARKS / "behaviour.py", "--quick", "--compare", RESULTS / "behaviour-before-planners.json")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "2 of 2 solves unchanged" in out.stdout
