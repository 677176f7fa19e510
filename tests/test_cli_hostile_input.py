"""Hostile input on the command line and in policy files.

Every case runs the command line in-process (``main([...])`` returns the exit
status) and checks the status and the one-line message; a few run it in a
child process where the process's own streams matter (a closed pipe).
"""

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

import decpomdp as dp
from decpomdp import cli
from decpomdp.cli import main
from decpomdp.controllers import joint
from decpomdp.solver.document import result_document


@pytest.fixture
def tiger_policy(tmp_path):
    m = dp.models.dectiger()
    path = tmp_path / "policy.json"
    dp.random_policy(m, nodes=2, seed=0).save(path, discount=m.discount)
    return path


def run(capsys, *args):
    status = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


def one_error_line(err, command):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"decpomdp {command}: error: ")
    assert "Traceback" not in err
    return lines[0]


# -- item 4: simulate's ranges ------------------------------------------------------------------

@pytest.mark.parametrize("option,value,message", [
    ("--episodes", 0, "episodes must be an integer >= 1, got 0"),
    ("--episodes", -5, "episodes must be an integer >= 1, got -5"),
    ("--horizon", -1, "horizon must be an integer >= 1, got -1"),
    ("--horizon", 0, "horizon must be an integer >= 1, got 0"),
])
def test_simulate_refuses_empty_runs(capsys, tiger_policy, option, value, message):
    status, out, err = run(capsys, "simulate", "dectiger", tiger_policy, option, value)
    assert status == 2 and out == ""
    assert message in one_error_line(err, "simulate")


def test_simulate_api_ranges():
    m = dp.models.dectiger()
    pol = dp.random_policy(m, 1, seed=0)
    for kwargs, message in (({"episodes": 0}, "episodes must be an integer >= 1, got 0"),
                            ({"episodes": 2.5}, "episodes must be an integer >= 1, got 2.5"),
                            ({"episodes": True}, "episodes must be an integer >= 1, got True"),
                            ({"horizon": -1}, "horizon must be an integer >= 1, got -1"),
                            ({"discount": 1.5}, "discount must be in (0, 1], got 1.5")):
        with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
            dp.simulate(m, pol, **kwargs)
    r = dp.simulate(m, pol, episodes=1, horizon=1, seed=0)
    assert r.episodes == 1 and r.horizon == 1 and np.isnan(r.stderr)


# -- item 19: a discount of 1 needs a horizon ---------------------------------------------------------

def test_simulate_with_discount_1_needs_a_horizon(capsys, tiger_policy):
    status, out, err = run(capsys, "simulate", "dectiger", tiger_policy, "--discount", "1")
    assert status == 2 and out == ""
    line = one_error_line(err, "simulate")
    assert "discount 1" in line and "--horizon" in line
    status, out, err = run(capsys, "simulate", "dectiger", tiger_policy, "--discount", "1", "--horizon", "5",
                           "--episodes", "50")
    assert status == 0 and "50 episodes, horizon 5)" in out
    with pytest.raises(ValueError, match="horizon"):
        dp.simulate(dp.models.dectiger().with_discount(1.0), dp.JointPolicy.load(tiger_policy))


# -- items 5, 13, 15: model specs --------------------------------------------------------------

@pytest.mark.parametrize("spec,message", [
    ("sensors-5P:3", "built-in model 'sensors-5P' has no size; use 'sensors-5P' without ':3'"),
    ("recycling:3", "built-in model 'recycling' has no size; use 'recycling' without ':3'"),
    ("broadcast:3", "built-in model 'broadcast' has no size; use 'broadcast' without ':3'"),
    ("recycling:1", "built-in model 'recycling' has no size; use 'recycling' without ':1'"),
    ("dectiger:abc", "dectiger:abc: the size after ':' must be an integer (the number of agents), got 'abc'"),
    ("dectiger:0", "built-in model 'dectiger': the number of agents must be >= 1, got 0"),
    ("meeting:1", "built-in model 'meeting': the grid side must be >= 2, got 1"),
])
def test_model_specs_are_refused_with_the_reason(capsys, spec, message):
    status, out, err = run(capsys, "info", spec)
    assert status == 2 and out == ""
    assert one_error_line(err, "info") == f"decpomdp info: error: {message}"


def test_sized_specs_still_work(capsys):
    status, out, _ = run(capsys, "info", "dectiger:3")
    assert status == 0 and "agents:       3" in out
    status, out, _ = run(capsys, "info", "recycling")
    assert status == 0 and "discount:     0.9" in out


# -- items 6, 15: unreadable JSON through every reader --------------------------------------------

def deep(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100000)
    return path


def deep_object(tmp_path):
    path = tmp_path / "deep-object.json"
    path.write_text('{"format": "decpomdp-fsc/1", "agents": ' + "[" * 100000 + "]" * 100000 + "}")
    return path


def binary(tmp_path):
    path = tmp_path / "binary.json"
    path.write_bytes(b"\x80\x81\xfe{}")
    return path


READERS = {
    "evaluate": lambda f: ["evaluate", "dectiger", f],
    "simulate": lambda f: ["simulate", "dectiger", f],
    "solve": lambda f: ["solve", "dectiger", "--resume", f],
    "plot": lambda f: ["plot", f, "-o", f.with_suffix(".png")],
    "draw": lambda f: ["draw", f, "-o", "-"],
}


@pytest.mark.parametrize("command", sorted(READERS))
@pytest.mark.parametrize("make,message", [(deep, "nested too deeply"), (deep_object, "nested too deeply"),
                                          (binary, "not UTF-8")])
def test_unreadable_json_is_refused_naming_the_file(capsys, tmp_path, command, make, message):
    path = make(tmp_path)
    status, out, err = run(capsys, *READERS[command](path))
    assert status == 2
    line = one_error_line(err, command)
    assert str(path) in line and message in line


# -- item 15: policy tables of the wrong shape or type --------------------------------------------

def policy_doc(**changes):
    m = dp.models.dectiger()
    doc = dp.random_policy(m, nodes=2, seed=0).to_dict(m.discount)
    for agent, table, value in changes.get("edits", []):
        doc["agents"][agent][table] = value
    return doc


def write_doc(tmp_path, doc, name="policy.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


SHAPES = "agent 1: FSC tables must be nu[n], pi[n][a], lam[n][o][n']: "


@pytest.mark.parametrize("edit,message", [
    ((1, "pi", [[0.5, 0.5, 0.0], [0.5, 0.5]]), "agent 1: pi[1] has 2 entries, expected 3 (as pi[0])"),
    ((0, "pi", [[0.5, "0.5", 0.0], [1, 0, 0]]), "agent 0: pi[0][1] is the string '0.5', not a number"),
    ((0, "nu", [True, False]), "agent 0: nu[0] is true (a boolean), not a number"),
    ((0, "nu", [1.0, None]), "agent 0: nu[1] is null, not a number"),
    ((1, "lam", [[[1, 0], [1, 0]], [[0, 1], {"x": 1}]]), SHAPES + "lam[1][1] is an object, expected a list"),
    ((0, "nu", 1.0), SHAPES.replace("1", "0") + "nu is 1.0, expected a list"),
    ((0, "nu", [10 ** 400, 0]), "agent 0: nu[0] is too large for a float"),
    ((0, "pi", [[[0.5], 0.5, 0], [1, 0, 0]]), "agent 0: FSC tables must be nu[n], pi[n][a], lam[n][o][n']: pi[0][0] "
                                               "is a list, expected a number"),
])
def test_policy_tables_are_checked_entry_by_entry(capsys, tmp_path, edit, message):
    path = write_doc(tmp_path, policy_doc(edits=[edit]))
    status, out, err = run(capsys, "evaluate", "dectiger", path)
    assert status == 2 and out == ""
    assert one_error_line(err, "evaluate") == f"decpomdp evaluate: error: {path}: {message}"


def test_nan_and_infinity_entries_are_refused(capsys, tmp_path):
    path = tmp_path / "nan.json"
    path.write_text(json.dumps(policy_doc()).replace('"nu": [', '"nu": [NaN, ', 1))
    status, _, err = run(capsys, "evaluate", "dectiger", path)
    assert status == 2 and f"{path}: agent 0: nu[0] is NaN, not a finite number" in err


def test_unknown_keys_inside_an_agent_warn(capsys, tmp_path):
    doc = policy_doc()
    doc["agents"][1]["lamda"] = doc["agents"][1]["lam"]
    path = write_doc(tmp_path, doc)
    status, out, err = run(capsys, "evaluate", "dectiger", path)
    assert status == 0 and float(out) == pytest.approx(dp.evaluate(dp.models.dectiger(), dp.JointPolicy.from_dict(
        policy_doc())), abs=1e-6)
    assert err == (f"decpomdp evaluate: warning: {path}: agent 1: unknown key 'lamda' (ignored; an agent has nu, pi "
                   "and lam)\n")
    del doc["agents"][1]["lam"]  # the typo alone: the table is missing
    status, _, err = run(capsys, "evaluate", "dectiger", write_doc(tmp_path, doc))
    assert status == 2 and "agent 1 lacks key 'lam'" in err


def test_unknown_top_level_keys_warn_and_known_ones_do_not(capsys, tmp_path):
    m = dp.models.dectiger()
    result = dp.solve(m, nodes=1, restarts=1, max_iter=2, seed=0)
    doc = result_document(result, m, "dectiger")
    assert {"model", "digest", "value", "history", "runs", "restarts", "interrupted"} <= set(doc)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dp.JointPolicy.from_dict(doc)  # every key of a result document is known
    doc["valeu"] = 3
    with pytest.warns(joint.PolicyWarning, match=r"policy: unknown key 'valeu' \(ignored\)"):
        dp.JointPolicy.from_dict(doc)
    path = write_doc(tmp_path, doc)
    status, out, err = run(capsys, "evaluate", "dectiger", path)
    assert status == 0 and float(out) == pytest.approx(dp.evaluate(m, result.policy), abs=1e-9)
    assert err == f"decpomdp evaluate: warning: {path}: unknown key 'valeu' (ignored)\n"


# -- item 17: the model a policy was made for ----------------------------------------------------------

def test_result_documents_name_the_model_and_its_digest():
    m = dp.models.dectiger()
    result = dp.solve(m, nodes=1, restarts=1, max_iter=2, seed=0)
    doc = result_document(result, m, "dectiger")
    assert doc["model"] == "dectiger" and doc["digest"] == m.digest() and len(doc["digest"]) == 64
    assert result_document(result, m)["model"] == "dectiger"  # the model's name where no spec is given
    assert doc["format"] == "decpomdp-fsc/1" and doc["discount"] == 0.9 and len(doc["agents"]) == 2


def test_digest_tells_models_apart():
    tiger = dp.models.dectiger()
    assert tiger.digest() == dp.models.dectiger().digest()
    assert tiger.digest() != dp.models.get("recycling").digest()
    assert tiger.digest() != tiger.with_discount(0.95).digest()
    # one reward entry changed
    r = tiger.rewards[0]
    data = r.data.copy()
    data[0, 0, 0] += 1e-12
    edited = dp.DecPOMDP(tiger.agents, tiger.states, tiger.initial, tiger.transitions, tiger.observations,
                         [dp.Factor(data, r.inds, name=r.name)], tiger.discount, tiger.name)
    assert edited.digest() != tiger.digest()


def test_a_policy_used_on_another_model_warns(capsys, tmp_path):
    rec = dp.models.get("recycling")
    result = dp.solve(rec, nodes=1, restarts=1, max_iter=2, seed=0)
    path = write_doc(tmp_path, result_document(result, rec, "recycling"))
    status, out, err = run(capsys, "evaluate", "dectiger", path)  # the shapes fit: 3 actions, 2 observations
    assert status == 0 and float(out) < 0
    digest = rec.digest()[:12]
    tiger = dp.models.dectiger().digest()[:12]
    assert err == (f"decpomdp evaluate: warning: {path} was made for model 'recycling' (digest {digest}), not for "
                   f"dectiger (digest {tiger})\n")
    with pytest.warns(joint.PolicyWarning, match="was made for model 'recycling'"):
        dp.JointPolicy.load(path, model=dp.models.dectiger())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dp.JointPolicy.load(path, model=rec)
        dp.JointPolicy.load(path)


def test_a_policy_saved_with_another_discount_says_so(capsys, tmp_path):
    m = dp.models.dectiger()
    result = dp.solve(m, nodes=1, restarts=1, max_iter=2, seed=0)
    path = write_doc(tmp_path, result_document(result, m.with_discount(0.5), "dectiger"))
    status, out, err = run(capsys, "evaluate", "dectiger", path)
    assert status == 0 and float(out) == pytest.approx(dp.evaluate(m, result.policy), abs=1e-9)
    # the model's discount (0.9) is used, and the note says so; no digest warning for the discount alone
    assert err == (f"decpomdp evaluate: note: {path} says discount 0.5; evaluating with the model's discount 0.9 "
                   "(pass --discount to choose)\n")
    status, out, err = run(capsys, "evaluate", "dectiger", path, "--discount", "0.5")
    assert status == 0 and err == ""
    assert float(out) == pytest.approx(dp.evaluate(m.with_discount(0.5), result.policy), abs=1e-9)


# -- item 18: broken pipes and Ctrl-C ------------------------------------------------------------------

@pytest.mark.slow
def test_a_closed_pipe_ends_quietly():
    read, write = os.pipe()
    os.close(read)  # the reader is gone before anything is written, as after `| head -1`
    try:
        done = subprocess.run([sys.executable, "-c", "import sys; from decpomdp.cli import main; "
                               "sys.exit(main(['info', '--list']))"], stdout=write, stderr=subprocess.PIPE,
                              text=True, timeout=120)
    finally:
        os.close(write)
    assert done.stderr == ""
    assert done.returncode == cli.EXIT_BROKEN_PIPE == 141


def test_ctrl_c_before_a_solve_exits_130_with_one_line(capsys, monkeypatch, tiger_policy):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.models, "get", interrupted)
    for args in (["info", "dectiger"], ["evaluate", "dectiger", tiger_policy]):
        status, out, err = run(capsys, *args)
        assert status == 130 and out == ""
        assert err == f"decpomdp {args[0]}: interrupted\n"
