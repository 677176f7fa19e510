"""The ``.ndpomdp`` reader against FORMAT.md and an independent flat reading.

The expected numbers (sizes, links, start states, reward-line counts, the
worked example's values) are FORMAT.md's, not outputs of our code.  The flat
reading below is written from FORMAT.md with numpy only and shares nothing
with ``decpomdp.models.formats`` (the ``.ndpomdp`` parser and builder).
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.inference import reference_value
from decpomdp.models.flat import joint_tables
from decpomdp.models.formats import NdpomdpParseError, NdpomdpWarning, load_ndpomdp, read_ndpomdp
from decpomdp.models.formats.ndpomdp_builder import DEFAULT_DISCOUNT, split_chains

# FORMAT.md section 8: n, |X|x|Y|, |A_i|, reward lines (unary, pair, dead), links, b0 state.
INSTANCES = {
    "example4_3-1": (4, (2, 3), [2, 2, 2, 2], (2, 14, 0), "0-1 1-2 2-3", 4),
    "example4_star_3-1": (4, (3, 2), [2, 2, 3, 2], (3, 14, 0), "0-2 1-2 2-3", 5),
    "example5P_3-1": (5, (4, 3), [2, 3, 2, 2, 2], (1, 34, 0), "0-1 1-2 1-4 2-3 3-4", 4),
    "example5_star_3-1": (5, (3, 3), [2, 2, 4, 2, 2], (4, 24, 0), "0-2 1-2 2-3 2-4", 8),
    "example7H_3-1": (7, (3, 4), [2, 2, 3, 2, 3, 2, 2], (4, 30, 4), "0-2 1-4 2-3 2-5 3-4 4-6", 11),
    "example11_3-1": (
        11, (7, 7), [2, 2, 2, 2, 4, 4, 4, 2, 2, 2, 2], (4, 168, 0),
        "0-4 1-4 1-5 2-5 2-6 3-6 4-7 4-8 5-8 5-9 6-9 6-10", 48,
    ),
    "example15-mod_3-1": (
        15, (4, 4), [2, 2, 2, 3, 2, 2, 4, 4, 4, 2, 2, 3, 2, 2, 2], (10, 48, 0),
        "0-3 1-3 2-6 3-7 4-8 5-6 6-7 6-10 7-8 7-11 8-9 8-12 11-13 11-14", 15,
    ),
    "example15-3D_3-1": (
        15, (6, 10), [2, 2, 2, 3, 2, 2, 4, 4, 4, 2, 2, 3, 2, 2, 2], (10, 196, 0),
        "0-3 1-3 2-6 3-7 4-8 5-6 6-7 6-10 7-8 7-11 8-9 8-12 11-13 11-14", 59,
    ),
}
SMALL = ["example4_3-1", "example4_star_3-1", "example5P_3-1", "example5_star_3-1"]
COMPACT = ["5P", "11H", "15-3d", "20D"]


def path_of(problems, stem):
    return problems / "ndpomdp" / f"{stem}.ndpomdp"


def load_quiet(path, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NdpomdpWarning)
        return load_ndpomdp(path, **kw)


def messages(path, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load_ndpomdp(path, **kw)
    return [str(w.message) for w in caught if issubclass(w.category, NdpomdpWarning)]


# ---------------------------------------------------------------------------
# an independent flat reading, written from FORMAT.md


def flat_reading(path):
    """``b0 (S,)``, ``T (S, JA, S)``, ``O (JA, S, JO)``, ``R (S, JA)`` by FORMAT.md
    sections 3-6 (edges rule, unmatched value 0, rows divided by their sums)."""
    lines = path.read_text().splitlines()

    def header(key):
        return next(ln.split("=", 1)[1].strip() for ln in lines if ln.startswith(key + "="))

    n, S, O = int(header("NumOfAgents")), int(header("NumOfStates")), int(header("NumOfObservations"))
    A = [int(x) for x in header("NumOfActions").split(":")[:n]]
    net = lines.index("Network")
    network = np.array([[int(x) for x in lines[net + 1 + r].split()[:n]] for r in range(n)])
    start = lines.index("StartingBelief")
    b0 = np.array([float(lines[start + 1 + s]) for s in range(S)])

    def section(name):
        k = lines.index(name) + 1
        out = []
        while "/*" not in lines[k]:
            out.append(lines[k].split())
            k += 1
        return out

    T = np.zeros((S, S))
    for s, s2, p in section("Transitions"):
        T[int(s), int(s2)] = float(p)
    T /= T.sum(axis=1, keepdims=True)
    Z = [np.zeros((S, A[i], O)) for i in range(n)]
    for i, s2, a, o, p in section("Observations"):
        if int(a) < A[int(i)]:
            Z[int(i)][int(s2), int(a), int(o)] = float(p)
    R = np.zeros([S] + A)
    pairs, unary_any, unary_state = {}, {}, {}
    for key, value in section("Reward"):
        owner, sigma, pattern = key.split(":")
        if len(pattern) != n or any(c not in "0123456789x" for c in pattern):
            continue
        fixed = {k: int(c) for k, c in enumerate(pattern) if c != "x"}
        if len(fixed) == 1:
            (a,) = fixed.values()
            (unary_any if sigma == "x" else unary_state)[(int(owner), a, sigma)] = float(value)
        elif len(fixed) == 2:
            i, j = sorted(fixed)
            if network[i][j] == 1:
                pairs[(i, j, int(sigma), fixed[i], fixed[j])] = float(value)
    for (i, j, s, ai, aj), v in pairs.items():
        idx = [s] + [slice(None)] * n
        idx[1 + i], idx[1 + j] = ai, aj
        R[tuple(idx)] += v
    for i in range(n):
        for a in range(A[i]):
            for s in range(S):
                v = unary_any.get((i, a, "x"), unary_state.get((i, a, str(s)), 0.0))
                idx = [s] + [slice(None)] * n
                idx[1 + i] = a
                R[tuple(idx)] += v
    JA = int(np.prod(A))
    Tj = np.repeat(T[:, None, :], JA, axis=1)
    Oj = np.zeros((JA, S, O ** n))
    for ja, acts in enumerate(itertools.product(*[range(x) for x in A])):
        for jo, obs in enumerate(itertools.product(range(O), repeat=n)):
            p = np.ones(S)
            for i in range(n):
                p = p * Z[i][:, acts[i], obs[i]]
            Oj[ja, :, jo] = p
    return b0, Tj, Oj, R.reshape(S, JA)


# ---------------------------------------------------------------------------
# sizes and structure (FORMAT.md section 8)


@pytest.mark.parametrize("stem", sorted(INSTANCES))
def test_every_expanded_file_loads_with_the_documented_sizes(problems, stem):
    n, factors, actions, (unary, pair, dead), links, start = INSTANCES[stem]
    m = load_quiet(path_of(problems, stem))
    assert m.n_agents == n
    assert [a.action.size for a in m.agents] == actions
    assert all(a.observation.size == 2 for a in m.agents)
    assert tuple(v.size for v in m.states) == factors
    assert m.n_states == int(np.prod(factors))
    assert m.discount == DEFAULT_DISCOUNT == 0.9
    assert m.name == stem
    # one reward factor per link (all unary values are 0, so no per-agent factors)
    expected_links = [tuple(int(x) for x in p.split("-")) for p in links.split()]
    assert sorted(f.name for f in m.rewards) == sorted(f"r{i}-{j}" for i, j in expected_links)
    for f in m.rewards:
        i, j = f.name[1:].split("-")
        assert {f"a{i}", f"a{j}"} <= set(f.inds) and set(f.inds) <= {f"a{i}", f"a{j}", "t0", "t1"}
    # per-agent observation factors over own action and next-slice targets only
    for ag, f in zip(m.agents, m.observations):
        assert f.children == (ag.observation.next,)
        assert set(f.inds) <= {"t0'", "t1'", ag.action.name, ag.observation.next}
        assert ag.action.name in f.inds
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NdpomdpWarning)
        data = read_ndpomdp(path_of(problems, stem))
    assert data.horizon == 3
    assert data.links == expected_links
    assert int(np.argmax(data.b0)) == start and data.b0[start] == 1.0
    counts = [0, 0, 0]
    for e in data.entries:
        counts[2 if e.dead else (0 if len(e.fixed) == 1 else 1)] += 1
    assert tuple(counts) == (unary, pair, dead)


def test_target_chains_of_the_worked_example(problems):
    """FORMAT.md section 7: s = 3x + y, P_A and P_B as printed there."""
    m = load_quiet(path_of(problems, "example4_3-1"))
    by_child = {f.children[0]: f for f in m.transitions}
    np.testing.assert_allclose(by_child["t0'"].transpose(["t0", "t0'"]), [[0.5, 0.5], [0.2, 0.8]], atol=1e-15)
    np.testing.assert_allclose(
        by_child["t1'"].transpose(["t1", "t1'"]),
        [[0.4, 0.35, 0.25], [0.2, 0.5, 0.3], [0.3, 0.25, 0.45]],
        atol=1e-15,
    )
    # b0 is the point mass on state 4 = (x, y) = (1, 1), split per chain
    assert [f.inds for f in m.initial] == [("t0",), ("t1",)]
    assert m.initial[0].data.tolist() == [0.0, 1.0] and m.initial[1].data.tolist() == [0.0, 1.0, 0.0]


def test_worked_example_values(problems):
    """FORMAT.md section 7's rewards, joint observation and reference values."""
    path = path_of(problems, "example4_3-1")
    m = load_quiet(path)
    b0, T, O, R = joint_tables(m)

    def ja(*acts):
        return int(np.ravel_multi_index(acts, (2, 2, 2, 2)))

    assert R[5, ja(1, 1, 0, 1)] == 80 and R[4, ja(1, 1, 0, 1)] == 45 and R[4, ja(0, 0, 1, 0)] == 35
    assert R.max() == 80
    assert T[3, 0, 4] == pytest.approx(0.28, abs=1e-15)
    jo = int(np.ravel_multi_index((0, 1, 1, 0), (2, 2, 2, 2)))
    assert O[ja(1, 0, 1, 0), 4, jo] == pytest.approx(0.128, abs=1e-15)
    # "the best one-node policy is the constant joint action (1,1,0,1), value 443.695193"
    const = dp.JointPolicy([dp.FSC.deterministic([a], [[0, 0]], 2) for a in (1, 1, 0, 1)])
    value = dp.evaluate(m, const)
    assert value == pytest.approx(443.695193, abs=5e-7)
    assert value == pytest.approx(reference_value(m, const), abs=1e-9)
    # "over the file's horizon 3 with gamma = 1 that constant action is worth 136.525"
    b, total = b0, 0.0
    for _ in range(3):
        total += b @ R[:, ja(1, 1, 0, 1)]
        b = b @ T[:, ja(1, 1, 0, 1), :]
    assert total == pytest.approx(136.525, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("stem", SMALL + ["example7H_3-1"])
def test_factored_joint_tables_equal_the_flat_reading(problems, stem):
    path = path_of(problems, stem)
    b0, T, O, R = flat_reading(path)
    mb0, mT, mO, mR = joint_tables(load_quiet(path))
    np.testing.assert_allclose(mb0, b0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mO, O, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mR, R, rtol=0, atol=1e-12)
    # The target chains are exact products except where the file rounds:
    # example5_star prints 6 decimals (4.5e-7), 7H single precision (6e-9).
    t_tol = {"example5_star_3-1": 5e-7, "example7H_3-1": 1e-8}.get(stem, 1e-12)
    np.testing.assert_allclose(mT, T, rtol=0, atol=t_tol)
    if t_tol > 1e-12:
        _, flatT, _, _ = joint_tables(load_quiet(path, split_states=False))
        np.testing.assert_allclose(flatT, T, rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("stem", ["example4_star_3-1", "example5P_3-1"])
def test_exact_evaluation_equals_the_reference(problems, stem):
    m = load_quiet(path_of(problems, stem))
    for seed, nodes in ((0, 1), (1, 2)):
        pol = dp.random_policy(m, nodes=nodes, seed=seed)
        assert dp.evaluate(m, pol) == pytest.approx(reference_value(m, pol), abs=1e-9)


def test_discount_given_by_the_caller(problems):
    m = load_quiet(path_of(problems, "example4_3-1"), discount=0.95)
    assert m.discount == 0.95
    assert dp.load(path_of(problems, "example4_3-1"), discount=0.8).discount == 0.8


def test_large_files_build_no_joint_tables(problems):
    """11 and 15 agents: every factor stays small (the joint observation table
    would have ~1e9 entries)."""
    for stem in ("example11_3-1", "example15-mod_3-1", "example15-3D_3-1"):
        m = load_quiet(path_of(problems, stem))
        biggest = max(f.data.size for f in m.initial + m.transitions + m.observations + m.rewards)
        assert biggest <= 10 * 10 * 4 * 4


def test_one_state_variable_when_asked_or_when_it_does_not_split(problems, tmp_path):
    m = load_quiet(path_of(problems, "example4_3-1"), split_states=False)
    assert [v.name for v in m.states] == ["s"] and m.n_states == 6
    # A transition table that is not a product: mix two states' rows.
    text = path_of(problems, "example4_3-1").read_text()
    text = text.replace("\n0 0 0.200000", "\n0 0 0.300000").replace("\n0 1 0.175000", "\n0 1 0.075000")
    bad = tmp_path / "mixed.ndpomdp"
    bad.write_text(text)
    m = load_quiet(bad)
    assert [v.name for v in m.states] == ["s"]
    b0, T, O, R = flat_reading(bad)
    np.testing.assert_allclose(joint_tables(m)[1], T, atol=1e-12)


def test_split_chains_finds_three_chains():
    rng = np.random.default_rng(3)
    chains = [rng.dirichlet(np.ones(k), size=k) for k in (2, 3, 2)]
    T = np.kron(np.kron(chains[0], chains[1]), chains[2])
    found, dev = split_chains(T)
    assert [c.shape[0] for c in found] == [2, 3, 2] and dev < 1e-14
    for a, b in zip(found, chains):
        np.testing.assert_allclose(a, b, atol=1e-14)
    # a 6-state chain that does not split stays whole
    W = rng.dirichlet(np.ones(6), size=6)
    assert [c.shape for c in split_chains(W)[0]] == [(6, 6)]


# ---------------------------------------------------------------------------
# the documented data defects (FORMAT.md section 8)


def test_no_warnings_for_the_clean_files(problems):
    for stem in ("example4_3-1", "example11_3-1"):
        assert messages(path_of(problems, stem)) == []


def test_defects_of_example4_star(problems):
    found = messages(path_of(problems, "example4_star_3-1"))
    assert any("Network rows" in m and "5 values for 4 agents" in m for m in found)
    # 6 of the 14 pair lines (3 keys, each written twice) pay blind scans
    blind = [m for m in found if "cannot see the target" in m]
    assert len(blind) == 2
    assert any("link 1-2" in m and "agent 2's action 2" in m and "states 4" in m for m in blind)
    assert any("link 2-3" in m and "agent 3's action 1" in m and "states 1, 3" in m for m in blind)


def test_defects_of_example5P(problems):
    found = messages(path_of(problems, "example5P_3-1"))
    assert len(found) == 1
    assert "8 lines" in found[0] and "actions [2, 3] of agent 0" in found[0] and "ignored" in found[0]


def test_defects_of_example5_star(problems):
    found = messages(path_of(problems, "example5_star_3-1"))
    assert any("Transitions" in m and "1.000001" in m for m in found)
    assert any("only to within" in m for m in found)
    m = load_quiet(path_of(problems, "example5_star_3-1"))
    for f in m.transitions:  # rows renormalised, so the factors validate
        np.testing.assert_allclose(f.data.sum(axis=1), 1.0, atol=1e-12)


def test_defects_of_example7H(problems):
    found = messages(path_of(problems, "example7H_3-1"))
    assert any("4 lines (lines 596-599)" in m and "xxxx-1x1" in m for m in found)
    assert any("link 4-6 is described by one endpoint only" in m for m in found)
    assert any("link 4-6 pays joint scans" in m and "agent 4's action 1 (detects in states none)" in m for m in found)
    # agent 6's copies are dead, so r_46 = 35 in states 8-11 when a4 = a6 = 1, paid once
    m = load_quiet(path_of(problems, "example7H_3-1"))
    r46 = next(f for f in m.rewards if f.name == "r4-6")
    assert r46.inds == ("t0", "a4", "a6")
    table = r46.transpose(["t0", "a4", "a6"])
    assert table[2, 1, 1] == 35 and np.count_nonzero(table) == 1  # states 8-11 = t0 value 2


def test_defects_of_example15_mod(problems):
    found = messages(path_of(problems, "example15-mod_3-1"))
    assert len(found) == 1
    assert "agents [0, 1, 3, 7, 11, 13, 14] can never detect a target" in found[0]
    m = load_quiet(path_of(problems, "example15-mod_3-1"))
    for i in (0, 1, 3, 7, 11, 13, 14):
        assert m.observations[i].inds == (f"a{i}", f"o{i}'")  # pure noise


def test_defects_of_example15_3D(problems):
    found = messages(path_of(problems, "example15-3D_3-1"))
    one_sided = [m for m in found if "one endpoint only" in m]
    assert sorted(m.split("link ")[1].split(" ")[0] for m in one_sided) == ["3-7", "6-7", "7-11", "7-8"]
    assert any("(1, 3) only in agent 6's table" in m and "(1, 1) only in agent 7's table" in m for m in one_sided)
    assert any("(0, 3) only in agent 7's table" in m and "(1, 3) only in agent 8's table" in m for m in one_sided)
    blind = [m for m in found if "cannot see the target" in m]
    assert len(blind) == 4 and all("agent 7's action" in m for m in blind)


# ---------------------------------------------------------------------------
# malformed input and the other format


@pytest.mark.parametrize("stem", COMPACT)
def test_compact_files_are_refused_clearly(problems, stem):
    with pytest.raises(NdpomdpParseError, match="compact generator format"):
        load_ndpomdp(path_of(problems, stem))


def edited(problems, tmp_path, old, new, count=1):
    text = path_of(problems, "example4_3-1").read_text()
    assert old in text
    path = tmp_path / "edited.ndpomdp"
    path.write_text(text.replace(old, new, count))
    return path


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("0 0 0.200000", "0 0 abc", r"line 39: Transitions: probability 'abc' is not a number"),
        ("0 0 0.200000", "0 9 0.200000", r"line 39: Transitions: next state 9 out of range 0..5"),
        ("0 0 1 0 0.900000", "7 0 1 0 0.900000", r"line 77: Observations: agent 7 out of range 0..3"),
        ("0:3:11xx 45", "0:3:11xx", r"line 23: Reward: expected 'i:state:pattern value'"),
        ("0:3:11xx 45", "9:3:11xx 45", r"line 23: Reward: agent 9 out of range"),
        ("0:3:11xx 45", "0:3:11xx 46", r"line 24: Reward: link 0-1, state 3, actions \(1, 1\)"),
        ("NumOfAgents=4", "NumOfAgents=four", r"line 2: NumOfAgents 'four' is not an integer"),
        ("Transitions", "Transit", r"section Transitions is missing"),
        ("\n1 0 0.100000", "\n1 0 0.500000", r"line 45: Transitions: the distribution at s=1 sums to 1.4, not 1"),
        ("0 1 1 1 0.100000", "0 1 1 1 0.000000", r"line 79: Observations of agent 0: the distribution at s'=1, a=1 sums to 0.9"),
        ("1 0 1 0", "1 0 1", r"line 10: Network row 1 has 3 values for 4 agents"),
        ("/* Transition Function */\n", "", r"line 37: section Reward \(line 20\) is not closed by a '/\*' line"),
        ("NumOfStates=6", "", r"line 13: section StartingBelief comes before NumOfStates"),
        ("NumOfObservations=2", "", r"header NumOfObservations=... is missing"),
    ],
)
def test_malformed_files_name_file_line_and_problem(problems, tmp_path, old, new, message):
    path = edited(problems, tmp_path, old, new)
    with pytest.raises(NdpomdpParseError, match=message) as info:
        load_quiet(path)
    assert "edited.ndpomdp" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_lf_line_endings_and_unterminated_last_section(problems, tmp_path):
    text = path_of(problems, "example4_3-1").read_text().replace("\r\n", "\n")
    lf = tmp_path / "lf.ndpomdp"
    lf.write_text(text)
    a, b = joint_tables(load_quiet(lf)), joint_tables(load_quiet(path_of(problems, "example4_3-1")))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    cut = tmp_path / "cut.ndpomdp"
    cut.write_text(text.replace("/* END OF FILE */", ""))
    found = messages(cut)
    assert any("section Observations" in m and "end of the file" in m for m in found)


def test_unlinked_and_dead_reward_lines_warn(problems, tmp_path):
    path = edited(problems, tmp_path, "0:3:11xx 45", "0:3:11xx 45\n0:1:1x1x 7\n0:1:07xx 3\n0:01:1xxx 3")
    found = messages(path)
    assert any("pay agents 0 and 2, which the Network does not link" in m for m in found)
    assert any("can never be looked up" in m and "names actions agents [1] do not have" in m for m in found)
    assert any("leading zero" in m for m in found)
