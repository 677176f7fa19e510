"""Mealy controllers: the action depends on the node and the last observation.

A Mealy controller is a generic Controller over node roles n (the machine's
node) and z (the last observation, or the start value O at t = 0); its value
must be that of its expansion into a Moore FSC over the nodes (n, z), built
here by hand, and of the brute-force reference; every engine, the generic EM
and the policy file must handle it.
"""

import json
import re

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.cli import main
from decpomdp.controllers import FSC, JointPolicy, Mealy
from decpomdp.solver import Settings, load_checkpoint
from decpomdp.em import m_step, run_em
from decpomdp.solver.checkpoint import Checkpointer
from decpomdp.em.mstep import normalize_counts
from decpomdp.inference import reference_value
from decpomdp.models.flat import from_joint_tables, make_agents


def random_model(rng, n_agents=3, states=3, actions=2, observations=2):
    """As tests/test_em_steps.py's: random joint tables, one state variable."""
    agents = make_agents([actions] * n_agents, [observations] * n_agents)
    A, Ob = (actions,) * n_agents, (observations,) * n_agents
    T = rng.dirichlet(np.ones(states), size=(states,) + A)
    O = rng.dirichlet(np.ones(observations**n_agents), size=A + (states,)).reshape(A + (states,) + Ob)
    R = rng.normal(size=(states,) + A)
    b0 = rng.dirichlet(np.ones(states))
    return from_joint_tables("random", states, agents, b0, T, O, R, discount=0.9)


def moore_expansion(c: Mealy) -> FSC:
    """The Moore FSC over the nodes (n, z), index n (O + 1) + z, entry by entry:
    it starts at z = O, acts with pi(a | n, z) and moves to (n', o') with
    probability lam(n' | n, z)."""
    N, O = c.pi.shape[0], c.pi.shape[1] - 1
    Z = O + 1
    nu = np.zeros(N * Z)
    pi = np.zeros((N * Z, c.pi.shape[2]))
    lam = np.zeros((N * Z, O, N * Z))
    for n in range(N):
        nu[n * Z + O] = c.nu[n]
        for z in range(Z):
            pi[n * Z + z] = c.pi[n, z]
            for o in range(O):
                for n2 in range(N):
                    lam[n * Z + z, o, n2 * Z + o] = c.lam[n, z, n2]
    return FSC(nu, pi, lam)


MODELS = {
    "dectiger": lambda: dp.models.dectiger(),
    "recycling": lambda: dp.models.get("recycling"),
    "random-3-agents": lambda: random_model(np.random.default_rng(7)),
}


def _mealy_policy(m, nodes, seed):
    return dp.random_policy(m, nodes, seed=seed, kind="mealy")


# -- the encoding -----------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("nodes", [1, 2])
def test_value_equals_the_moore_expansion_and_the_reference(name, nodes):
    m = MODELS[name]()
    pol = _mealy_policy(m, [nodes] + [3 - nodes] * (m.n_agents - 1), seed=nodes)
    expanded = JointPolicy([moore_expansion(c) for c in pol.controllers])
    value = dp.evaluate(m, pol)
    assert value == pytest.approx(dp.evaluate(m, expanded), abs=1e-10)
    assert value == pytest.approx(reference_value(m, expanded), abs=1e-10)
    assert value == pytest.approx(reference_value(m, pol), abs=1e-10)
    for c, e in zip(pol.controllers, expanded.controllers):
        f = c.to_fsc()
        for table in ("nu", "pi", "lam"):
            assert np.array_equal(getattr(f, table), getattr(e, table)), table


def test_the_start_row_gives_recycling_its_best_known_value_with_one_node():
    # One node: a reactive policy plus a first action of its own (recycling's
    # actions: search big, search little, wait and recharge; observations 0, 1).
    m = dp.models.get("recycling")

    def reflex(first):
        return JointPolicy([Mealy.deterministic([[1, 0, first]], [[0, 0, 0]], n_actions=3)] * 2)

    best = reflex(first=2)
    assert dp.evaluate(m, best) == pytest.approx(reference_value(m, best), abs=1e-10)
    assert dp.evaluate(m, best) == pytest.approx(31.929133858, abs=1e-8)  # the best known value, 31.929
    # Were the first action one of the reactive ones (a fictitious first
    # observation instead of the start row), the same reflex would stop at
    # EM's Moore value.
    assert dp.evaluate(m, reflex(first=1)) == pytest.approx(31.496062992, abs=1e-8)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["dectiger", "random-3-agents"])
def test_from_fsc_acts_as_the_fsc(name):
    m = MODELS[name]()
    rng = np.random.default_rng(3)
    fscs = []
    for a in m.agents:
        start = FSC.random(3, a.action.size, a.observation.size, rng)  # stochastic nu and pi
        moves = rng.integers(0, 3, size=(3, a.observation.size))
        fscs.append(FSC(start.nu, start.pi, np.eye(3)[moves]))
    moore = JointPolicy(fscs)
    mealy = JointPolicy([Mealy.from_fsc(f) for f in fscs])
    assert all(c.size == 3 for c in mealy.controllers)
    assert dp.evaluate(m, mealy) == pytest.approx(dp.evaluate(m, moore), abs=1e-10)
    with pytest.raises(dp.PolicyError, match="deterministic transitions"):
        Mealy.from_fsc(FSC.random(2, 3, 2, rng))


def test_constructors_and_checks():
    c = Mealy.uniform(2, 3, 2)
    assert (c.size, c.observations, c.start) == (2, 2, 2)
    assert c.nodes == {"n": 2, "z": 3}
    assert c.prior["zeta0"].data.tolist() == [0.0, 0.0, 1.0]
    assert c.zeta.tolist() == [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    d = Mealy.deterministic([[0, 1, 2], [2, 2, 2]], [[1, 0, 1], [1, 1, 0]], n_actions=3, start=1)
    assert d.nu.tolist() == [0.0, 1.0]
    assert d.pi.argmax(-1).tolist() == [[0, 1, 2], [2, 2, 2]]
    assert d.lam.argmax(-1).tolist() == [[1, 0, 1], [1, 1, 0]]
    # The same draws as FSC.random's scheme: row by row, entries in [0, 1).
    r = Mealy.random(2, 3, 2, np.random.default_rng(0))
    x = np.random.default_rng(0).random(2) + 1e-12
    assert np.array_equal(r.nu, x / x.sum())
    with pytest.raises(dp.PolicyError, match=r"Mealy controller with 2 nodes: pi has shape \(1, 3, 3\)"):
        Mealy([0.5, 0.5], np.full((1, 3, 3), 1 / 3), np.full((2, 3, 2), 0.5))
    with pytest.raises(dp.PolicyError, match="pi has 3 rows per node and lam 2"):
        Mealy([1.0], np.full((1, 3, 3), 1 / 3), np.full((1, 2, 1), 1.0))
    with pytest.raises(dp.PolicyError, match=r"Mealy tables must be nu\[n\], pi\[n\]\[z\]\[a\]"):
        Mealy([1.0], np.full((1, 3), 1 / 3), np.full((1, 2, 1), 1.0))
    with pytest.raises(dp.FactorError, match=r"factor pi: distribution over \(a\) sums to 0.5"):
        Mealy([1.0], [[[0.5, 0.0], [1.0, 0.0]]], [[[1.0], [1.0]]])
    with pytest.raises(dp.PolicyError, match="'zeta' is fixed"):
        c.with_tables({"zeta": np.full((2, 3), 1 / 3)})
    assert c.with_tables({"pi": np.eye(3)[[[0, 1, 2], [2, 1, 0]]]}).pi[1, 0].tolist() == [0.0, 0.0, 1.0]


def test_random_policy_kinds():
    m = dp.models.dectiger()
    moore = dp.random_policy(m, [1, 3], seed=4)
    again = dp.random_policy(m, [1, 3], seed=4, kind="moore")
    rng = np.random.default_rng(4)
    by_hand = [FSC.random(1, 3, 2, rng), FSC.random(3, 3, 2, rng)]  # what the default always drew
    for a, b, c in zip(moore.controllers, again.controllers, by_hand):
        assert type(a) is FSC and all(np.array_equal(getattr(a, t), getattr(x, t))
                                      for t in ("nu", "pi", "lam") for x in (b, c))
    mealy = dp.random_policy(m, [1, 3], seed=4, kind="mealy")
    assert [type(c) for c in mealy.controllers] == [Mealy, Mealy]
    assert [c.pi.shape for c in mealy.controllers] == [(1, 3, 3), (3, 3, 3)]
    with pytest.raises(dp.PolicyError, match=r"controller kind must be 'moore' or 'mealy', not 'periodic'"):
        dp.random_policy(m, 2, seed=0, kind="periodic")


# -- engines and EM ---------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(MODELS))
def test_engines_give_the_same_counts(name):
    m = MODELS[name]()
    pol = _mealy_policy(m, 2, seed=11)
    assert dp.plan(m, pol, method="sparse").engine.name == "sparse"  # a Moore controller over (n, z)
    dense = dp.e_step(m, pol, method="dense")
    assert sorted(dense.counts[0]) == ["lam", "nu", "pi", "zeta", "zeta0"]
    for method in ("series", "sparse"):
        other = dp.e_step(m, pol, method=method)
        assert other.likelihood == pytest.approx(dense.likelihood, abs=1e-9)
        for i, (a, b) in enumerate(zip(other.counts, dense.counts)):
            assert set(a) == set(b)
            for table in b:
                np.testing.assert_allclose(a[table], b[table], rtol=0, atol=1e-9,
                                           err_msg=f"{method}: agent {i} table {table}")


def test_the_plan_picks_the_sparse_engine_for_mealy_controllers_on_meeting_3():
    m = dp.models.get("meeting:3")
    pol = _mealy_policy(m, 1, seed=0)
    p = dp.plan(m, pol)
    assert p.engine.name == "sparse", str(p)
    assert dp.evaluate(m, pol) == pytest.approx(dp.evaluate(m, JointPolicy([moore_expansion(c) for c in
                                                                           pol.controllers])), abs=1e-9)


@pytest.mark.slow
def test_the_plan_picks_the_sparse_engine_on_box_pushing(problems):
    m = dp.load(problems / "boxPushingUAI07.dpomdp", discount=0.9)
    pol = _mealy_policy(m, 1, seed=0)
    assert dp.plan(m, pol).engine.name == "sparse"
    assert dp.evaluate(m, pol) == pytest.approx(dp.evaluate(m, pol, method="dense"), abs=1e-9)


def test_the_m_step_leaves_the_fixed_tables_exactly():
    m = MODELS["random-3-agents"]()
    pol = _mealy_policy(m, 2, seed=5)
    e = dp.e_step(m, pol)
    for c, counts in zip(pol.controllers, e.counts):
        for name in ("zeta", "zeta0"):
            table = c.tables[name]
            assert np.all(counts[name][table.data == 0] == 0)  # zero entries have zero counts
            # The generic M-step's own normalisation gives them back bit for bit ...
            assert np.array_equal(normalize_counts(counts[name], table), table.data)
    # ... and with a floor (which would blur z' = o') the controller keeps them.
    new = m_step(pol, e.counts, floor=0.1)
    for old, c in zip(pol.controllers, new.controllers):
        assert c.zeta is old.zeta and c.prior["zeta0"].data is old.prior["zeta0"].data
        assert not np.array_equal(c.pi, old.pi) and c.pi.min() > 0.0


def _assert_monotone(history):
    likelihoods = [r.likelihood for r in history]
    assert all(b >= a - 1e-12 * abs(a) for a, b in zip(likelihoods, likelihoods[1:])), likelihoods


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("accelerate", ["none", "squarem"])
def test_em_is_monotone_and_improves(name, accelerate):
    m = MODELS[name]()
    start = _mealy_policy(m, 2, seed=2)
    r = run_em(m, start, max_iter=40, accelerate=accelerate, tol=-1)
    _assert_monotone(r.history)
    assert r.value > dp.evaluate(m, start) + 1e-3
    assert all(type(c) is Mealy for c in r.policy.controllers)
    assert r.value == pytest.approx(reference_value(m, r.policy), abs=1e-9)


def test_em_with_a_floor_keeps_mealy_controllers_mealy():
    m = dp.models.dectiger()
    r = run_em(m, _mealy_policy(m, 2, seed=1), max_iter=20, floor=0.01)  # (a floor is not EM: not monotone)
    for c in r.policy.controllers:
        assert np.array_equal(c.zeta, Mealy.uniform(2, 3, 2).zeta) and c.pi.min() > 0
    assert r.value == pytest.approx(reference_value(m, r.policy), abs=1e-9)


def test_one_node_mealy_em_reaches_recycling_best_known_value():
    # Measured: 10 of 20 random 1-node starts reach 31.929134 (seeds 0, 2, 5, 7,
    # 8, ...), the others EM's Moore value 31.496; 20 runs take 0.3 s.
    m = dp.models.get("recycling")
    values = [run_em(m, _mealy_policy(m, 1, seed=seed), max_iter=500).value for seed in range(4)]
    assert max(values) == pytest.approx(31.929133858, abs=1e-5), values


# -- the policy file ------------------------------------------------------------------------------


def test_policy_file_round_trip_is_bitwise_exact(tmp_path, capsys):
    m = dp.models.dectiger()
    rng = np.random.default_rng(9)
    pol = JointPolicy([Mealy.random(3, 3, 2, rng), FSC.random(2, 3, 2, rng)])
    path = tmp_path / "mixed.json"
    pol.save(path, discount=0.9)
    doc = json.loads(path.read_text())
    assert doc["format"] == "decpomdp-fsc/1"
    mealy, moore = doc["agents"]
    assert list(mealy) == ["type", "nu", "pi", "lam"] and mealy["type"] == "mealy"
    assert np.shape(mealy["pi"]) == (3, 3, 3) and np.shape(mealy["lam"]) == (3, 3, 3)
    assert list(moore) == ["nu", "pi", "lam"]  # Moore agents are written as before
    back = JointPolicy.load(path)
    assert [type(c) for c in back.controllers] == [Mealy, FSC]
    for a, b in zip(pol.controllers, back.controllers):
        for name, t in a.tables.items():
            assert t.data.shape == b.tables[name].data.shape and t.data.tobytes() == b.tables[name].data.tobytes()
    assert dp.evaluate(m, back) == dp.evaluate(m, pol)
    assert main(["evaluate", "dectiger", str(path)]) == 0
    assert float(capsys.readouterr().out) == pytest.approx(reference_value(m, pol), abs=1e-9)


def test_moore_files_read_as_before(tmp_path):
    path = tmp_path / "moore.json"
    text = ('{"format": "decpomdp-fsc/1", "agents": [{"nu": [0.25, 0.75], "pi": [[0.1, 0.2, 0.7], [1, 0, 0]], '
            '"lam": [[[1, 0], [0.3, 0.7]], [[0, 1], [0.5, 0.5]]]}, {"type": "moore", "nu": [1], '
            '"pi": [[0, 0, 1]], "lam": [[[1], [1]]]}]}')
    path.write_text(text)
    pol = JointPolicy.load(path)
    assert [type(c) for c in pol.controllers] == [FSC, FSC]
    c = pol.controllers[0]
    assert c.nu.tobytes() == np.array([0.25, 0.75]).tobytes()
    assert c.pi.tobytes() == np.array([[0.1, 0.2, 0.7], [1.0, 0.0, 0.0]]).tobytes()
    assert c.lam.tobytes() == np.array([[[1.0, 0.0], [0.3, 0.7]], [[0.0, 1.0], [0.5, 0.5]]]).tobytes()
    out = tmp_path / "again.json"
    pol.save(out)
    assert [list(a) for a in json.loads(out.read_text())["agents"]] == [["nu", "pi", "lam"]] * 2


MALFORMED_MEALY = [
    # wrong shapes
    ('{"type": "mealy", "nu": [1], "pi": [[1, 0, 0]], "lam": [[[1], [1], [1]]]}',
     r"agent 0: Mealy tables must be nu\[n\], pi\[n\]\[z\]\[a\], lam\[n\]\[z\]\[n'\] \(z: the last observation, "
     r"or the start\): pi\[0\]\[0\] is 1, expected a list"),
    ('{"type": "mealy", "nu": [1], "pi": [[[1, 0, 0], [1, 0, 0], [1, 0, 0]]], "lam": [[[1], [1]]]}',
     r"agent 0: Mealy controller: pi has 3 rows per node and lam 2"),
    ('{"type": "mealy", "nu": [1], "pi": [[[1, 0, 0], [1, 0, 0], [1, 0, 0]]], "lam": [[[1, 0], [1, 0], [1, 0]]]}',
     r"agent 0: Mealy controller with 1 nodes: pi has shape \(1, 3, 3\), lam has shape \(1, 3, 2\)"),
    ('{"type": "mealy", "nu": [1], "pi": [[[1, 0, 0], [1, 0], [1, 0, 0]]], "lam": [[[1], [1], [1]]]}',
     r"agent 0: pi\[0\]\[1\] has 2 entries, expected 3 \(as pi\[0\]\[0\]\)"),
    # rows that do not sum to 1
    ('{"type": "mealy", "nu": [1], "pi": [[[1, 0, 0], [0.5, 0, 0], [1, 0, 0]]], "lam": [[[1], [1], [1]]]}',
     r"agent 0: factor pi: distribution over \(a\) sums to 0\.5 \(not 1\) at n=0, z=1"),
    ('{"type": "mealy", "nu": [1], "pi": [[[1, 0, 0], [1, 0, 0], [1, 0, 0]]], "lam": [[[1], [1], [0.9]]]}',
     r"agent 0: factor lam: distribution over \(n'\) sums to 0\.9 \(not 1\) at n=0, z=2"),
    ('{"type": "mealy", "nu": [0.5], "pi": [[[1, 0, 0], [1, 0, 0], [1, 0, 0]]], "lam": [[[1], [1], [1]]]}',
     r"agent 0: factor nu: distribution over \(n\) sums to 0\.5"),
    ('{"type": "mealy", "nu": [1], "pi": [[[1, 0, 0], [1, 0, 0], [1, "x", 0]]], "lam": [[[1], [1], [1]]]}',
     r"agent 0: pi\[0\]\[2\]\[1\] is the string 'x', not a number"),
    # unknown or malformed type, missing tables
    ('{"type": "moorish", "nu": [1], "pi": [[1, 0, 0]], "lam": [[[1], [1]]]}',
     r"agent 0: \"type\" is the string 'moorish', expected 'moore' or 'mealy'"),
    ('{"type": 1, "nu": [1], "pi": [[1, 0, 0]], "lam": [[[1], [1]]]}',
     r"agent 0: \"type\" is 1, expected 'moore' or 'mealy'"),
    ('{"type": "mealy", "nu": [1], "pi": [[[1, 0, 0], [1, 0, 0], [1, 0, 0]]]}', r"agent 0 lacks key 'lam'"),
]


@pytest.mark.parametrize("agent, message", MALFORMED_MEALY)
def test_malformed_mealy_agents_are_refused_naming_file_agent_and_table(tmp_path, agent, message):
    path = tmp_path / "bad-mealy.json"
    good = '{"nu": [1], "pi": [[1, 0, 0]], "lam": [[[1], [1]]]}'
    path.write_text('{"format": "decpomdp-fsc/1", "agents": [' + agent + ", " + good + "]}")
    with pytest.raises(dp.PolicyError, match=re.escape(str(path)) + ": " + message):
        JointPolicy.load(path)
    # The same agent second: the message names agent 1.
    path.write_text('{"format": "decpomdp-fsc/1", "agents": [' + good + ", " + agent + "]}")
    with pytest.raises(dp.PolicyError, match=re.escape(str(path)) + ": " + message.replace("agent 0", "agent 1")):
        JointPolicy.load(path)


def test_unknown_keys_of_a_mealy_agent_warn(tmp_path):
    path = tmp_path / "extra.json"
    path.write_text('{"format": "decpomdp-fsc/1", "agents": [{"type": "mealy", "nu": [1], "note": 1, '
                    '"pi": [[[1, 0, 0], [1, 0, 0], [1, 0, 0]]], "lam": [[[1], [1], [1]]]}]}')
    with pytest.warns(dp.PolicyWarning, match=r"agent 0: unknown key 'note' \(ignored; a Mealy agent has type, "
                                              r"nu, pi and lam\)"):
        pol = JointPolicy.load(path)
    assert type(pol.controllers[0]) is Mealy


def test_a_mealy_policy_of_the_wrong_size_does_not_fit(tmp_path, capsys):
    path = tmp_path / "three-observations.json"
    JointPolicy([Mealy.uniform(1, 3, 3)] * 2).save(path)  # Dec-Tiger's agents have 2 observations
    assert main(["evaluate", "dectiger", str(path)]) == 2
    assert "3 observations, the model's agent has 2" in capsys.readouterr().err


def test_checkpoint_round_trip_resumes_a_mealy_run_bit_for_bit(tmp_path):
    m = dp.models.get("meeting:3")  # the sparse engine: its state (an anchor) is checkpointed too
    start = _mealy_policy(m, 1, seed=3)
    settings = Settings(nodes=1, restarts=1, max_iter=12, tol=-1)
    whole = run_em(m, start, settings)
    states = []
    cut = run_em(m, start, settings, on_state=states.append, callback=lambda record, policy: record.iteration >= 5)
    assert cut.stopped == "callback"
    path = tmp_path / "ck.json"
    Checkpointer(path).write(m, settings, {}, {0: states[-1]}, elapsed=1.0)
    loaded = load_checkpoint(path).partial[0]
    for a, b in zip(states[-1].policy.controllers, loaded.policy.controllers):
        assert type(b) is Mealy
        for name, t in a.tables.items():
            assert t.data.tobytes() == b.tables[name].data.tobytes(), name
    again = run_em(m, None, settings, state=loaded)
    assert [r.likelihood for r in again.history] == [r.likelihood for r in whole.history]
    assert again.value == whole.value
