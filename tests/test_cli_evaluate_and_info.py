"""The evaluate and info commands: values of hand-written and random policies, a policy for another
model, unknown models, and the sizes info prints for every built-in."""

import pytest

import decpomdp as dp
from builders import listen_policy
from decpomdp.cli import main
from decpomdp.inference import reference_value



def test_cli_evaluate_dectiger(tmp_path, capsys):
    path = tmp_path / "listen.json"
    listen_policy().save(path, discount=0.9)
    assert main(["evaluate", "dectiger", str(path)]) == 0
    out = capsys.readouterr().out.strip()
    assert float(out) == pytest.approx(-20.0, abs=1e-9)


def test_cli_evaluate_random_policy_matches_reference(tmp_path, capsys):
    m = dp.models.dectiger()
    pol = dp.random_policy(m, nodes=2, seed=5)
    path = tmp_path / "random.json"
    pol.save(path, discount=0.9)
    assert main(["evaluate", "dectiger", str(path)]) == 0
    assert float(capsys.readouterr().out) == pytest.approx(reference_value(m, pol), abs=1e-9)


def test_cli_evaluate_n_agent_tiger_and_discount(tmp_path, capsys):
    path = tmp_path / "listen3.json"
    listen_policy(3).save(path)
    assert main(["evaluate", "dectiger:3", str(path)]) == 0
    assert float(capsys.readouterr().out) == pytest.approx(-30.0, abs=1e-9)
    assert main(["evaluate", "dectiger:3", str(path), "--discount", "0.8"]) == 0
    assert float(capsys.readouterr().out) == pytest.approx(-15.0, abs=1e-9)


def test_cli_evaluate_bad_policy_file(tmp_path, capsys):
    path = tmp_path / "broken.json"
    path.write_text('{"format": "decpomdp-fsc/1"}')
    assert main(["evaluate", "dectiger", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "\"agents\" must be a non-empty list" in err


def test_cli_evaluate_policy_for_other_model(tmp_path, capsys):
    path = tmp_path / "listen2.json"
    listen_policy(2).save(path)
    assert main(["evaluate", "dectiger:3", str(path)]) == 2
    assert "policy has 2 controllers, model dectiger-3 has 3 agents" in capsys.readouterr().err


def test_cli_unknown_model(capsys):
    assert main(["info", "no-such-model"]) == 2
    assert "neither a built-in model" in capsys.readouterr().err


# (model spec, states, actions per agent, observations per agent, reward range)
INFO = [
    ("dectiger", 2, "3 3", "2 2", "[-101, 20]"),
    ("dectiger:3", 2, "3 3 3", "2 2 2", None),
    ("broadcast", 4, "2 2", "2 2", "[0, 1]"),
    ("recycling", 4, "3 3", "2 2", "[-3.88, 5]"),
    ("meeting", 16, "5 5", "2 2", "[0, 1]"),
    ("meeting:3", 81, "5 5", "3 3", "[0, 1]"),
]


@pytest.mark.parametrize("spec, states, actions, observations, rewards", INFO)
def test_cli_info_on_builtins(capsys, spec, states, actions, observations, rewards):
    assert main(["info", spec]) == 0
    out = capsys.readouterr().out
    fields = dict(line.split(":", 1) for line in out.strip().splitlines())
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    assert fields["states"] == str(states)
    assert fields["actions"] == actions
    assert fields["observations"] == observations
    assert fields["discount"] == "0.9"
    if rewards is not None:
        assert fields["reward range"] == rewards


def test_cli_info_list(capsys):
    assert main(["info", "--list"]) == 0
    names = {line.split()[0] for line in capsys.readouterr().out.strip().splitlines()}
    assert {"dectiger", "broadcast", "recycling", "meeting"} <= names
