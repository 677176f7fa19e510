"""Hostile and edited .dpomdp files.

Huge declared sizes are refused with the file, the line, the size and the
limit before anything that scales with them is built (checked in a child
process under an address-space limit, so a regression fails instead of
exhausting the machine); rewards whose rescaling overflows are refused
naming the reward factor; small defects are reported at their line; files
written by :func:`decpomdp.save` use names that MADP's own grammar accepts.
"""

import os
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.dbn import Factor, Variable
from decpomdp.files import DEFAULT_MEMORY_LIMIT, MEMORY_LIMIT_VARIABLE, ResourceError, check_memory, parse_size
from decpomdp.models import BUILTINS, DecPOMDP, ModelError, joint_tables, make_agents
from decpomdp.models.formats import DpomdpParseError, load_dpomdp, save_dpomdp

BASE = """\
agents: 2
discount: 0.9
values: reward
states: a b c
start:
uniform
actions:
2
2
observations:
2
2
T: * :
uniform
O: * : * : * : 0.25
R: * : * : * : * : 1
"""


def write(tmp_path, text, name="m.dpomdp"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def run_limited(code, address_space=2 * 2**30, timeout=60, env=None):
    """Run ``code`` in a child Python under an address-space limit; its (status, stdout, stderr)."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (address_space, address_space))

    full_env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", **(env or {})}
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=limit, env=full_env)
    return done.returncode, done.stdout, done.stderr


# -- item 1: huge sizes -----------------------------------------------------------------------

HUGE = {
    "states": ("states: a b c", "states: 99999999999", 4),
    "agents": ("agents: 2", "agents: 999999999999", 1),
    "actions": ("actions:\n2\n2", "actions:\n2\n99999999999", 9),
    "observations": ("observations:\n2\n2", "observations:\n99999999999\n2", 11),
    "state names": ("states: a b c", "states: 40000", 4),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(HUGE))
def test_huge_declared_sizes_are_refused_before_anything_is_built(tmp_path, case):
    old, new, line = HUGE[case]
    path = write(tmp_path, BASE.replace(old, new))
    status, out, err = run_limited(f"""
        import sys
        from decpomdp.cli import main
        sys.exit(main(["info", {str(path)!r}]))
    """)
    assert status == 2, err
    assert "Traceback" not in err and "MemoryError" not in err
    message = err.strip().splitlines()[-1]
    assert f"{path}:{line}:" in message
    size = new.split()[-1]
    assert size in message
    if case == "agents":  # 999999999999 agents would need as many lines under actions: and observations:
        assert "the file has only 16 lines" in message
    else:
        assert "memory limit of 8 GiB" in message and MEMORY_LIMIT_VARIABLE in message


def test_huge_sizes_are_resource_errors_naming_the_table(tmp_path):
    path = write(tmp_path, BASE.replace("states: a b c", "states: 40000"))
    with pytest.raises(ResourceError) as info:
        load_dpomdp(path)
    message = str(info.value)
    # at the states line (actions not declared yet) T needs at least 40000 x 40000 floats:
    # 1.28e10 bytes = 11.9 GiB
    assert message.startswith(f"{path}:4: states: 40000")
    assert "11.9 GiB" in message


def test_the_limit_comes_from_the_option_then_the_environment_then_the_default(tmp_path, monkeypatch):
    path = write(tmp_path, BASE)
    monkeypatch.delenv(MEMORY_LIMIT_VARIABLE, raising=False)
    assert load_dpomdp(path).n_states == 3
    monkeypatch.setenv(MEMORY_LIMIT_VARIABLE, "100")
    with pytest.raises(ResourceError, match=rf"{MEMORY_LIMIT_VARIABLE}=100\b"):
        load_dpomdp(path)
    assert load_dpomdp(path, memory_limit="1M").n_states == 3
    assert dp.load(path, memory_limit="none").n_states == 3
    with pytest.raises(ResourceError, match="the memory_limit option"):
        dp.models.get(str(path), memory_limit=100)
    monkeypatch.setenv(MEMORY_LIMIT_VARIABLE, "lots")
    with pytest.raises(ValueError, match=f"environment variable {MEMORY_LIMIT_VARIABLE}: memory limit 'lots'"):
        load_dpomdp(path)


def test_check_memory_names_estimate_limit_variable_and_advice():
    assert DEFAULT_MEMORY_LIMIT == 8 * 2**30
    assert parse_size("8G") == 8 * 2**30 and parse_size("3.5m") == int(3.5 * 2**20) and parse_size("2TB") == 2**41
    for bad in ("", "8X", "-1", "0", True, "nan"):
        with pytest.raises(ValueError):
            parse_size(bad)
    check_memory(2**20, "x", "y", limit="1M")  # at the limit: allowed
    with pytest.raises(ResourceError) as info:
        check_memory(3 * 2**20, "the joint chain (12 x 34)", "use fewer nodes", limit="2M")
    assert str(info.value) == ("the joint chain (12 x 34) would need about 3 MiB, more than the memory limit of "
                               "2 MiB (the memory_limit option; the environment variable DECPOMDP_MEMORY_LIMIT, "
                               "e.g. DECPOMDP_MEMORY_LIMIT=16G, sets it); use fewer nodes")
    assert issubclass(dp.ResourceError, ValueError) and dp.ResourceError is ResourceError


@pytest.mark.slow
def test_reward_tables_that_grow_with_the_observations_are_checked(tmp_path):
    # A reward depending on the joint observation needs |JA| |S|^2 |JO| floats: here
    # 4 x 300^2 x 40000 x 8 bytes = 107 GiB, while T and O (4 x 300 x 300, 4 x 300 x 40000) fit.
    text = (BASE.replace("states: a b c", "states: 300").replace("observations:\n2\n2", "observations:\n200\n200")
            .replace("O: * : * : * : 0.25", "O: * :\nuniform")
            .replace("R: * : * : * : * : 1", "R: * : * : * : * : 1\nR: 0 0 : 0 : 1 : 3 4 : 7"))
    path = write(tmp_path, text)
    status, out, err = run_limited(f"""
        from decpomdp.models.formats import load_dpomdp
        try:
            load_dpomdp({str(path)!r})
        except ValueError as exc:
            print(type(exc).__name__, exc)
    """, address_space=4 * 2**30)
    assert status == 0, err
    # the table (107 GiB) and the expectation taken over it at the end, as large again
    assert out.startswith(f"ResourceError {path}:18: ") and "rewards depending on the joint observation" in out
    assert "(a table of 4 joint actions x 300 x 300 states x 40000 joint observations) would need about 215 GiB" in out


# -- item 10: rewards whose rescaling overflows --------------------------------------------------

def test_rewards_of_plus_minus_1e308_are_refused_naming_the_factor(tmp_path):
    text = BASE.replace("R: * : * : * : * : 1",
                        "R: * : * : * : * : 1\nR: 0 0 : a : * : * : -1e308\nR: 1 1 : a : * : * : 1e308")
    path = write(tmp_path, text)
    with pytest.raises(DpomdpParseError) as info:
        load_dpomdp(path)
    message = str(info.value)
    assert str(path) in message and "reward factor R" in message and "overflow" in message


def one_agent_model(rewards, discount=0.9):
    s = Variable("s", 2)
    agents = make_agents([2], [1])
    dom = {"s": s, "a1": agents[0].action, "o1": agents[0].observation}
    return DecPOMDP(agents, [s], [Factor([0.5, 0.5], ["s"], children=["s"], domains=dom)],
                    [Factor(np.full((2, 2, 2), 0.5), ["s", "a1", "s'"], children=["s'"], domains=dom)],
                    [Factor(np.ones((2, 1)), ["s'", "o1'"], children=["o1'"], domains=dom)],
                    [Factor(r, ["s", "a1"], name=f"r{k}", domains=dom) for k, r in enumerate(rewards)],
                    discount=discount)


def test_reward_ranges_are_checked_at_model_construction():
    big = np.array([[0.0, 1e308], [0.0, 0.0]])
    # the span 2e308 of one factor overflows
    with pytest.raises(ModelError, match=r"reward factor r0: .*range \[-1e\+308, 1e\+308\].*overflow"):
        one_agent_model([np.array([[-1e308, 1e308], [0.0, 0.0]])])
    # finite span, but V can reach 1e308 / (1 - 0.9) = 1e309
    with pytest.raises(ModelError, match=r"reward factor r0: .*1e\+309"):
        one_agent_model([big])
    # each factor fine, the sum of the ranges overflows
    with pytest.raises(ModelError, match=r"reward factors r0, r1: .*overflow"):
        one_agent_model([-big, big], discount=1.0)
    # a discount that makes the bound overflow is refused by with_discount as well
    m = one_agent_model([big / 100])
    assert m.reward_range() == (0.0, 1e306)
    with pytest.raises(ModelError, match="reward factor r0"):
        m.with_discount(0.999)


# -- item 15: messages --------------------------------------------------------------------------

def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    plain = load_dpomdp(write(tmp_path, BASE, "plain.dpomdp"))
    path = tmp_path / "bom.dpomdp"
    path.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    m = load_dpomdp(path)
    assert m.n_agents == 2 and m.states[0].labels == ("a", "b", "c")
    for x, y in zip(joint_tables(m), joint_tables(plain)):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("typo,line,suggestion", [
    ("T: * :\nunifrom", 14, "'uniform'"),
    ("T: * :\nidentiy", 14, "'identity'"),
    ("T: * : a :\nunifrom\nT: * : b :\nuniform\nT: * : c :\nuniform", 14, "'uniform'"),
    ("T: * :\n0.5 0.5 0\nx 0.5 0.5\n0 0 1", 15, None),
])
def test_an_unknown_word_in_a_matrix_is_reported_at_its_line(tmp_path, typo, line, suggestion):
    path = write(tmp_path, BASE.replace("T: * :\nuniform", typo))
    with pytest.raises(DpomdpParseError) as info:
        load_dpomdp(path)
    word = typo.split("\n")[line - 13].split()[0]
    assert info.value.line == line
    assert f"{word!r}" in info.value.reason
    if suggestion:
        assert f"did you mean {suggestion}" in info.value.reason


def test_entries_within_the_sum_tolerance_of_0_and_1_are_accepted_and_kept(tmp_path):
    text = BASE.replace("T: * :\nuniform", "T: * :\nuniform\nT: 0 0 : a : a : 1.0000000001\nT: 0 0 : a : b : 0\n"
                        "T: 0 0 : a : c : 0\nT: 1 1 : a :\n1.0000000002 -0.0000000002 0")
    m = load_dpomdp(write(tmp_path, text))
    T = joint_tables(m)[1]
    assert T[0, 0, 0] == 1.0000000001  # kept, not renormalised
    assert T[0, 3, 0] == 1.0000000002 and T[0, 3, 1] == 0.0  # below 0 by less than the tolerance: read as 0
    for value in ("1.0000011", "-0.0000011"):
        path = write(tmp_path, BASE.replace("T: * :\nuniform", f"T: * :\nuniform\nT: 0 0 : a : a : {value}"))
        with pytest.raises(DpomdpParseError, match=rf"probability {re.escape(value.lstrip('0'))}|probability "
                                                   rf"{re.escape(str(float(value)))} is outside \[0, 1\] by more than "
                                                   rf"the tolerance 1e-06") as info:
            load_dpomdp(path)
        assert info.value.line == 15


def test_matrix_entries_out_of_range_are_quoted_as_plain_numbers(tmp_path):
    path = write(tmp_path, BASE.replace("T: * :\nuniform", "T: * : a :\n1.5 -0.5 0\nT: * :\nuniform"))
    with pytest.raises(DpomdpParseError) as info:
        load_dpomdp(path)
    assert "np.float64" not in str(info.value) and "probability 1.5 is outside [0, 1]" in str(info.value)


# -- item 20: files written by save parse under MADP's strict grammar ----------------------------

IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*")


def strict_name_problems(text):
    """Where ``text`` breaks MADP's grammar for names: every declared name is a
    letter followed by letters, digits, '_' or '-' (or the declaration is one
    count), and no name is quoted."""
    lines = [ln.split("#", 1)[0].strip() for ln in text.split("\n")]
    lines = [ln for ln in lines if ln]
    problems = []
    n_agents = None

    def check(where, tokens):
        if len(tokens) == 1 and tokens[0].isdigit():
            return int(tokens[0])
        for t in tokens:
            if not IDENTIFIER.fullmatch(t):
                problems.append(f"{where}: {t!r}")
        return len(tokens)

    for k, ln in enumerate(lines):
        if '"' in ln:
            problems.append(f"quoted: {ln[:40]!r}")
        key, _, rest = ln.partition(":")
        if key in ("agents", "states"):
            count = check(key, rest.split())
            n_agents = count if key == "agents" else n_agents
        elif key in ("actions", "observations"):
            for row in lines[k + 1: k + 1 + n_agents]:
                check(key, row.split())
    return problems


def test_the_strict_name_checker_finds_what_madp_refuses():
    bad = 'agents: 2\nstates: "0_0" s1\nactions:\nscan 1-2\n2a b\nobservations:\n1\n1\n'
    assert strict_name_problems(bad) == ["quoted: 'states: \"0_0\" s1'", "states: '\"0_0\"'", "actions: '1-2'",
                                         "actions: '2a'"]
    assert strict_name_problems(BASE) == []


SAVE_LIMIT = "256M"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(BUILTINS))
def test_saved_builtins_use_strict_names_and_read_back_exactly(tmp_path, name):
    m = BUILTINS[name]()
    path = tmp_path / f"{name}.dpomdp"
    try:
        save_dpomdp(m, path, memory_limit=SAVE_LIMIT)
    except ResourceError as exc:
        # the largest sensor networks cannot be flattened: refused up front, naming the model and sizes
        assert name in ("sensors-11-helix", "sensors-15-3D", "sensors-20D", "sensors-random")
        assert str(exc).startswith(f"writing {m.name} as a .dpomdp file: the joint tables")
        return
    text = path.read_text()
    assert strict_name_problems(text) == []
    back = load_dpomdp(path)
    assert [a.name for a in back.agents] == [a.name for a in m.agents]
    assert [a.action.labels for a in back.agents] == [a.action.labels for a in m.agents]
    assert [a.observation.labels for a in back.agents] == [a.observation.labels for a in m.agents]
    if len(m.states) == 1:
        assert back.states[0].labels == m.states[0].labels
    for x, y in zip(joint_tables(back), joint_tables(m)):
        assert np.array_equal(x, y)


def test_names_are_made_strict_unique_and_kept_in_a_comment(tmp_path):
    s = Variable("s", ["0_0", "0-0", "uniform", "with space", "*", "é"])
    agents = make_agents([["scan 1-2", "scan_1-2"]], [["1", "x"]], names=["agent one"])
    a, o = agents[0].action.name, agents[0].observation.name
    dom = {"s": s, a: agents[0].action, o: agents[0].observation}
    m = DecPOMDP(agents, [s], [Factor(np.full(6, 1 / 6), ["s"], children=["s"], domains=dom)],
                 [Factor(np.full((6, 2, 6), 1 / 6), ["s", a, "s'"], children=["s'"], domains=dom)],
                 [Factor(np.full((6, 2), 0.5), ["s'", o + "'"], children=[o + "'"], domains=dom)],
                 [Factor(np.arange(12.0).reshape(6, 2), ["s", a], domains=dom)])
    path = tmp_path / "awkward.dpomdp"
    save_dpomdp(m, path)
    text = path.read_text()
    assert strict_name_problems(text) == []
    lines = text.splitlines()
    assert "agents: agent_one" in lines and "states: s0_0 s0-0 suniform with_space s_ s__5" in lines
    assert "scan_1-2 scan_1-2_1" in lines and "o1 x" in lines
    back = load_dpomdp(path)
    assert back.states[0].labels == s.labels
    assert back.agents[0].name == "agent one" and back.agents[0].action.labels == ("scan 1-2", "scan_1-2")
    assert back.agents[0].observation.labels == ("1", "x")
    # an edited declaration wins over the comment
    edited = text.replace("states: s0_0 s0-0 suniform with_space s_ s__5", "states: x0 x1 x2 x3 x4 x5")
    back = load_dpomdp(write(tmp_path, edited, "edited.dpomdp"))
    assert back.states[0].labels == tuple(f"x{k}" for k in range(6))
