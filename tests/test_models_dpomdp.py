"""Reading and writing MADP's .dpomdp files.

Expected numbers come from the published problem definitions, from hand
calculation on the small inline texts, or from independent computations on the
files' own lines; none are copied from this reader's output.
"""

import gzip
import re

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.cli import main
from decpomdp.dbn import Factor, Variable
from decpomdp.models import DecPOMDP, from_joint_tables, joint_tables, make_agents
from decpomdp.models.formats import DpomdpParseError, load_dpomdp, save_dpomdp

# (|S|, |A_i|, |O_i|) from the published definitions of the benchmarks.
SIZES = {
    "dectiger": (2, 3, 2),
    "broadcastChannel": (4, 2, 2),
    "recycling": (4, 3, 2),
    "GridSmall": (16, 5, 2),
    "boxPushingUAI07": (100, 4, 5),
    "Mars": (256, 6, 8),
    "fireFighting_2_3_3": (432, 3, 2),
}


def valid_files(problems):
    return sorted(p for p in problems.glob("*.dpomdp") if p.name != "example.dpomdp")


def tables(model):
    return [np.asarray(t) for t in joint_tables(model)]


def bits(array):
    """Bytes of a float array: equality is bitwise (tells 0.0 from -0.0)."""
    return np.ascontiguousarray(array, dtype=float).tobytes()


def write(tmp_path, text, name="m.dpomdp"):
    path = tmp_path / name
    path.write_text(text)
    return path


def line_of(text, line):
    """1-based number of the first line of ``text`` equal to ``line``."""
    return text.splitlines().index(line) + 1


# Two agents, two states; joint actions: 0 (stay stay), 1 (stay go), 2 (go stay), 3 (go go).
PREAMBLE = """\
agents: 2
discount: 0.95
values: reward
states: left right
start:
uniform
actions:
stay go
stay go
observations:
quiet loud
quiet loud
"""
VALID_TO = "T: * :\nidentity\nO: * :\nuniform\n"


# -- the benchmark files ---------------------------------------------------------------------

@pytest.mark.slow
def test_every_benchmark_file_loads_with_published_sizes(problems):
    names = {p.name[: -len(".dpomdp")] for p in valid_files(problems)}
    assert set(SIZES) <= names
    for path in valid_files(problems):
        m = load_dpomdp(path)
        assert m.name == path.name[: -len(".dpomdp")]
        assert m.n_agents == 2
        if m.name in SIZES:
            S, A, O = SIZES[m.name]
            assert (m.n_states, [a.action.size for a in m.agents], [a.observation.size for a in m.agents]) == (
                S, [A, A], [O, O])


def test_example_file_is_refused_at_its_first_bad_line(problems):
    path = problems / "example.dpomdp"
    text = path.read_text()
    # Agent 2 declares '2' actions (indices 0 and 1); "T: 1 2 :" is the first
    # line to use index 2.  Every earlier T line is in range.
    bad = line_of(text, "T: 1 2 :")
    with pytest.raises(DpomdpParseError) as info:
        load_dpomdp(path)
    message = str(info.value)
    assert "example.dpomdp" in message
    assert f":{bad}:" in message
    assert "out of range" in message and "agent 2" in message
    assert info.value.line == bad


def test_dectiger_file_matches_published_tables(problems):
    m = load_dpomdp(problems / "dectiger.dpomdp")
    b0, T, O, R = tables(m)
    assert m.discount == 1.0 and m.agents[0].action.labels == ("listen", "open-left", "open-right")
    np.testing.assert_array_equal(b0, [0.5, 0.5])
    # both listen (joint action 0): the tiger stays, each agent hears correctly w.p. 0.85
    np.testing.assert_array_equal(T[:, 0, :], np.eye(2))
    np.testing.assert_allclose(O[0, 0], [0.85 * 0.85, 0.85 * 0.15, 0.15 * 0.85, 0.15 * 0.15])
    np.testing.assert_allclose(T[:, 1:, :], 0.5)
    np.testing.assert_allclose(O[1:], 0.25)
    # Nair et al.'s table (tiger-left; actions listen, open-left, open-right)
    expected_left = np.array([[-2, -101, 9], [-101, -50, -100], [9, -100, 20]]).reshape(-1)
    np.testing.assert_array_equal(R[0], expected_left)


def expected_reward_from_next_state_lines(path, model):
    """R(s, ja) = sum_s' T(s'|s, ja) r(s') from the file's lines of the form
    'R: * : * : <s'> : * : r' (the only R lines in these files), computed here
    independently of the reader's reward bookkeeping."""
    text = path.read_text()
    lines = re.findall(r"^R:\s*\*\s*:\s*\*\s*:\s*(\S+)\s*:\s*\*\s*:\s*(\S+)\s*$", text, flags=re.M)
    assert len(lines) == len([ln for ln in text.splitlines() if ln.startswith("R:")])
    labels = model.states[0].labels
    r = np.zeros(len(labels))
    for state, value in lines:
        r[int(state) if state.isdigit() else labels.index(state)] = float(value)
    _, T, _, _ = tables(model)
    return np.einsum("sat,t->sa", T, r), r


@pytest.mark.parametrize("name", ["GridSmall", "fireFighting_2_3_3"])
def test_rewards_that_depend_on_the_next_state_become_expectations(problems, name):
    path = problems / f"{name}.dpomdp"
    m = load_dpomdp(path)
    expected, r = expected_reward_from_next_state_lines(path, m)
    assert np.count_nonzero(r) > 1  # the reward really depends on s'
    _, _, _, R = tables(m)
    np.testing.assert_allclose(R, expected, rtol=0, atol=1e-12)
    assert len(np.unique(R)) > 2  # ... so the expectation varies with (s, ja)


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".dpomdp", ".dpomdp.gz"])
def test_round_trip_is_exact_for_every_file(problems, tmp_path, suffix):
    for path in valid_files(problems):
        m = load_dpomdp(path)
        out = tmp_path / (m.name + suffix)
        save_dpomdp(m, out)
        back = load_dpomdp(out)
        assert back.name == m.name and back.discount == m.discount
        assert [a.name for a in back.agents] == [a.name for a in m.agents]
        assert [v.labels for v in back.variables_list()] == [v.labels for v in m.variables_list()]
        for f, g in zip(m.initial + m.transitions + m.observations + m.rewards,
                        back.initial + back.transitions + back.observations + back.rewards):
            assert f.inds == g.inds and bits(f.data) == bits(g.data), (path.name, f.name)


def test_discount_override(problems):
    assert load_dpomdp(problems / "dectiger.dpomdp").discount == 1.0
    assert load_dpomdp(problems / "dectiger.dpomdp", discount=0.9).discount == 0.9
    assert dp.load(problems / "Mars.dpomdp", discount=0.9).discount == 0.9


def test_builtin_dectiger_has_the_value_of_the_file(problems):
    builtin = dp.models.dectiger()
    filed = dp.load(problems / "dectiger.dpomdp", discount=0.9)
    for seed in range(5):
        policy = dp.random_policy(builtin, nodes=2, seed=seed)
        assert abs(dp.evaluate(builtin, policy) - dp.evaluate(filed, policy)) < 1e-9


def test_gzip_files_are_read(problems, tmp_path):
    out = tmp_path / "dectiger.dpomdp.gz"
    out.write_bytes(gzip.compress((problems / "dectiger.dpomdp").read_bytes()))
    m = load_dpomdp(out)
    assert m.name == "dectiger"
    for x, y in zip(tables(m), tables(load_dpomdp(problems / "dectiger.dpomdp"))):
        assert bits(x) == bits(y)


def test_split_observations(problems):
    joint = load_dpomdp(problems / "dectiger.dpomdp", discount=0.9)
    split = load_dpomdp(problems / "dectiger.dpomdp", discount=0.9, split_observations=True)
    assert len(joint.observations) == 1 and len(split.observations) == 2
    listen = split.observations[0].data[0, 0]  # P(o_1' | listen, listen, s')
    np.testing.assert_allclose(listen, [[0.85, 0.15], [0.15, 0.85]], atol=1e-12)
    np.testing.assert_allclose(tables(split)[2], tables(joint)[2], atol=1e-12)
    policy = dp.random_policy(joint, nodes=2, seed=3)
    assert abs(dp.evaluate(joint, policy) - dp.evaluate(split, policy)) < 1e-9


def test_split_observations_keeps_a_correlated_table_joint(tmp_path):
    # The two agents always hear the same thing: not a product of marginals.
    text = PREAMBLE + "T: * :\nidentity\nO: * :\n0.5 0 0 0.5\n0.5 0 0 0.5\n"
    m = load_dpomdp(write(tmp_path, text), split_observations=True)
    assert len(m.observations) == 1


# -- random and factored models --------------------------------------------------------------

AWKWARD_LABELS = ["with space", "colon:inside", "hash#inside", 'quote"inside', "back\\slash", "uniform", "7", "*",
                  "T", "plain"]


def random_labels(rng, n, prefix):
    style = rng.integers(3)
    if style == 0:
        return n  # a count: labels '0'..'n-1'
    if style == 1:
        return [f"{prefix}{k}-x_{k}" for k in range(n)]
    return [str(x) for x in rng.choice(AWKWARD_LABELS, size=n, replace=False)]


def random_distribution(rng, shape):
    p = rng.dirichlet(np.ones(shape[-1]), size=shape[:-1])
    p[rng.random(p.shape) < 0.3] = 0.0  # sparse rows exercise the writer's sparse lines
    p[..., 0] += (p.sum(axis=-1) == 0)
    return p / p.sum(axis=-1, keepdims=True)


def random_model(seed):
    rng = np.random.default_rng(seed)
    A = [int(x) for x in rng.integers(1, 4, size=3)]
    Os = [int(x) for x in rng.integers(1, 3, size=3)]
    S = int(rng.integers(1, 5))
    names = [["1", "2", "3"], ["alice", "bob", "carol"], ["agent one", "x", "z'z"]][seed % 3]
    agents = make_agents([random_labels(rng, n, "act") for n in A], [random_labels(rng, n, "obs") for n in Os],
                         names=names)
    T = random_distribution(rng, (S, *A, S))
    T[T == 0] = -0.0  # a legal probability whose sign must survive the round trip
    O = random_distribution(rng, (*A, S, int(np.prod(Os)))).reshape(*A, S, *Os)
    R = rng.normal(size=(S, *A)) * 10.0 ** int(rng.integers(-3, 4))
    R[rng.random(R.shape) < 0.2] = 0.0
    R.flat[0] = -0.0
    b0 = random_distribution(rng, (S,))
    return from_joint_tables(f"random{seed}", random_labels(rng, S, "s"), agents, b0, T, O, R,
                             discount=float(rng.uniform(0.5, 1.0)))


@pytest.mark.parametrize("seed", range(12))
def test_round_trip_is_exact_for_random_three_agent_models(tmp_path, seed):
    m = random_model(seed)
    path = tmp_path / "random.dpomdp"
    save_dpomdp(m, path)
    back = load_dpomdp(path)
    assert back.discount == m.discount
    assert [a.name for a in back.agents] == [a.name for a in m.agents]
    assert [v.labels for v in back.variables_list()] == [v.labels for v in m.variables_list()]
    for f, g in zip(m.initial + m.transitions + m.observations + m.rewards,
                    back.initial + back.transitions + back.observations + back.rewards):
        assert f.inds == g.inds and bits(f.data) == bits(g.data), f.name


def test_factored_models_are_flattened_with_joined_state_labels(tmp_path):
    x, y = Variable("x", ["a", "b"]), Variable("y", ["c", "d"])
    agents = make_agents([["go", "wait"]], [["see", "miss"]])
    dom = {"x": x, "y": y, "a1": agents[0].action, "o1": agents[0].observation}
    m = DecPOMDP(
        agents, [x, y],
        initial=[Factor([0.25, 0.75], ["x"], children=["x"], domains=dom),
                 Factor([1.0, 0.0], ["y"], children=["y"], domains=dom)],
        transitions=[Factor([[[0.9, 0.1], [0.3, 0.7]], [[0.2, 0.8], [0.5, 0.5]]], ["x", "a1", "x'"],
                            children=["x'"], domains=dom),
                     Factor([[0.6, 0.4], [0.1, 0.9]], ["x'", "y'"], children=["y'"], domains=dom)],
        observations=[Factor([[0.7, 0.3], [0.05, 0.95]], ["y'", "o1'"], children=["o1'"], domains=dom)],
        rewards=[Factor([1.0, -2.0], ["x"], domains=dom), Factor([[0.5, 0.0], [0.0, 3.0]], ["y", "a1"], domains=dom)],
        discount=0.9, name="factored")
    path = tmp_path / "factored.dpomdp"
    save_dpomdp(m, path)
    back = load_dpomdp(path)
    assert back.states[0].labels == ("a_c", "a_d", "b_c", "b_d")
    b0, T, O, R = tables(back)
    np.testing.assert_array_equal(b0, [0.25, 0.0, 0.75, 0.0])
    # R(x=b, y=d, go) = -2 + 0 ; R(x=a, y=c, go) = 1 + 0.5
    assert R[3, 0] == -2.0 and R[0, 0] == 1.5
    # P(x'=b, y'=d | x=a, y=*, go) = 0.1 * 0.9
    assert T[0, 0, 3] == pytest.approx(0.1 * 0.9, abs=1e-15)
    for u, v in zip(tables(m), (b0, T, O, R)):
        assert bits(u) == bits(v)


def test_builtin_dectiger_round_trips_through_a_file(tmp_path):
    m = dp.models.dectiger()
    path = tmp_path / "tiger.dpomdp"
    dp.save(m, path)
    back = dp.load(path)
    assert back.discount == 0.9 and back.states[0].labels == ("tiger-left", "tiger-right")
    for u, v in zip(tables(m), tables(back)):
        assert bits(u) == bits(v)


# -- syntax forms ----------------------------------------------------------------------------------

def test_wildcards_in_every_position_and_overrides(tmp_path):
    text = PREAMBLE + """\
T: * :
uniform
T: go * : left :
0.0 1.0
T: * stay : * : * : 0.5
O: * : * : * : 0.25
O: go go : right : loud * : 0.5
O: go go : right : quiet * : 0.0
R: * : right : * : * : 1
R: * go : * : * : * : 4
"""
    _, T, O, R = tables(load_dpomdp(write(tmp_path, text)))
    # Only (s=left, go go) keeps the [0, 1] row: (go stay) was overwritten by '* stay'.
    expected = np.full((2, 4, 2), 0.5)
    expected[0, 3] = [0.0, 1.0]
    np.testing.assert_array_equal(T, expected)
    expected_O = np.full((4, 2, 4), 0.25)
    expected_O[3, 1] = [0.0, 0.0, 0.5, 0.5]  # (quiet quiet), (quiet loud), (loud quiet), (loud loud)
    np.testing.assert_array_equal(O, expected_O)
    np.testing.assert_array_equal(R, [[0, 4, 0, 4], [1, 4, 1, 4]])


def test_identity_uniform_and_matrix_forms(tmp_path):
    text = PREAMBLE + """\
T: stay stay :
identity
T: stay go :
uniform
T: go stay :
0.2 0.8
0.6 0.4
T: go go : right :
uniform
T: go go : left :
0.3 0.7
O: * :
uniform
O: stay stay :
0.1 0.2 0.3 0.4
0.4 0.3 0.2 0.1
O: go go : left :
1 0 0 0
"""
    _, T, O, _ = tables(load_dpomdp(write(tmp_path, text)))
    np.testing.assert_array_equal(T[:, 0], np.eye(2))
    np.testing.assert_array_equal(T[:, 1], 0.5)
    np.testing.assert_array_equal(T[:, 2], [[0.2, 0.8], [0.6, 0.4]])
    np.testing.assert_array_equal(T[:, 3], [[0.3, 0.7], [0.5, 0.5]])
    np.testing.assert_array_equal(O[0], [[0.1, 0.2, 0.3, 0.4], [0.4, 0.3, 0.2, 0.1]])
    np.testing.assert_array_equal(O[1], 0.25)
    np.testing.assert_array_equal(O[3], [[1, 0, 0, 0], [0.25, 0.25, 0.25, 0.25]])


def test_per_agent_tokens_and_joint_indices_agree(tmp_path):
    head = PREAMBLE.replace("stay go\nstay go\n", "x y z\np q\n")
    # agent 0 most significant: joint index = 2 * a1 + a2, so 5 = (z, q) and 2 = (y, p)
    by_name = head + "T: * :\nidentity\nT: z q : left : right : 1\nT: z q : left : left : 0\n" \
                     "O: * :\nuniform\nO: y p : right : loud quiet : 1\nO: y p : right : quiet quiet : 0\n" \
                     "O: y p : right : quiet loud : 0\nO: y p : right : loud loud : 0\n"
    by_index = head + "T: * :\nidentity\nT: 5 : 0 : 1 : 1\nT: 2 1 : 0 : 0 : 0\n" \
                      "O: * :\nuniform\nO: 2 : 1 : 2 : 1\nO: 1 p : 1 : 0 : 0\n" \
                      "O: y 0 : right : 0 1 : 0\nO: 2 : right : 3 : 0\n"
    a = tables(load_dpomdp(write(tmp_path, by_name, "a.dpomdp")))
    b = tables(load_dpomdp(write(tmp_path, by_index, "b.dpomdp")))
    for u, v in zip(a, b):
        np.testing.assert_array_equal(u, v)
    T, O = a[1], a[2]
    assert T[0, 5].tolist() == [0.0, 1.0] and T[0, 4].tolist() == [1.0, 0.0]
    assert O[2, 1].tolist() == [0.0, 0.0, 1.0, 0.0]


@pytest.mark.parametrize("start, expected", [
    ("start:\nuniform", [0.25, 0.25, 0.25, 0.25]),
    ("start: uniform", [0.25, 0.25, 0.25, 0.25]),
    ("start:\n0.1 0.2 0.3 0.4", [0.1, 0.2, 0.3, 0.4]),
    ("start: 0.1 0.2 0.3 0.4", [0.1, 0.2, 0.3, 0.4]),
    ("start: s2", [0, 0, 1, 0]),
    ("start: 3", [0, 0, 0, 1]),
    ("start include: s0 2", [0.5, 0, 0.5, 0]),
    ("start exclude: s1", [1 / 3, 0, 1 / 3, 1 / 3]),
    ("start exclude: 0 s3 3", [0, 0.5, 0.5, 0]),
])
def test_start_forms(tmp_path, start, expected):
    text = PREAMBLE.replace("states: left right", "states: s0 s1 s2 s3").replace("start:\nuniform", start) + VALID_TO
    b0 = tables(load_dpomdp(write(tmp_path, text)))[0]
    np.testing.assert_allclose(b0, expected, rtol=0, atol=1e-15)


def test_counts_names_and_agent_names(tmp_path):
    text = """\
agents: alice bob
discount: 1
values: reward
states: 3
start: 0
actions:
2
up down
observations:
ping
3
T: * :
identity
O: * :
uniform
"""
    m = load_dpomdp(write(tmp_path, text))
    assert [a.name for a in m.agents] == ["alice", "bob"]
    assert [a.action.name for a in m.agents] == ["aalice", "abob"]
    assert m.states[0].labels == ("0", "1", "2")
    assert m.agents[0].action.labels == ("0", "1") and m.agents[1].action.labels == ("up", "down")
    assert m.agents[1].observation.labels == ("0", "1", "2")
    np.testing.assert_allclose(tables(m)[2], 1 / 3)


def test_cost_values_are_negated(tmp_path):
    text = PREAMBLE.replace("values: reward", "values: cost") + VALID_TO + "R: * : * : * : * : 3\nR: go go : left : * : * : -1.5\n"
    R = tables(load_dpomdp(write(tmp_path, text)))[3]
    np.testing.assert_array_equal(R, [[-3, -3, -3, 1.5], [-3, -3, -3, -3]])


def test_comments_and_blank_lines_anywhere(tmp_path):
    text = """\
# header comment

agents: 2   # two agents
discount: 0.9
values: reward # trailing
states: left right

start:   # next line holds the vector
0.5 0.5  # sums to one
actions:
# comment between agents
stay go

stay go
observations:
quiet loud
quiet loud
T: * :   # a matrix with a comment inside
1 0      # first row
# between the rows

0 1
O: * :
uniform  # keyword with a comment
R: * : * : * : * : 2   # constant reward
"""
    m = load_dpomdp(write(tmp_path, text))
    _, T, O, R = tables(m)
    np.testing.assert_array_equal(T[:, 0], np.eye(2))
    np.testing.assert_array_equal(R, 2.0)


def test_sdmstudio_quoted_names_and_short_reward_lines(tmp_path):
    text = """\
agents: 2
discount: 1.0
values: "reward"
states: "S 0" "S1"
start:
"uniform"
actions:
"listen" "open door"
"listen" "open door"
observations:
"hear:left" "hear#right"
"hear:left" "hear#right"
T: "*" :
"identity"
O: "*" :
"uniform"
O: "listen" "listen" : "S 0" : "hear:left" "*" : 0.5   # "quoted" comment
O: "listen" "listen" : "S 0" : "hear#right" "*" : 0
R: "listen" "listen" : "*" : -2
R: "open door" "listen" : "S 0" : 10
"""
    m = load_dpomdp(write(tmp_path, text))
    assert m.states[0].labels == ("S 0", "S1")
    assert m.agents[0].action.labels == ("listen", "open door")
    assert m.agents[1].observation.labels == ("hear:left", "hear#right")
    _, T, O, R = tables(m)
    np.testing.assert_array_equal(T[:, 0], np.eye(2))
    np.testing.assert_array_equal(O[0, 0], [0.5, 0.5, 0.0, 0.0])
    # joint action (open door, listen) is 1 * 2 + 0 = 2
    np.testing.assert_array_equal(R, [[-2, 0, 10, 0], [-2, 0, 0, 0]])


# T(s'|s) and O(jo|s') shared by the reward-expectation tests; one joint
# action (both agents have one action), agent 1 sees two observations.
EXPECTATION_HEAD = """\
agents: 2
discount: 0.9
values: reward
states: 2
start: uniform
actions:
1
1
observations:
2
1
T: * :
0.7 0.3
0.4 0.6
O: * :
0.9 0.1
0.2 0.8
"""


def test_reward_depending_on_next_state_and_observation_is_expected(tmp_path):
    text = EXPECTATION_HEAD + """\
R: * : 0 : 1 : 1 : 10
R: * : 1 : * : 0 : 5
R: * : 0 : 0 :
2 4
"""
    R = tables(load_dpomdp(write(tmp_path, text)))[3]
    # s=0: 0.7 (0.9*2 + 0.1*4) + 0.3 (0.8*10) = 1.54 + 2.4
    # s=1: 0.4*0.9*5 + 0.6*0.2*5 = 1.8 + 0.6
    np.testing.assert_allclose(R[:, 0], [3.94, 2.4], rtol=0, atol=1e-12)


def test_reward_matrix_form_and_short_line_override(tmp_path):
    text = EXPECTATION_HEAD + """\
R: * : 1 :
1 2
3 4
R: * : * : 1 : * : 7
R: 0 : 0 : 4
"""
    R = tables(load_dpomdp(write(tmp_path, text)))[3]
    # s=0: the short line sets every (s', jo) to 4.
    # s=1: s'=0 keeps the matrix row (1, 2): 0.4 (0.9*1 + 0.1*2) = 0.44; s'=1 became 7: 0.6*7 = 4.2
    np.testing.assert_allclose(R[:, 0], [4.0, 0.44 + 4.2], rtol=0, atol=1e-12)


def test_tolerance_accepts_near_one_sums_without_renormalising(tmp_path):
    text = PREAMBLE + "T: * :\nidentity\nT: * : left :\n0.4999996 0.5\nO: * :\nuniform\n"
    T = tables(load_dpomdp(write(tmp_path, text)))[1]
    assert T[0, 0].tolist() == [0.4999996, 0.5]


def test_single_agent_files_accept_action_names_alone(tmp_path):
    text = """\
agents: 1
discount: 0.5
values: reward
states: a b
start: a
actions: wait push
observations:
o
T: wait :
identity
T: push : * : b : 1
T: push : * : a : 0
O: * : * : * : 1
R: push : a : * : * : 1
"""
    m = load_dpomdp(write(tmp_path, text))
    _, T, O, R = tables(m)
    np.testing.assert_array_equal(T[:, 1], [[0, 1], [0, 1]])
    np.testing.assert_array_equal(R, [[0, 1], [0, 0]])


# -- errors ----------------------------------------------------------------------------------------

ERRORS = [
    # (replace this preamble+VALID_TO text ..., by this, the bad line, words of the message)
    ("O: * :", "T: * : left : right\nO: * :", "T: * : left : right", "malformed T: line"),
    ("O: * :", "T: stay jump : left : right : 1.0\nO: * :", "T: stay jump : left : right : 1.0",
     "unknown name 'jump'"),
    ("O: * :", "T: * : 2 : 0 : 1.0\nO: * :", "T: * : 2 : 0 : 1.0", "state: index 2 out of range"),
    ("O: * :", "T: 4 : 0 : 0 : 1.0\nO: * :", "T: 4 : 0 : 0 : 1.0", "joint action: index 4 out of range"),
    ("O: * :", "T: stay : 0 : 0 : 1.0\nO: * :", "T: stay : 0 : 0 : 1.0", "one action per agent"),
    ("O: * :", "T: * : left : right : 1.5\nO: * :", "T: * : left : right : 1.5", "outside [0, 1]"),
    ("O: * :", "T: * : left :\n-0.5 1.5\nO: * :", "-0.5 1.5", "outside [0, 1]"),
    ("O: * :", "T: * : left :\n0.5 0.25 0.25\nO: * :", "0.5 0.25 0.25", "expected 2 numbers"),
    ("O: * :", "T: * : left :\n0.5 abc\nO: * :", "0.5 abc", "expected a number"),
    ("O: * :", "T: * : left :\n0.5 nan\nO: * :", "0.5 nan", "expected a number"),
    ("O: * :", "T: * : left : left : inf\nO: * :", "T: * : left : left : inf", "expected a probability"),
    ("O: * :", "T: * :\n1 0\nO: * :", "O: * :", "expected 2 line(s)"),
    ("O: * :", "0.5 0.5\nO: * :", "0.5 0.5", "unexpected line"),
    ("O: * :", "Q: 0 : 1\nO: * :", "Q: 0 : 1", "unknown entry 'Q'"),
    ("O: * :\nuniform", "O: * :\nidentity  # O has none", "identity  # O has none", "'identity' is not allowed"),
    ("values: reward", "values: rewards", "values: rewards", "expected 'values: reward' or 'values: cost'"),
    ("discount: 0.95", "discount: 1.5", "discount: 1.5", "outside (0, 1]"),
    ("discount: 0.95", "discount: 1 2", "discount: 1 2", "expected a discount"),
    ("states: left right", "states: left right left", "states: left right left", "used twice"),
    ("states: left right", "states: left 2right", "states: left 2right", "expected a number of states"),
    ("observations:\nquiet loud\nquiet loud", "observations:\nquiet loud\nquiet loud\nstates: a b", "states: a b",
     "'states' given twice"),
    ("values: reward\n", "", "T: * :", "missing section: expected 'values:'"),
    ("start:\nuniform", "start:\n0.5 0.4", "0.5 0.4", "start distribution sums to 0.9"),
    ("start:\nuniform", "start exclude: left right", "start exclude: left right", "excludes every state"),
    ("actions:\nstay go\nstay go", 'actions:\nstay "go', 'stay "go', "unterminated double quote"),
]


@pytest.mark.parametrize("old, new, bad, words", ERRORS)
def test_errors_name_file_line_and_problem(tmp_path, old, new, bad, words):
    base = PREAMBLE + VALID_TO
    assert old in base
    text = base.replace(old, new, 1)
    path = write(tmp_path, text, "broken.dpomdp")
    with pytest.raises(DpomdpParseError) as info:
        load_dpomdp(path)
    message = str(info.value)
    assert message.startswith(str(path) + f":{line_of(text, bad)}:"), message
    assert words in message, message


def test_sum_errors_name_the_line_that_last_set_the_row(tmp_path):
    text = PREAMBLE + """\
T: * :
identity
T: go go : left : right : 0.25
T: go go : left : right : 0.5
O: * :
uniform
"""
    path = write(tmp_path, text)
    with pytest.raises(DpomdpParseError) as info:
        load_dpomdp(path)
    message = str(info.value)
    assert message.startswith(f"{path}:{line_of(text, 'T: go go : left : right : 0.5')}:")
    assert "sums to 1.5" in message and "'go go'" in message and "'left'" in message


def test_observation_sum_error_and_no_silent_renormalisation(tmp_path):
    text = PREAMBLE + "T: * :\nidentity\nO: * :\nuniform\nO: stay go : right :\n0.2 0.2 0.2 0.39\n"
    path = write(tmp_path, text)
    with pytest.raises(DpomdpParseError) as info:
        load_dpomdp(path)
    assert str(info.value).startswith(f"{path}:{line_of(text, 'O: stay go : right :')}:")
    assert "sums to 0.99" in str(info.value)


def test_rows_never_given_are_reported(tmp_path):
    text = PREAMBLE + "T: stay stay :\nidentity\nO: * :\nuniform\n"
    path = write(tmp_path, text)
    with pytest.raises(DpomdpParseError) as info:
        load_dpomdp(path)
    message = str(info.value)
    assert str(path) in message and f":{len(text.splitlines())}:" in message
    assert "no T: line" in message and "'stay go'" in message


def test_missing_observation_lines_are_reported(tmp_path):
    text = PREAMBLE + "T: * :\nidentity\n"
    path = write(tmp_path, text)
    with pytest.raises(DpomdpParseError, match=r"missing section, expected 'O:'") as info:
        load_dpomdp(path)
    assert str(path) in str(info.value)


def test_model_validation_errors_become_parse_errors(tmp_path):
    # A quoted agent name ending in a prime makes an invalid variable name "a'".
    text = (PREAMBLE + VALID_TO).replace("agents: 2", "agents: \"x'\" y")
    path = write(tmp_path, text)
    with pytest.raises(DpomdpParseError) as info:
        load_dpomdp(path)
    assert str(info.value).startswith(str(path)) and "invalid model" in str(info.value)


def test_discount_override_rescues_an_out_of_range_file_discount(tmp_path):
    text = (PREAMBLE + VALID_TO).replace("discount: 0.95", "discount: 0")
    assert load_dpomdp(write(tmp_path, text), discount=0.9).discount == 0.9


def test_parse_errors_are_value_errors():
    assert issubclass(DpomdpParseError, ValueError)


# -- command line ------------------------------------------------------------------------------

def test_cli_info_on_a_file(problems, capsys):
    assert main(["info", str(problems / "dectiger.dpomdp")]) == 0
    out = capsys.readouterr().out
    assert "model:        dectiger" in out
    assert "agents:       2" in out
    assert "states:       2" in out
    assert "actions:      3 3" in out
    assert "observations: 2 2" in out
    assert "discount:     1\n" in out
    # Nair et al.: worst -101 (one opens the tiger door while the other listens), best +20
    assert "reward range: [-101, 20]" in out


def test_cli_info_with_discount_and_bad_file(problems, tmp_path, capsys):
    assert main(["info", str(problems / "recycling.dpomdp"), "--discount", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "states:       4" in out and "actions:      3 3" in out and "discount:     0.5" in out
    # the file's R lines: largest 5.0 ('R: 2 2 : 0 : ...'), smallest -3.88 ('R: 1 2 : 3 : ...')
    assert "reward range: [-3.88, 5]" in out
    assert main(["info", str(problems / "example.dpomdp")]) == 2
    err = capsys.readouterr().err
    assert "example.dpomdp:" in err and "out of range" in err


@pytest.mark.slow
@pytest.mark.parametrize("name", ["Mars", "fireFighting_2_3_3"])
def test_large_files_parse_in_under_two_seconds(problems, name):
    import time

    best = float("inf")
    for _ in range(2):
        start = time.perf_counter()
        load_dpomdp(problems / f"{name}.dpomdp")
        best = min(best, time.perf_counter() - start)
    assert best < 2.0


# -- what save keeps and what it says it does not -------------------------------------------
def test_save_keeps_the_model_name_and_load_reads_it(tmp_path):
    import warnings as _warnings

    m = dp.models.dectiger()
    renamed = dp.DecPOMDP(m.agents, m.states, m.initial, m.transitions, m.observations, m.rewards,
                          discount=m.discount, name="door-robots")
    with _warnings.catch_warnings():
        _warnings.simplefilter("error")  # a flat model is written as it is: no warning
        dp.save(renamed, tmp_path / "door.dpomdp")
    assert dp.load(tmp_path / "door.dpomdp").name == "door-robots"
    # A file without the comment is named after the file, as before.
    text = (tmp_path / "door.dpomdp").read_text()
    (tmp_path / "plain.dpomdp").write_text("\n".join(line for line in text.splitlines()
                                                     if not line.startswith("# decpomdp name:")))
    assert dp.load(tmp_path / "plain.dpomdp").name == "plain"


def test_save_warns_when_it_flattens_a_factored_model(tmp_path):
    m = dp.models.get("firefighting:3")
    with pytest.warns(dp.FlatteningWarning, match=r"4 state variables \(h1, h2, h3, h4\).* written flat: the "
                                                 r"file's state s has 81 values"):
        dp.save(m, tmp_path / "ff.dpomdp")
    back = dp.load(tmp_path / "ff.dpomdp")
    assert [v.name for v in back.states] == ["s"] and back.n_states == 81 and back.name == m.name
