"""What the README promises and no other test checked (issue 16, item 9).

The ``simulate`` command; exit status 3 and DOT output without matplotlib;
the tqdm progress bar; the floor's formula and that a zero cannot come back
at floor 0; no underflow at discounts near 1; random-greedy contraction
plans reproducible across processes; Ctrl-C with ``--workers``; Theorem 1
with several reward factors; one of the paper's values.
"""

import json
import os
import re
import runpy
import signal
import subprocess
import sys
import time
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

import decpomdp as dp
from decpomdp import cli
from decpomdp.dbn import contraction
from decpomdp.em import m_step, normalize_counts, run_em
from decpomdp.inference import reference_value, reward_scale
from decpomdp.inference.engines.general import SeriesEngine
from decpomdp.models.builtins.sensors import sensor_network
from references import Enumeration

REPO = Path(__file__).resolve().parent.parent
LISTEN = dp.JointPolicy([dp.FSC.deterministic([0], [[0, 0]], 3)] * 2)  # Dec-Tiger: both always listen


def run_main(argv, capsys):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def env_with_repo():
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


# -- the simulate command ----------------------------------------------------------------------
SIMULATED = re.compile(r"^mean (\S+) \+- (\S+) \(95% interval; (\d+) episodes, horizon (\d+)\)$")


def test_simulate_command_prints_the_monte_carlo_value(tmp_path, capsys):
    LISTEN.save(tmp_path / "listen.json")
    # Listening costs 2 a step: the return of every episode is -2 (1 - g^H) / (1 - g).
    for discount, horizon in ((0.9, 88), (0.5, 14)):  # the smallest H with g^H < 1e-4
        code, out, err = run_main(["simulate", "dectiger", tmp_path / "listen.json", "--episodes", "50",
                                   "--discount", discount], capsys)
        assert code == 0 and err == ""
        mean, half, episodes, h = SIMULATED.match(out.strip()).groups()
        assert (int(episodes), int(h)) == (50, horizon) and float(half) < 1e-12  # every episode the same
        assert mean == f"{-2 * (1 - discount**horizon) / (1 - discount):.6g}"
    code, out, _ = run_main(["simulate", "dectiger", tmp_path / "listen.json", "--horizon", "3"], capsys)
    assert code == 0 and SIMULATED.match(out.strip()).group(1) == f"{-2 * (1 + 0.9 + 0.81):.6g}" == "-5.42"

    m = dp.models.recycling_robots()
    policy = dp.random_policy(m, nodes=2, seed=3)
    policy.save(tmp_path / "random.json")
    code, out, _ = run_main(["simulate", "recycling", tmp_path / "random.json", "--episodes", "5000",
                             "--seed", "5"], capsys)
    mean, half, episodes, h = SIMULATED.match(out.strip()).groups()
    exact = dp.evaluate(m, policy)
    lo, hi = m.reward_range()
    truncation = m.discount ** int(h) * max(abs(lo), abs(hi)) / (1 - m.discount)
    assert int(episodes) == 5000 and 0 < float(half) < 1
    assert abs(float(mean) - exact) <= 2 * float(half) + truncation
    # The seed makes it reproducible: the API's numbers, printed; "+-" is the 95% interval's half-width,
    # as in evaluate --episodes and the solve's estimate.
    api = dp.simulate(m, policy, episodes=5000, seed=5)
    assert (mean, half) == (f"{api.mean:.6g}", f"{1.96 * api.stderr:.3g}")


# -- without matplotlib -------------------------------------------------------------------------
NO_MATPLOTLIB = """
import io, json, sys
from contextlib import redirect_stderr, redirect_stdout
sys.modules["matplotlib"] = None   # import matplotlib -> ImportError
from decpomdp import cli
results = []
for argv in json.loads(sys.argv[1]):
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = cli.main(argv)
    results.append([code, out.getvalue(), err.getvalue()])
print(json.dumps(results))
"""


@pytest.mark.slow
def test_without_matplotlib_pictures_exit_with_status_3_and_dot_still_works(tmp_path, capsys):
    assert run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "1", "--max-iter", "5", "--quiet",
                     "--out", tmp_path / "r.json"], capsys)[0] == 0
    commands = [["draw", "dectiger", "-o", str(tmp_path / "dbn.png")],
                ["draw", str(tmp_path / "r.json"), "-o", str(tmp_path / "fsc.png")],
                ["plot", str(tmp_path / "r.json"), "-o", str(tmp_path / "r.png")],
                ["draw", "dectiger", "-o", "-"],
                ["draw", str(tmp_path / "r.json"), "-o", str(tmp_path / "fsc.dot")]]
    done = subprocess.run([sys.executable, "-c", NO_MATPLOTLIB, json.dumps(commands)], cwd=tmp_path,
                          env=env_with_repo(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    (c1, _, e1), (c2, _, e2), (c3, _, e3), (c4, dot, e4), (c5, _, e5) = json.loads(done.stdout)
    assert (c1, c2, c3) == (cli.EXIT_DEPENDENCY,) * 3 == (3,) * 3
    for err in (e1, e2, e3):
        assert "needs matplotlib (pip install 'decpomdp[plot]')" in err and "Traceback" not in err
    assert "or write DOT with -o FILE.dot" in e1
    assert not any((tmp_path / name).exists() for name in ("dbn.png", "fsc.png", "r.png"))
    assert (c4, e4, c5, e5) == (0, "", 0, "")
    from decpomdp.draw import dbn_dot, policy_dot

    m = dp.models.dectiger()
    assert dot == dbn_dot(m) and dot.startswith("digraph dbn {") and dot.count(" -> ") == 12
    written = (tmp_path / "fsc.dot").read_text()
    assert written == policy_dot(dp.JointPolicy.load(tmp_path / "r.json"), m, 0.01)
    assert "subgraph cluster_agent1" in written and "listen" in written


# -- the tqdm bar -------------------------------------------------------------------------------
def test_the_readme_lists_every_exit_status():
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    listed = re.search(r"Exit status: (.*?)\.\n", readme, re.S).group(1)
    codes = [int(c) for c in re.findall(r"^  (\d+) ", cli.EXIT_STATUS_HELP, re.M)]
    assert codes == [0, 1, 2, 3, 130, 141]
    assert [int(c) for c in re.findall(r"(?:^|, )(\d+) ", " ".join(listed.split()))] == codes


def test_progress_bar_counts_restarts_on_stderr_and_keeps_messages_on_stdout(tmp_path, capsys):
    pytest.importorskip("tqdm")
    code, out, err = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "3", "--max-iter", "40",
                               "--tol", "-1", "--progress", "bar", "--out", tmp_path / "r.json"], capsys)
    assert code == 0
    doc = json.loads((tmp_path / "r.json").read_text())
    # The bar: the model's name, restarts done out of 3, the best value in its postfix.
    bar = err.replace("\r", "\n")
    assert re.search(r"dectiger: 100%\|.*\| 3/3 ", bar), err
    assert re.search(r"dectiger:\s+0%\|.*\| 0/3 ", bar), err
    best = [float(v) for v in re.findall(r"best (-?[\d.]+(?:e[-+]?\d+)?)", bar)]
    assert best and best[-1] == pytest.approx(doc["value"], rel=1e-7)
    # Messages go to stdout, written above the bar, not as progress lines.
    lines = out.splitlines()
    assert not any(re.match(r"^restart \d+ iteration", line) for line in lines)
    finished = [re.match(r"^restart (\d): value (\S+) after .* \((\S+), (\S+)\)$", line) for line in lines]
    finished = [f for f in finished if f]
    assert [int(f.group(1)) for f in finished] == [0, 1, 2]
    assert [f.group(3) for f in finished] == [r["planner"] for r in doc["restarts"]] == ["improve", "periodic", "mealy"]
    assert [f.group(4) for f in finished] == [r["stopped"] for r in doc["restarts"]]
    assert [float(f.group(2)) for f in finished] == pytest.approx([r["value"] for r in doc["runs"]], rel=1e-9)
    assert lines[-1].startswith(f"best value {doc['value']:.10g}, policy written to")


# -- the floor ----------------------------------------------------------------------------------
def test_floor_mixes_every_distribution_with_the_uniform_one_by_the_formula():
    from decpomdp.dbn import Factor

    t = Factor([[0.5, 0.5], [0.3, 0.7]], ["n", "a"], children=["a"])
    counts = np.array([[3.0, 1.0], [0.0, 0.0]])
    # (p + eps) / (1 + k eps), k = 2; an unreached row keeps its distribution first.
    np.testing.assert_allclose(normalize_counts(counts, t, floor=0.1),
                               [[0.85 / 1.2, 0.35 / 1.2], [0.4 / 1.2, 0.8 / 1.2]], rtol=0, atol=1e-15)
    m = dp.models.dectiger()
    policy = dp.random_policy(m, nodes=3, seed=4)
    e = dp.e_step(m, policy)
    eps = 1e-2
    new = m_step(policy, e.counts, floor=eps)
    for c, old, counts in zip(new.controllers, policy.controllers, e.counts):
        for name, axis, k in (("nu", (0,), 3), ("pi", (1,), 3), ("lam", (2,), 3)):
            p = counts[name] / counts[name].sum(axis=axis, keepdims=True)
            np.testing.assert_allclose(c.tables[name].data, (p + eps) / (1 + k * eps), rtol=0, atol=1e-14)


def test_a_zero_cannot_come_back_at_floor_0_and_comes_back_with_a_floor():
    m = dp.models.dectiger()
    start = dp.random_policy(m, nodes=2, seed=1)
    c = start.controllers[0]
    pi = c.pi.copy()
    pi[0] = [0.0, 0.5, 0.5]  # node 0 of agent 1 never listens
    lam = c.lam.copy()
    lam[1, 0] = [1.0, 0.0]  # node 1 hearing left never moves to node 1
    start = dp.JointPolicy([c.with_tables({"pi": pi, "lam": lam}), start.controllers[1]])
    plain = run_em(m, start, max_iter=30, tol=-1, accelerate="none")  # EM's own map
    floored = run_em(m, start, max_iter=30, tol=-1, floor=1e-3, accelerate="none")
    # EM multiplies by the old parameter: a zero stays exactly zero.
    assert plain.policy.controllers[0].pi[0, 0] == 0.0 and plain.policy.controllers[0].lam[1, 0, 1] == 0.0
    assert plain.value > dp.evaluate(m, start)
    # With a floor every entry is at least eps / (1 + k eps).
    for table in (floored.policy.controllers[0].pi, floored.policy.controllers[0].lam):
        assert table.min() >= 1e-3 / (1 + 3e-3) - 1e-15
    assert floored.policy.controllers[0].pi[0, 0] > 1e-3 / (1 + 3e-3)  # listening comes back above the floor


def test_the_floor_holds_under_the_squarem_accelerator():
    m = dp.models.dectiger()
    eps = 1e-3
    r = run_em(m, dp.random_policy(m, nodes=2, seed=0), max_iter=100, tol=-1, floor=eps, accelerate="squarem")
    for c in r.policy.controllers:
        for name, k in (("nu", 2), ("pi", 3), ("lam", 2)):
            assert c.tables[name].data.min() >= eps / (1 + k * eps) - 1e-15, name


# -- discounts near 1 -----------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("method", ["dense", "series"])
def test_no_underflow_at_a_discount_near_one(method):
    m = dp.models.dectiger()
    gamma = 0.999
    # Always listening: -2 a step, V = -2 / (1 - g) = -2000, L = (-2 + 101) / 121.
    e = dp.e_step(m, LISTEN, discount=gamma, method=method)
    tol = 1e-12 if method == "dense" else SeriesEngine.tol
    assert e.likelihood == pytest.approx(99 / 121, abs=tol)
    assert e.value == pytest.approx(-2000.0, abs=tol * 121 / (1 - gamma) + 1e-9)
    for per_agent in e.counts:
        for c in per_agent.values():
            assert np.all(np.isfinite(c)) and c.min() >= 0
    policy = dp.random_policy(m, nodes=2, seed=3)
    exact = reference_value(m, policy, discount=gamma)
    assert dp.evaluate(m, policy, discount=gamma, method=method) == pytest.approx(exact, rel=1e-9)
    if method == "series":
        return  # 23,000 propagation steps per E-step: the hand-derived case above suffices
    e = dp.e_step(m, policy, discount=gamma, method=method)
    assert e.value == pytest.approx(exact, abs=tol * 121 / (1 - gamma) + 1e-9)
    # Counts are finite, nonnegative and the M-step improves.
    for per_agent in e.counts:
        for c in per_agent.values():
            assert np.all(np.isfinite(c)) and c.min() >= 0 and c.sum() > 0
    assert dp.evaluate(m, m_step(policy, e.counts), discount=gamma) > exact


# -- contraction plans reproducible across processes -----------------------------------------------
#: The planned contraction of one E-step term of Dec-Tiger with 4 agents: 15 operands.
PLAN_SCRIPT = """
import json
import decpomdp as dp
from decpomdp.dbn import Slot, contraction
from decpomdp.inference.policy_network import compile_network
m = dp.models.dectiger(4)
net = compile_network(m, dp.random_policy(m, nodes=2, seed=0))
operands = ([Slot(net.state_inds, net.shape, "alpha")] + list(m.transitions) + list(m.observations)
            + net.step_slots + [Slot(net.next_inds, net.shape, "beta")])
"""
PRINT_PLAN = """
tree = contraction.ContractionTree(operands, (), contraction.choose_optimizer(len(operands)))
print(json.dumps({"n": len(operands), "cost": tree.cost, "steps": [[list(ins), out] for ins, out, _ in tree.steps]}))
"""
PRINT_SOLVE = """
r = dp.solve(m, nodes=2, restarts=1, seed=0, max_iter=20, tol=-1)
print(json.dumps({"solve": [[c.nu.tolist(), c.pi.tolist(), c.lam.tolist()] for c in r.policy.controllers]
                           + [r.value]}))
"""


def in_a_process(script, hash_seed):
    """Run ``script`` in a fresh interpreter whose string hashing (hence set order) is ``hash_seed``."""
    done = subprocess.run([sys.executable, "-c", PLAN_SCRIPT + script], capture_output=True, text=True,
                          env=dict(env_with_repo(), PYTHONHASHSEED=hash_seed), timeout=120)
    assert done.returncode == 0, done.stderr
    out = {}
    for line in done.stdout.splitlines():
        out.update(json.loads(line))
    return out


def test_random_greedy_plans_above_ten_operands_are_reproducible_within_a_process():
    space = {}
    exec(PLAN_SCRIPT, space)
    operands = space["operands"]
    assert len(operands) > contraction.DP_MAX_OPERANDS
    assert isinstance(contraction.choose_optimizer(len(operands)), contraction.RepeatableGreedy)
    plans = [[(list(ins), out) for ins, out, _ in contraction.ContractionTree(
        operands, (), contraction.choose_optimizer(len(operands))).steps] for _ in range(2)]
    assert plans[0] == plans[1]
    # Not trivially so: on 5 agents the greedy path alone costs more than the best randomised trial.
    space5 = {}
    exec(PLAN_SCRIPT.replace("dectiger(4)", "dectiger(5)"), space5)
    five = space5["operands"]
    greedy = contraction.ContractionTree(five, (), contraction.RepeatableGreedy(trials=1))
    best = contraction.ContractionTree(five, (), contraction.RepeatableGreedy())
    assert best.cost < greedy.cost


@pytest.mark.slow
def test_random_greedy_plans_and_solves_above_ten_operands_are_the_same_in_every_process():
    # README: "--workers K ... the result does not depend on K"; workers are spawned processes.
    first, second = (in_a_process(PRINT_PLAN + PRINT_SOLVE, seed) for seed in ("1", "2024"))
    assert first["n"] > contraction.DP_MAX_OPERANDS
    assert first["cost"] == second["cost"]
    assert first["steps"] == second["steps"]
    assert first["solve"] == second["solve"]  # bit for bit (floats at repr precision)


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


# -- Theorem 1 with several reward factors ------------------------------------------------------------
def custom_example():
    return runpy.run_path(str(REPO / "examples" / "custom_ndpomdp.py"))["model"]


@pytest.mark.slow
@pytest.mark.parametrize("build", [lambda: dp.models.firefighting(2), custom_example,
                                   lambda: sensor_network(nx.cycle_graph(3)), lambda: dp.models.get("random-ndpomdp:3")],
                         ids=["firefighting:2", "custom example", "sensors 3-cycle", "random-ndpomdp:3"])
def test_theorem1_with_several_reward_factors(build):
    m = build()
    assert len(m.rewards) >= 2
    ranges = [(float(r.data.min()), float(r.data.max())) for r in m.rewards]
    scale = reward_scale(m)
    # The mixture: Rmin and the span add up over the factors (the span is not the summed reward's range).
    assert scale.rmin == pytest.approx(sum(lo for lo, _ in ranges))
    assert scale.span == pytest.approx(sum(hi - lo for lo, hi in ranges))
    policy = dp.random_policy(m, nodes=2, seed=5)
    exact = reference_value(m, policy)
    L = Enumeration(m).policy_likelihood(policy)
    assert (scale.span * L + scale.rmin) / (1 - m.discount) == pytest.approx(exact, abs=1e-9)
    for method in ("auto", "dense", "series"):
        e = dp.e_step(m, policy, method=method)
        tol = SeriesEngine.tol if method == "series" else 1e-12
        assert e.likelihood == pytest.approx(L, abs=tol), method
        assert e.value == pytest.approx(exact, abs=tol * scale.span / (1 - m.discount) + 1e-9), method


# -- one of the paper's values ---------------------------------------------------------------------------
@pytest.mark.slow
def test_recycling_robots_reach_the_papers_value_with_two_nodes():
    """Section 5 and benchmarks/results/paper.md: 31.496 with 2-node
    controllers at gamma 0.9 (every one of the 10 restarts reached it)."""
    m = dp.models.recycling_robots()
    assert m.discount == 0.9
    for accelerate in ("none", "squarem"):  # plain EM: about 1,000 iterations; SQUAREM: about 30 records
        r = dp.solve(m, nodes=2, restarts=1, seed=0, accelerate=accelerate, algorithm="em")
        assert r.runs[0].stopped == "tolerance"
        assert round(r.value, 3) == 31.496
    assert r.value == pytest.approx(reference_value(m, r.policy), abs=1e-9)


# -- the benchmark files under CI ------------------------------------------------------------------------
@pytest.mark.parametrize("value,fails", [("true", True), ("TRUE", True), ("1", True), ("yes", True), ("On", True),
                                         ("false", False), ("0", False), ("no", False), ("", False)])
def test_missing_benchmark_files_fail_under_ci_and_skip_elsewhere(monkeypatch, tmp_path, value, fails):
    import conftest

    monkeypatch.setattr(conftest, "PROBLEMS", tmp_path / "absent")
    monkeypatch.setenv("CI", value)
    with pytest.raises((pytest.fail.Exception, pytest.skip.Exception), match="benchmark files not found") as outcome:
        conftest.problems_dir()
    assert outcome.type is (pytest.fail.Exception if fails else pytest.skip.Exception)
    (tmp_path / "absent").mkdir()
    assert conftest.problems_dir() == tmp_path / "absent"
