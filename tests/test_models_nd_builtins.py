"""Sensor networks, fire fighting on a graph and random ND-POMDPs.

Values asserted here are derived by hand (in the comments) or read from the
benchmark files (SDM'Studio's expanded .ndpomdp files, FFG343.pgmx); none is a
recorded output of our code.
"""

from __future__ import annotations

import itertools
import re
import runpy
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

import decpomdp as dp
from decpomdp.models import get as resolve_model
from decpomdp.inference import reference_value, value_function
from decpomdp.models import BUILTINS
from decpomdp.models.builtins.firefighting import firefighting, house_transition
from decpomdp.models.formats import NdpomdpWarning, load_ndpomdp
from decpomdp.models.builtins.random_nd import random_ndpomdp
from decpomdp.models.builtins.sensors import LAYOUTS, chain, grid, layout, partition_cells, random_layout, sensor_network

REPO = Path(__file__).resolve().parent.parent


def const_policy(model, actions):
    """Every agent repeats one action forever (a one-node controller)."""
    return dp.JointPolicy(
        [dp.FSC.deterministic([a], [[0] * ag.observation.size], ag.action.size) for a, ag in zip(actions, model.agents)]
    )


def expand(factor, inds, sizes):
    """``factor``'s table broadcast onto the axes ``inds``."""
    present = [i for i in inds if i in factor.inds]
    assert set(factor.inds) <= set(inds), (factor.inds, inds)
    table = factor.transpose(present).reshape([sizes[i] if i in factor.inds else 1 for i in inds])
    return np.broadcast_to(table, [sizes[i] for i in inds])


# ---------------------------------------------------------------------------
# sensor networks: structure


@pytest.mark.parametrize("key", sorted(LAYOUTS))
def test_layout_models_have_local_scopes(key):
    g = layout(key)
    m = BUILTINS[f"sensors-{key}"]()
    territories = [{frozenset(c) for c in t} for t in g.graph["targets"]]
    assert [v.name for v in m.states] == [f"t{k}" for k in range(len(territories))]
    assert [v.size for v in m.states] == [1 + len(t) for t in territories]  # elsewhere + cells
    # one reward factor per edge, over its two sensors and the targets that can be there
    assert len(m.rewards) == g.number_of_edges()
    by_name = {f.name: f for f in m.rewards}
    for u, v in g.edges:
        f = by_name[f"r{min(u, v)}-{max(u, v)}"]
        ks = [k for k, t in enumerate(territories) if frozenset((u, v)) in t]
        assert f.inds == tuple(f"t{k}" for k in ks) + (f"a{min(u, v)}", f"a{max(u, v)}")
    # each sensor's observation: own action, targets that can enter a cell it can scan
    for ag, f in zip(m.agents, m.observations):
        node = int(ag.name)
        ks = [k for k, t in enumerate(territories) if any(frozenset((node, w)) in t for w in g.neighbors(node))]
        assert f.inds == tuple(f"t{k}'" for k in ks) + (ag.action.name, ag.observation.next)
        assert ag.action.size == 1 + g.degree(node)  # idle + one scan per neighbour
    # targets move independently of everything else
    for v, f in zip(m.states, m.transitions):
        assert f.inds == (v.name, v.next)


def test_layout_graphs():
    assert sorted(layout("5P").edges()) == [(0, 1), (1, 2), (1, 4), (2, 3), (3, 4)]
    assert nx.is_isomorphic(layout("20D"), nx.dodecahedral_graph())
    assert layout("11H").edges() == layout("11-helix").edges()
    for key in LAYOUTS:
        g = layout(key)
        assert nx.is_connected(g) and list(g.nodes) == list(range(g.number_of_nodes()))
        for cells in g.graph["targets"]:
            assert all(g.has_edge(*c) for c in cells)
    with pytest.raises(ValueError, match="unknown layout"):
        layout("6Q")


def read_network(path):
    lines = path.read_text().splitlines()
    n = int(next(ln.split("=")[1] for ln in lines if ln.startswith("NumOfAgents=")))
    k = lines.index("Network")
    return sorted((i, j) for i in range(n) for j, x in enumerate(lines[k + 1 + i].split()[:n]) if x == "1" and i < j)


def read_compact_edges(path):
    lines = [ln.strip() for ln in path.read_text().splitlines()]
    k = next(i for i, ln in enumerate(lines) if ln.startswith("Edges:"))
    return [tuple(int(x) for x in ln.split(":")[1].split(",")) for ln in lines[k + 1:k + 1 + int(lines[k][6:])]]


def test_layouts_are_the_benchmark_files_graphs(problems):
    d = problems / "ndpomdp"
    for key, stem in (("5P", "example5P_3-1"), ("7H", "example7H_3-1"), ("11-helix", "example11_3-1"),
                      ("15-3D", "example15-3D_3-1")):
        assert sorted(layout(key).edges()) == read_network(d / f"{stem}.ndpomdp")
    assert read_network(d / "example15-mod_3-1.ndpomdp") == sorted(layout("15-3D").edges())
    # compact files: 20D is the same labelled graph; 5P and 11H are isomorphic;
    # the compact 15-3d is a different tree (FORMAT.md section 9)
    assert sorted(tuple(sorted(e)) for e in read_compact_edges(d / "20D.ndpomdp")) == sorted(layout("20D").edges())
    for key, stem in (("5P", "5P"), ("11-helix", "11H")):
        assert nx.is_isomorphic(nx.Graph(read_compact_edges(d / f"{stem}.ndpomdp")), layout(key))
    assert not nx.is_isomorphic(nx.Graph(read_compact_edges(d / "15-3d.ndpomdp")), layout("15-3D"))


def test_chains_grids_and_random_graphs():
    assert sorted(chain(5).edges()) == [(0, 1), (1, 2), (2, 3), (3, 4)]
    g = grid(3, 4)
    assert g.number_of_nodes() == 12 and g.number_of_edges() == 3 * 3 + 2 * 4
    for n, seed in ((1, 0), (2, 0), (9, 3), (30, 7)):
        r = random_layout(n, seed=seed)
        assert r.number_of_nodes() == n and nx.is_connected(r)
        assert r.number_of_edges() == (n - 1) + min(round(0.5 * n), n * (n - 1) // 2 - (n - 1))
        assert sorted(r.edges()) == sorted(random_layout(n, seed=seed).edges())
    assert sorted(random_layout(12, seed=1).edges()) != sorted(random_layout(12, seed=2).edges())
    # default territories cover every cell once, in groups of three
    cells = partition_cells(grid(3), 3)
    assert sorted(len(c) for c in cells) == [3, 3, 3, 3]
    assert sorted(tuple(sorted(e)) for c in cells for e in c) == sorted(tuple(sorted(e)) for e in grid(3).edges())
    m = sensor_network(grid(3))
    assert [v.size for v in m.states] == [4, 4, 4, 4] and len(m.rewards) == 12


def test_cli_names():
    assert resolve_model("sensors-chain:6").n_agents == 6
    assert resolve_model("sensors-grid:3").n_agents == 9
    assert resolve_model("sensors-random:7").n_agents == 7
    assert resolve_model("sensors-5P").n_agents == 5
    assert resolve_model("sensors-20D").n_agents == 20
    assert resolve_model("firefighting:3").n_agents == 3
    assert resolve_model("random-ndpomdp:4", discount=0.5).discount == 0.5
    for name, builder in BUILTINS.items():
        assert builder.summary.strip().endswith("."), f"{name} needs a one-line summary for 'info --list'"


# ---------------------------------------------------------------------------
# sensor networks: values


def two_sensors(**kw):
    return sensor_network(chain(2), targets=[[(0, 1)]], **kw)


def test_two_sensors_values_by_hand():
    # One target on the single cell: chain over (elsewhere, cell) = [[.3, .7], [.7, .3]].
    m = two_sensors()
    both, alone, idle = const_policy(m, [1, 1]), const_policy(m, [1, 0]), const_policy(m, [0, 0])
    # Uniform start is stationary: P(cell) = 1/2, reward 80/2 - 2 per step.
    assert dp.evaluate(m, both) == pytest.approx(38 / 0.1, abs=1e-9)
    assert dp.evaluate(m, alone) == pytest.approx(-1 / 0.1, abs=1e-9)
    assert dp.evaluate(m, idle) == 0.0
    # From "elsewhere": P(cell at t) = (1 - (-0.4)^t) / 2, so
    # V = sum 0.9^t (40 (1 - (-0.4)^t) - 2) = 380 - 40 / (1 + 0.36).
    m2 = two_sensors(start=["elsewhere"])
    assert dp.evaluate(m2, const_policy(m2, [1, 1])) == pytest.approx(380 - 40 / 1.36, abs=1e-9)
    # No cost, reward 10, target always in the cell (no elsewhere): 10 / (1 - 0.9).
    m3 = two_sensors(elsewhere=False, scan_cost=0.0, target_reward=10.0)
    assert dp.evaluate(m3, const_policy(m3, [1, 1])) == pytest.approx(100.0, abs=1e-9)


def test_observation_probabilities():
    m = sensor_network(chain(3), targets=[[(0, 1), (1, 2)]])
    z1 = m.observations[1]  # sensor 1 scans 0-1 or 1-2
    assert z1.inds == ("t0'", "a1", "o1'")
    t = z1.transpose(["t0'", "a1", "o1'"])
    assert t[:, 0].tolist() == [[1.0, 0.0]] * 3  # idle: never sees a target
    assert t[1, 1, 1] == 0.8 and t[2, 1, 1] == 0.1 and t[0, 1, 1] == 0.1  # scanning 0-1
    assert t[2, 2, 1] == 0.8 and t[1, 2, 1] == 0.1
    assert m.agents[1].action.labels == ("idle", "scan 0-1", "scan 1-2")


@pytest.mark.slow
@pytest.mark.parametrize(
    "kw",
    [
        dict(graph=chain(2), targets=[[(0, 1)]]),
        dict(graph=chain(3), targets=[[(0, 1), (1, 2)]], idle="leaves"),
        dict(graph=chain(3), targets=[[(0, 1)], [(1, 2)]], motion="walk", start=[1, "elsewhere"]),
        dict(graph=nx.cycle_graph(3), targets=[[(0, 1), (1, 2), (0, 2)]], elsewhere=False, motion="walk"),
    ],
)
def test_sensor_evaluation_equals_reference(kw):
    kw = dict(kw)
    m = sensor_network(kw.pop("graph"), **kw)
    for seed, nodes in ((0, 1), (1, 2), (2, 2)):
        pol = dp.random_policy(m, nodes=nodes, seed=seed)
        assert dp.evaluate(m, pol) == pytest.approx(reference_value(m, pol), abs=1e-9)


def test_sensor_errors():
    with pytest.raises(ValueError, match="not an edge"):
        sensor_network(chain(3), targets=[[(0, 2)]])
    with pytest.raises(ValueError, match="no neighbour and no idle"):
        sensor_network(nx.empty_graph(2), targets=[], idle=False)
    with pytest.raises(ValueError, match="2 target rewards for 1 targets"):
        sensor_network(chain(2), targets=[[(0, 1)]], target_reward=[1, 2])


# ---------------------------------------------------------------------------
# sensor networks against the expanded benchmark files


def match_file(file_model, mine):
    """Per agent, the file's action index for each of our actions (matched by
    observation tables), then all factors compared under that matching."""
    sizes = {v.name: v.size for v in mine.states} | {v.next: v.size for v in mine.states}
    for ag in mine.agents:
        sizes[ag.action.name] = ag.action.size
        sizes[ag.observation.next] = 2
    assert [v.size for v in file_model.states] == [v.size for v in mine.states]
    nexts = [v.next for v in mine.states]
    perm = {}
    for ag, fz, mz in zip(mine.agents, file_model.observations, mine.observations):
        inds = nexts + [ag.action.name, ag.observation.next]
        F, M = expand(fz, inds, sizes), expand(mz, inds, sizes)
        assert F.shape == M.shape  # same number of actions
        used, p = set(), []
        for a in range(ag.action.size):
            b = next((b for b in range(ag.action.size)
                      if b not in used and np.allclose(M[..., a, :], F[..., b, :], atol=1e-12, rtol=0)), None)
            assert b is not None, f"no action of agent {ag.name} in the file observes like our action {a}"
            used.add(b)
            p.append(b)
        perm[ag.action.name] = p
    names = [v.name for v in mine.states]
    file_rewards = {f.name: f for f in file_model.rewards}
    assert sorted(file_rewards) == sorted(f.name for f in mine.rewards)
    for f in mine.rewards:
        acts = [i for i in f.inds if i.startswith("a")]
        inds = names + acts
        F = expand(file_rewards[f.name], inds, sizes)[..., perm[acts[0]], :][..., perm[acts[1]]]
        np.testing.assert_allclose(expand(f, inds, sizes), F, atol=1e-12, rtol=0)
    for a, b in zip(file_model.transitions, mine.transitions):
        np.testing.assert_allclose(a.data, b.data, atol=1e-7, rtol=0)  # the files print single precision
    for a, b in zip(file_model.initial, mine.initial):
        np.testing.assert_array_equal(a.data, b.data)


def chains_of(model):
    return [f.transpose([v.name, v.next]) for v, f in zip(model.states, model.transitions)]


@pytest.mark.parametrize(
    "stem, graph, targets, rewards, start, own_chains",
    [
        ("example4_3-1", chain(4), [[(0, 1)], [(1, 2), (2, 3)]], [45, 35], [1, 1], True),
        ("example5P_3-1", layout("5P"), None, None, [1, 1], True),
        ("example11_3-1", layout("11-helix"), None, None, [6, 6], False),
        ("example15-mod_3-1", layout("15-3D"), [[(4, 8), (8, 9), (8, 12)], [(2, 6), (5, 6), (6, 10)]], [70, 90],
         [3, 3], False),
    ],
)
def test_sensor_network_reproduces_the_clean_benchmark_files(problems, stem, graph, targets, rewards, start,
                                                             own_chains):
    """With the files' conventions (no scan cost, "off" only for leaves, their
    start state; their general chains for 4 and 5P) our builder gives the same
    factors up to the order of each sensor's actions."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NdpomdpWarning)
        file_model = load_ndpomdp(problems / "ndpomdp" / f"{stem}.ndpomdp")
    mine = sensor_network(
        graph, targets, target_reward=rewards, scan_cost=0.0, idle="leaves", start=start,
        chains=chains_of(file_model) if own_chains else None,
    )
    match_file(file_model, mine)


# ---------------------------------------------------------------------------
# fire fighting on a graph


def pgmx_model(path):
    """A throwaway reader of FFG343.pgmx: variables' states and, per potential,
    a function from a parent assignment to the child distribution (or value)."""
    net = ET.parse(path).getroot().find("ProbNet")
    states = {(v.get("name"), v.get("timeSlice")): [s.get("name") for s in v.iter("State")]
              for v in net.find("Variables")}

    def evaluate(p, assign):
        if p.get("type") == "Table":
            return np.array(p.find("Values").text.split(), dtype=float)
        top = p.find("TopVariable")
        value = assign[(top.get("name"), top.get("timeSlice"))]
        for branch in p.find("Branches").findall("Branch"):
            if value in [s.get("name") for s in branch.find("States").findall("State")]:
                return evaluate(branch.find("Potential"), assign)
        raise KeyError(value)

    pots = []
    for p in net.find("Potentials"):
        vs = [(v.get("name"), v.get("timeSlice")) for v in p.find("Variables").findall("Variable")]
        pots.append((p, vs, evaluate))
    return states, pots


def test_firefighting_reproduces_FFG343(problems):
    path = problems / "FFG343.pgmx"
    states, pots = pgmx_model(path)
    m = firefighting(3, 3)
    levels = {"no fire": 0, "small fire": 1, "large fire": 2}
    codes = {"left": 0, "right": 1, "flames": 0, "no flames": 1} | levels

    def ours(var):
        name, ts = var
        if name.startswith("House "):
            return f"h{name[6:]}" + ("'" if ts == "1" else "")
        return {"A": f"a{name[1:]}", "O": f"o{name[1:]}'"}[name[0]]

    by_child = {f.children[0]: f for f in m.transitions + m.observations}
    rewards = {f.name: f for f in m.rewards}
    checked = set()
    for p, vs, evaluate in pots:
        if p.get("type") == "Uniform":
            f = next(f for f in m.initial if f.children[0] == ours(vs[0]))
            np.testing.assert_allclose(f.data, 1 / 3, atol=1e-15)
            checked.add("b0 " + f.children[0])
            continue
        if p.get("role") == "utility":
            # R_h = utility of house h's next level; ours is its expectation.
            (house,) = vs
            u = evaluate(p, {})
            child = ours(house)
            trans = by_child[child]
            expected = np.tensordot(trans.data, u, axes=([trans.inds.index(child)], [0]))
            r = rewards[f"R{house[0][6:]}"]
            assert r.inds == tuple(i for i in trans.inds if i != child)
            np.testing.assert_allclose(r.data, expected, atol=1e-15)
            checked.add("R " + child)
            continue
        child, parents = vs[0], vs[1:]
        f = by_child[ours(child)]
        assert set(f.parents) == {ours(v) for v in parents}
        for combo in itertools.product(*[states[v] for v in parents]):
            assign = dict(zip(parents, combo))
            where = {ours(v): codes[c] for v, c in assign.items()}
            mine = f.data[tuple(where.get(i, slice(None)) for i in f.inds)]
            np.testing.assert_allclose(mine, evaluate(p, assign), atol=1e-15)
        checked.add(f.children[0])
    assert len(checked) == 4 + 4 + 3 + 4  # initial, transitions, observations, rewards


def test_firefighting_structure():
    m = firefighting(4, 3)
    assert [v.name for v in m.states] == ["h1", "h2", "h3", "h4", "h5"]
    assert m.transitions[0].inds == ("h1", "h2", "a1", "h1'")
    assert m.transitions[2].inds == ("h2", "h3", "h4", "a2", "a3", "h3'")
    assert m.transitions[4].inds == ("h4", "h5", "a4", "h5'")
    assert [f.inds for f in m.observations][3] == ("h4'", "h5'", "a4", "o4'")
    assert [f.inds for f in m.rewards][0] == ("h1", "h2", "a1")
    assert [f.inds for f in firefighting(4, 3, reward="current").rewards][0] == ("h1",)


def test_firefighting_rules():
    assert house_transition(0, False, 0, 3).tolist() == [1, 0, 0]  # no spontaneous fire
    assert house_transition(0, True, 0, 3).tolist() == [0.2, 0.8, 0]
    assert house_transition(1, False, 0, 3).tolist() == [0, 0.6, 0.4]
    assert house_transition(2, False, 0, 3).tolist() == [0, 0, 1]
    assert house_transition(2, False, 1, 3).tolist() == [0, 1, 0]
    assert house_transition(1, True, 1, 3).tolist() == [0.6, 0.4, 0]
    assert house_transition(2, True, 2, 3).tolist() == [1, 0, 0]


def test_firefighting_values_by_hand():
    # One agent, two houses, levels {0, 1}; the agent always goes right (house 2).
    # From (1, 0): house 1 is at the top level with nobody there, so it stays;
    # house 2 has the agent and a burning neighbour but no fire, so it stays 0:
    # -1 per step, V = -10 under both reward conventions.
    # From (1, 1): house 2 stays burning w.p. 0.4 per step, then stays out:
    # current: V = -10 - 1/(1 - 0.9*0.4); next: V = -10 - 0.4/(1 - 0.36).
    for reward, v11 in (("current", -10 - 1 / 0.64), ("next", -10 - 0.4 / 0.64)):
        m = firefighting(1, 2, reward=reward)
        vf = value_function(m, const_policy(m, [1]))
        assert vf.inds == ("h1", "h2", "n_1")
        assert vf.table[1, 0, 0] == pytest.approx(-10, abs=1e-9)
        assert vf.table[1, 1, 0] == pytest.approx(v11, abs=1e-9)
        assert vf.table[0, 0, 0] == pytest.approx(0, abs=1e-12)  # no fire stays no fire


@pytest.mark.parametrize("n_agents, levels", [(1, 3), (2, 2), (2, 3)])
def test_firefighting_evaluation_equals_reference(n_agents, levels):
    m = firefighting(n_agents, levels)
    for seed, nodes in ((0, 1), (1, 2)):
        pol = dp.random_policy(m, nodes=nodes, seed=seed)
        assert dp.evaluate(m, pol) == pytest.approx(reference_value(m, pol), abs=1e-9)


# ---------------------------------------------------------------------------
# random ND-POMDPs


def test_random_ndpomdp_is_deterministic_for_a_seed():
    a, b = random_ndpomdp(chain(4), seed=5), random_ndpomdp(chain(4), seed=5)
    c = random_ndpomdp(chain(4), seed=6)
    fa = a.initial + a.transitions + a.observations + a.rewards
    fb = b.initial + b.transitions + b.observations + b.rewards
    fc = c.initial + c.transitions + c.observations + c.rewards
    assert all(np.array_equal(x.data, y.data) and x.inds == y.inds for x, y in zip(fa, fb))
    assert not all(np.array_equal(x.data, y.data) for x, y in zip(fa, fc))


def test_random_ndpomdp_structure():
    m = random_ndpomdp(nx.star_graph(3), n_local_states=[2, 3, 2, 4], n_actions=3, n_observations=2, seed=1)
    assert [v.size for v in m.states] == [2, 3, 2, 4]
    for k, (ag, t, z) in enumerate(zip(m.agents, m.transitions, m.observations)):
        assert t.inds == (f"s{k}", f"a{k}", f"s{k}'")  # transition independence
        assert z.inds == (f"s{k}'", f"a{k}", f"o{k}'")
    assert [f.inds for f in m.rewards] == [("s0", f"s{k}", "a0", f"a{k}") for k in (1, 2, 3)]
    m = random_ndpomdp(chain(3), shared_states=3, edge_states=2, seed=2)
    assert [v.name for v in m.states] == ["s0", "s1", "s2", "u", "u0-1", "u1-2"]
    assert m.transitions[1].inds == ("s1", "u", "a1", "s1'")
    assert m.observations[1].inds == ("s1'", "u'", "u0-1'", "u1-2'", "a1", "o1'")
    assert m.rewards[1].inds == ("s1", "s2", "u", "u1-2", "a1", "a2")
    h = random_ndpomdp([("x", "y", "z"), ("z", "w")], seed=0)
    assert [a.name for a in h.agents] == ["x", "y", "z", "w"]
    assert [f.inds for f in h.rewards] == [("sx", "sy", "sz", "ax", "ay", "az"), ("sz", "sw", "az", "aw")]


def test_random_ndpomdp_constant_reward_by_hand():
    # every reward entry is 5 and there are two links: 2 * 5 / (1 - 0.9) for any policy
    m = random_ndpomdp(chain(3), reward_range=(5.0, 5.0), seed=3)
    for seed in range(2):
        assert dp.evaluate(m, dp.random_policy(m, nodes=2, seed=seed)) == pytest.approx(100.0, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize(
    "graph, kw",
    [(chain(2), {}), (chain(3), dict(shared_states=2)), (chain(2), dict(edge_states=2, n_actions=3)),
     ([(0, 1, 2)], dict(n_local_states=[2, 1, 2]))],
)
def test_random_ndpomdp_evaluation_equals_reference(graph, kw):
    m = random_ndpomdp(graph, seed=4, **kw)
    for seed, nodes in ((0, 1), (1, 2)):
        pol = dp.random_policy(m, nodes=nodes, seed=seed)
        assert dp.evaluate(m, pol) == pytest.approx(reference_value(m, pol), abs=1e-9)


@pytest.mark.slow
def test_custom_ndpomdp_example_runs(capsys):
    space = runpy.run_path(str(REPO / "examples" / "custom_ndpomdp.py"), run_name="__main__")
    out = capsys.readouterr().out
    model = space["model"]
    random_value = float(re.search(r"random 2-node policy, value (\S+)$", out, re.M).group(1))
    em, exact = map(float, re.search(r"EM, 2 nodes, 3 restarts: value (\S+) \(exact: (\S+)\)$", out, re.M).groups())
    # The random policy's value, by brute force, as printed.
    assert f"{random_value:.4f}" == f"{reference_value(model, dp.random_policy(model, nodes=2, seed=0)):.4f}"
    assert em == exact and em > random_value + 5
    # Never acting earns nothing and costs nothing (value 0, by hand): EM does better.
    wait = dp.JointPolicy([dp.FSC.deterministic([0], [[0, 0]], 2)] * 3)
    assert reference_value(model, wait) == 0.0 and em > 0.5
