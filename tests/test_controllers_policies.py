"""Policies: controllers that do not fit the model are refused with the agent and the table; the
policy JSON format round-trips exactly, has its documented schema, and a malformed file is refused
naming the file."""

import json
import re

import numpy as np
import pytest

import decpomdp as dp
from builders import listen_policy
from decpomdp.controllers import FORMAT



# -- bad input: policies that do not fit ----------------------------------------------


def test_policy_with_wrong_number_of_actions():
    pol = dp.JointPolicy([dp.FSC.uniform(1, 2, 2)] * 2)
    with pytest.raises(dp.PolicyError, match=r"controller of agent 1: 2 actions, the model's agent has 3"):
        dp.evaluate(dp.models.dectiger(), pol)


def test_policy_with_wrong_number_of_observations():
    pol = dp.JointPolicy([dp.FSC.uniform(1, 3, 2), dp.FSC.uniform(2, 3, 5)])
    with pytest.raises(dp.PolicyError, match=r"controller of agent 2: 5 observations, the model's agent has 2"):
        dp.evaluate(dp.models.dectiger(), pol)


def test_policy_with_wrong_number_of_agents():
    pol = dp.JointPolicy([dp.FSC.uniform(1, 3, 2)] * 3)
    with pytest.raises(dp.PolicyError, match=r"policy has 3 controllers, model dectiger has 2 agents"):
        dp.evaluate(dp.models.dectiger(), pol)
    with pytest.raises(dp.PolicyError, match=r"policy has 3 controllers, model dectiger has 2 agents"):
        dp.simulate(dp.models.dectiger(), pol, episodes=10)


def test_random_policy_with_wrong_number_of_sizes():
    with pytest.raises(dp.PolicyError, match=r"3 controller sizes for 2 agents"):
        dp.random_policy(dp.models.dectiger(), nodes=[1, 2, 3])


def test_fsc_with_inconsistent_node_counts():
    with pytest.raises(dp.PolicyError, match=r"FSC with 2 nodes: pi has shape \(1, 3\)"):
        dp.FSC([0.5, 0.5], [[1.0, 0.0, 0.0]], np.full((2, 2, 2), 0.5))


# -- policy JSON ------------------------------------------------------------------


def test_json_round_trip_is_exact(tmp_path):
    m = dp.models.dectiger()
    pol = dp.random_policy(m, nodes=[3, 2], seed=11)
    path = tmp_path / "policy.json"
    pol.save(path, discount=0.9)
    back = dp.JointPolicy.load(path)
    assert len(back.controllers) == 2
    for a, b in zip(pol.controllers, back.controllers):
        for name in ("nu", "pi", "lam"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.shape == y.shape and x.dtype == y.dtype
            assert x.tobytes() == y.tobytes(), name
    assert dp.evaluate(m, back) == dp.evaluate(m, pol)


def test_json_schema(tmp_path):
    pol = dp.random_policy(dp.models.dectiger(), nodes=[2, 1], seed=3)
    path = tmp_path / "policy.json"
    pol.save(path, discount=0.9)
    doc = json.loads(path.read_text())
    assert set(doc) == {"format", "discount", "agents"}
    assert doc["format"] == "decpomdp-fsc/1" == FORMAT
    assert doc["discount"] == 0.9
    assert isinstance(doc["agents"], list) and len(doc["agents"]) == 2
    for agent, nodes in zip(doc["agents"], (2, 1)):
        assert set(agent) == {"nu", "pi", "lam"}
        assert len(agent["nu"]) == nodes and all(isinstance(p, float) for p in agent["nu"])
        assert [len(row) for row in agent["pi"]] == [3] * nodes
        assert [[len(r) for r in per_n] for per_n in agent["lam"]] == [[nodes, nodes]] * nodes


def test_json_extra_keys_are_written_and_read_with_a_warning(tmp_path):
    path = tmp_path / "policy.json"
    listen_policy().save(path, discount=0.9, model="dectiger", note="always listen")
    doc = json.loads(path.read_text())
    assert doc["model"] == "dectiger" and doc["note"] == "always listen"
    with pytest.warns(UserWarning, match="unknown key 'note' \\(ignored\\)"):
        policy = dp.JointPolicy.load(path)
    assert dp.evaluate(dp.models.dectiger(), policy) == pytest.approx(-20.0, abs=1e-9)


def test_hand_written_policy_file_is_read(tmp_path):
    path = tmp_path / "listen.json"
    path.write_text(
        '{"format": "decpomdp-fsc/1", "discount": 0.9, "comment": "written by hand",\n'
        ' "agents": [{"nu": [1.0], "pi": [[1.0, 0.0, 0.0]], "lam": [[[1.0], [1.0]]], "extra": 1},\n'
        '            {"nu": [1], "pi": [[1, 0, 0]], "lam": [[[1], [1]]]}]}\n'
    )
    with pytest.warns(UserWarning) as seen:
        pol = dp.JointPolicy.load(path)
    assert [str(w.message).split(": ", 1)[1] for w in seen] == [
        "unknown key 'comment' (ignored)", "agent 0: unknown key 'extra' (ignored; an agent has nu, pi and lam)"]
    assert dp.evaluate(dp.models.dectiger(), pol) == pytest.approx(-20.0, abs=1e-9)


MALFORMED = [
    ("{", r"not valid JSON"),
    ("[1, 2]", r"expected \"format\": \"decpomdp-fsc/1\", found 'list'"),
    ('{"agents": []}', r"expected \"format\": \"decpomdp-fsc/1\", found None"),
    ('{"format": "decpomdp-fsc/2", "agents": []}', r"expected \"format\": \"decpomdp-fsc/1\", found 'decpomdp-fsc/2'"),
    ('{"format": "decpomdp-fsc/1", "agents": []}', r"\"agents\" must be a non-empty list"),
    ('{"format": "decpomdp-fsc/1", "agents": {"nu": [1]}}', r"\"agents\" must be a non-empty list"),
    ('{"format": "decpomdp-fsc/1", "agents": [7]}', r"agent 0 must be an object"),
    ('{"format": "decpomdp-fsc/1", "agents": [{"nu": [1], "pi": [[1, 0, 0]]}]}', r"agent 0 lacks key 'lam'"),
    ('{"format": "decpomdp-fsc/1", "agents": [{"nu": [0.5], "pi": [[1, 0, 0]], "lam": [[[1], [1]]]}]}',
     r"agent 0: factor nu: distribution over \(n\) sums to 0\.5"),
    ('{"format": "decpomdp-fsc/1", "agents": [{"nu": [1], "pi": [[1, 0, 0]], "lam": [[[1], [1]]]},'
     ' {"nu": [1], "pi": [[1, 0, 0]], "lam": [[[1], [-1]]]}]}', r"agent 1: factor lam: negative entry"),
    ('{"format": "decpomdp-fsc/1", "agents": [{"nu": [1], "pi": [[1, 0, 0]], "lam": [[1, 1]]}]}',
     r"agent 0: FSC tables must be nu\[n\], pi\[n\]\[a\], lam\[n\]\[o\]\[n'\]"),
    ('{"format": "decpomdp-fsc/1", "agents": [{"nu": "one", "pi": [[1, 0, 0]], "lam": [[[1], [1]]]}]}',
     r"agent 0: FSC tables must be .*nu is the string 'one', expected a list"),
    ('{"format": "decpomdp-fsc/1", "agents": [{"nu": {"n": 1}, "pi": [[1, 0, 0]], "lam": [[[1], [1]]]}]}',
     r"agent 0: FSC tables must be .*nu is an object, expected a list"),
]


@pytest.mark.parametrize("text, message", MALFORMED)
def test_malformed_policy_file_names_the_file(tmp_path, text, message):
    path = tmp_path / "bad-policy.json"
    path.write_text(text)
    with pytest.raises(dp.PolicyError, match=re.escape(str(path)) + ": " + message):
        dp.JointPolicy.load(path)


# -- command line -------------------------------------------------------------------
