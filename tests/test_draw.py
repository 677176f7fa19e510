"""The pictures: every model's DBN can be drawn, and no label covers a node or another label.

The boxes are the ones matplotlib draws: each text's extent (with its
background box) and each node's patch, measured on the Agg canvas.
"""

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.controllers.periodic import periodic_fsc
from decpomdp.dbn import Factor, Variable
from decpomdp.draw import controller_edges, dbn_dot, dbn_graph, draw_dbn, draw_policy, policy_dot

pytest.importorskip("matplotlib")


# -- models whose variables appear in one kind of factor only ------------------------------
def two_agents(reward_inds, observation_inds=("s'",), transition_inds=("s", "a0")):
    """A small two-agent model: state s, actions a0, a1, observations o0', o1'."""
    s = Variable("s", ["x", "y"])
    agents = [dp.Agent(str(i), Variable(f"a{i}", ["u", "v"]), Variable(f"o{i}", ["p", "q"])) for i in range(2)]
    initial = [Factor([0.5, 0.5], ["s"], children=["s"])]
    transition = [Factor(np.full((2,) * (len(transition_inds) + 1), 0.5), [*transition_inds, "s'"],
                         children=["s'"])]
    observations = [Factor(np.full((2,) * (len(observation_inds) + 1), 0.5), [*observation_inds, f"o{i}'"],
                           children=[f"o{i}'"]) for i in range(2)]
    reward = [Factor(np.arange(2.0 ** len(reward_inds)).reshape((2,) * len(reward_inds)), list(reward_inds),
                     name="r")]
    return dp.DecPOMDP(agents, [s], initial, transition, observations, reward, discount=0.9, name="edge-cases")


EDGE_CASES = {
    # a1 changes nothing but the reward; a0 only the transition
    "action only in the reward": two_agents(("s", "a1")),
    # a1 is read by the observations only, a0 by the transition and the reward
    "action only in the observations": two_agents(("s", "a0"), observation_inds=("s'", "a1")),
    # the next state does not depend on the state: s is read by the reward alone, s' by the observations
    "state only in one slice": two_agents(("s", "a0", "a1"), transition_inds=("a0",)),
}


@pytest.mark.parametrize("case", sorted(EDGE_CASES))
def test_every_variable_of_every_factor_is_drawn_with_its_kind(case, tmp_path):
    model = EDGE_CASES[case]
    g = dbn_graph(model)
    variables = {ind for f in model.initial + model.transitions + model.observations + model.rewards for ind in f.inds}
    assert variables <= set(g.nodes)
    kinds = {n: d["kind"] for n, d in g.nodes(data=True)}
    assert kinds["a0"] == kinds["a1"] == "action" and kinds["o0'"] == kinds["o1'"] == "observation"
    assert kinds["s"] == kinds["s'"] == "state" and kinds["R"] == "reward"  # one reward factor: R
    assert {d["slice"] for n, d in g.nodes(data=True) if n.endswith("'")} == {1}
    assert {(u, "R") for u in model.rewards[0].inds} == {(u, v) for u, v in g.edges() if v == "R"}
    fig = draw_dbn(model, tmp_path / "dbn.png")
    assert {t.get_text() for t in fig.axes[0].texts} >= set(g.nodes)
    assert dbn_dot(model).count(" -> ") == g.number_of_edges()


# -- no label covers a node or another label -------------------------------------------------
def drawn_boxes(fig):
    """Per axes: ``(labels, nodes)``, the pixel extents of every text (with its background box)
    and of every node patch (the patches that are not arrows)."""
    from matplotlib.patches import FancyArrowPatch

    renderer = fig.canvas.get_renderer()
    fig.canvas.draw()
    out = []
    for ax in fig.axes:
        labels = []
        for t in ax.texts:
            box = t.get_window_extent(renderer)
            if t.get_bbox_patch() is not None:
                box = t.get_bbox_patch().get_window_extent(renderer)
            labels.append((t.get_text(), box))
        nodes = [p.get_window_extent(renderer) for p in ax.patches if not isinstance(p, FancyArrowPatch)]
        out.append((labels, nodes))
    return out


def overlaps(a, b, slack=0.5) -> bool:
    return a.x0 + slack < b.x1 and b.x0 + slack < a.x1 and a.y0 + slack < b.y1 and b.y0 + slack < a.y1


def inside(inner, outer) -> bool:
    return (outer.x0 - 0.5 <= inner.x0 and inner.x1 <= outer.x1 + 0.5 and outer.y0 - 0.5 <= inner.y0
            and inner.y1 <= outer.y1 + 0.5)


def clashes(fig) -> list:
    """Every pair of labels that overlap, every label that overlaps a node it does not sit in,
    every two nodes that overlap, and every label cut by the edge of the figure."""
    found = []
    width, height = fig.canvas.get_width_height()
    for labels, nodes in drawn_boxes(fig):
        for i, (text, box) in enumerate(labels):
            if box.x0 < -0.5 or box.y0 < -0.5 or box.x1 > width + 0.5 or box.y1 > height + 0.5:
                found.append(f"{text!r} is cut by the figure's edge")
            for other, obox in labels[i + 1:]:
                if overlaps(box, obox):
                    found.append(f"labels {text!r} and {other!r} overlap")
            for node in nodes:
                if overlaps(box, node) and not inside(box, node):
                    found.append(f"label {text!r} covers a node")
        for i, a in enumerate(nodes):
            for b in nodes[i + 1:]:
                if overlaps(a, b):
                    found.append("two nodes overlap")
    return found


def three_sites():
    """The custom model of the gallery and of the models guide: three sites on a line."""
    T = np.array([[[0.7, 0.3], [0.7, 0.3]], [[0.1, 0.9], [0.6, 0.4]]])
    Z = np.array([[0.8, 0.2], [0.2, 0.8]])
    states = [Variable(f"s{i}", ["quiet", "busy"]) for i in range(3)]
    agents = [dp.Agent(str(i), Variable(f"a{i}", ["wait", "act"]), Variable(f"o{i}", ["calm", "noise"]))
              for i in range(3)]
    initial = [Factor([0.5, 0.5], [s.name], children=[s.name]) for s in states]
    transitions = [Factor(T, [s.name, a.action.name, s.next], children=[s.next]) for s, a in zip(states, agents)]
    observations = [Factor(Z, [s.next, a.observation.next], children=[a.observation.next])
                    for s, a in zip(states, agents)]

    def link(i, j):
        R = np.zeros((2, 2, 2, 2))
        R[1, 1, 1, 1] = 10.0
        R -= np.array([0, 1.0])[None, None, :, None] + np.array([0, 1.0])[None, None, None, :]
        return Factor(R, [f"s{i}", f"s{j}", f"a{i}", f"a{j}"], name=f"r{i}-{j}")

    return dp.DecPOMDP(agents, states, initial, transitions, observations, [link(0, 1), link(1, 2)],
                       discount=0.9, name="three-sites")


DBN_MODELS = {"dectiger": dp.models.dectiger, "three-sites": three_sites,
              "firefighting:3": lambda: dp.models.get("firefighting:3"),
              "sensors-5P": lambda: dp.models.get("sensors-5P"), "dectiger:3": lambda: dp.models.get("dectiger:3"),
              **{f"edge case: {k}": (lambda k=k: EDGE_CASES[k]) for k in EDGE_CASES}}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(DBN_MODELS))
def test_no_label_of_a_dbn_covers_a_node_or_another_label(name):
    model = DBN_MODELS[name]()
    fig = draw_dbn(model)
    assert clashes(fig) == []
    # The same at the gallery's fixed sizes, where the fonts shrink to fit.
    assert clashes(draw_dbn(model, size=(700, 420))) == []


def fifteen_nodes(seed=3):
    """A 15-node controller: layers of a periodic controller, mostly deterministic, a few
    stochastic moves and actions, and a loop."""
    rng = np.random.default_rng(seed)
    c = periodic_fsc(5, 3, 3, 2, rng=rng)
    lam = np.zeros_like(c.lam)
    for n in range(15):
        for o in range(2):
            row = c.lam[n, o] * (c.lam[n, o] > 0.3) if n % 4 == 0 else np.eye(15)[np.argmax(c.lam[n, o])]
            lam[n, o] = row / row.sum()
    pi = np.eye(3)[rng.integers(0, 3, 15)]
    pi[2] = [0.5, 0.3, 0.2]
    return dp.FSC(c.nu, pi, lam)


def deterministic_fifteen(seed=5):
    """A 15-node deterministic controller with loops, moves back and moves across columns."""
    rng = np.random.default_rng(seed)
    return dp.FSC.deterministic(rng.integers(0, 3, 15), rng.integers(0, 15, (15, 2)), 3)


@pytest.fixture(scope="module")
def tiger_pipeline():
    """The Dec-Tiger gallery page's policy (9-node periodic controllers)."""
    return dp.solve(dp.models.dectiger(), nodes=3, restarts=2, seed=0, max_iter=300).policy


POLICIES = {
    "15 nodes, layered": lambda: (dp.JointPolicy([fifteen_nodes(), fifteen_nodes(4)]), dp.models.dectiger()),
    "15 nodes, deterministic": lambda: (dp.JointPolicy([deterministic_fifteen(), deterministic_fifteen(6)]),
                                        dp.models.dectiger()),
    "random 4 nodes, no model": lambda: (dp.random_policy(dp.models.dectiger(), 4, seed=0), None),
    "mealy": lambda: (dp.random_policy(dp.models.get("recycling"), 2, seed=0, kind="mealy"),
                      dp.models.get("recycling")),
    "three sites": lambda: (dp.random_policy(three_sites(), 2, seed=1), three_sites()),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(POLICIES))
def test_no_label_of_a_controller_covers_a_node_or_another_label(name):
    policy, model = POLICIES[name]()
    fig = draw_policy(policy, model=model)
    assert clashes(fig) == []
    labels = [t for labels, _ in drawn_boxes(fig) for t, _ in labels]
    # One label per node and per (node, successor) pair drawn.
    pairs = sum(len(controller_edges(c, [f"o{o}" for o in range(9)], [f"a{a}" for a in range(9)]))
                for c in policy.controllers)
    assert len(labels) == sum(c.size for c in policy.controllers) + pairs


@pytest.mark.slow
def test_the_dectiger_gallery_policy_reads(tiger_pipeline):
    model = dp.models.dectiger()
    assert [c.size for c in tiger_pipeline.controllers] == [9, 9]
    for size in (None, (1000, 500)):
        assert clashes(draw_policy(tiger_pipeline, model=model, size=size)) == []


def test_edges_are_merged_per_successor_and_probabilities_shown_below_1():
    obs, acts = ["calm", "noise"], ["wait", "act"]
    c = dp.FSC([1.0, 0.0], [[0.75, 0.25], [0.0, 1.0]], [[[0.4, 0.6], [0.0, 1.0]], [[1.0, 0.0], [1.0, 0.0]]])
    edges = [(e.source, e.target, e.label()) for e in controller_edges(c, obs, acts)]
    assert edges == [(0, 0, "calm 0.4"), (0, 1, "calm 0.6, noise"), (1, 0, "any")]
    dot = policy_dot(dp.JointPolicy([c]), None)
    assert '"0:n0" [label="n0\\nstart\\na0 0.75\\na1 0.25"' in dot and '"0:n0" -> "0:n1" [label="o0 0.6, o1"' in dot
    fig = draw_policy(dp.JointPolicy([c]))
    assert fig.axes[0].get_title() == "agent 0: 2 nodes"  # numbered from 0 without a model, as in the file
    legend = fig.texts[-1].get_text().replace("\n", " ")
    assert "printed only where it is below 1" in legend and "'any': every one" in legend
