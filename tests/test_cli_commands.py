"""What the README promises of the command line: the simulate command's line, exit status 3 and DOT
output without matplotlib, every exit status listed, and the progress bar on stderr with the
messages on stdout."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

import decpomdp as dp
from builders import env_with_repo, listen_policy
from decpomdp import cli


REPO = Path(__file__).resolve().parent.parent


def run_main(argv, capsys):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# -- the simulate command ----------------------------------------------------------------------
SIMULATED = re.compile(r"^mean (\S+) \+- (\S+) \(95% interval; (\d+) episodes, horizon (\d+)\)$")


def test_simulate_command_prints_the_monte_carlo_value(tmp_path, capsys):
    listen_policy().save(tmp_path / "listen.json")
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
    assert lines[-2].startswith(f"best value {doc['value']:.10g}, policy written to")
    assert lines[-1].startswith("upper bounds: ")  # the summary's last line
