"""Mutated benchmark files either load or raise DpomdpParseError.

Lines and tokens of real files are deleted, duplicated, swapped or corrupted;
the reader must never raise any other exception and never take long.
Mutations that do not change the meaning (blank lines, comments, white
space, line endings, swapping independent lines) must give the very model
the unmutated file gives.
"""

import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from decpomdp.files import ResourceError
from decpomdp.models import DecPOMDP, joint_tables
from decpomdp.models.formats import DpomdpParseError, load_dpomdp
from fuzzing import DPOMDP_POOL, LINE_OPS, text_mutants

SMALL_FILES = ["dectiger", "broadcastChannel", "recycling"]

# Bounded so that the three files together stay well under 30 s.
MUTATION_SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                             suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def read_lines(problems, name):
    return (problems / f"{name}.dpomdp").read_text().split("\n")


def check_mutant(tmp_path, text):
    path = tmp_path / "mutant.dpomdp"
    path.write_text(text, encoding="utf-8")
    start = time.perf_counter()
    try:
        model = load_dpomdp(path)
    except (DpomdpParseError, ResourceError) as exc:
        assert str(path) in str(exc)
    else:
        assert isinstance(model, DecPOMDP)
    assert time.perf_counter() - start < 5.0


@pytest.mark.slow
@pytest.mark.parametrize("name", SMALL_FILES)
def test_mutated_files_load_or_raise_parse_errors(problems, tmp_path, name):
    lines = read_lines(problems, name)

    @MUTATION_SETTINGS
    @given(text_mutants(lines, DPOMDP_POOL, LINE_OPS))
    def run(text):
        check_mutant(tmp_path, text)

    run()


def test_unmutated_small_files_load(problems):
    for name in SMALL_FILES:
        assert isinstance(load_dpomdp(problems / f"{name}.dpomdp"), DecPOMDP)


# -- mutations that keep the meaning -------------------------------------------------------------

COMMENTS = ["#", "# a comment", "#T: 0 : 0 : 0 : 1", "   # indented comment", "#states: 99"]


def _is_entry(line):
    """A one-line T/O/R entry ``K: index : ... : value`` (no data lines after it)."""
    code = line.split("#", 1)[0].strip()
    if not code[:2] in ("T:", "O:", "R:"):
        return None
    fields = [f.split() for f in code.split(":")]
    if len(fields) < 4 or not fields[-1]:
        return None
    return code[0], fields[1:-1]


def independent(a, b):
    """Two one-line entries of the same kind that write disjoint entries, whatever
    the order: some index field names different values, both written alike."""
    ea, eb = _is_entry(a), _is_entry(b)
    if ea is None or eb is None or ea[0] != eb[0] or len(ea[1]) != len(eb[1]):
        return False
    for x, y in zip(ea[1], eb[1]):
        if len(x) == len(y) and any(p != q and "*" not in (p, q) and p.isdigit() == q.isdigit()
                                    for p, q in zip(x, y)):
            return True
    return False


@st.composite
def neutral_mutants(draw, lines):
    """``(text, what was done)`` for mutations that must not change the model read."""
    lines = list(lines)
    done = []
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["blank line", "comment line", "trailing comment", "white space",
                                   "spaces around colons", "swap independent entries", "swap discount and values"]))
        i = draw(st.integers(0, len(lines) - 1))
        if op == "blank line":
            lines.insert(i, draw(st.sampled_from(["", " ", "\t", "   \t "])))
        elif op == "comment line":
            lines.insert(i, draw(st.sampled_from(COMMENTS)))
        elif op == "trailing comment" and '"' not in lines[i]:
            lines[i] = lines[i] + draw(st.sampled_from([" # note", "\t#", "#x: 1 : 2"]))
        elif op == "white space":
            pad = draw(st.sampled_from([" ", "\t", "  \t"]))
            lines[i] = draw(st.sampled_from([pad + lines[i], lines[i] + pad, lines[i].replace(" ", pad)]))
        elif op == "spaces around colons" and not lines[i].lstrip().startswith("#"):
            code, hash_, comment = lines[i].partition("#")
            lines[i] = code.replace(":", " : ") + hash_ + comment
        elif op == "swap independent entries":
            pairs = [k for k in range(len(lines) - 1) if independent(lines[k], lines[k + 1])]
            if pairs:
                k = draw(st.sampled_from(pairs))
                lines[k], lines[k + 1] = lines[k + 1], lines[k]
        elif op == "swap discount and values":
            at = {ln.split(":")[0].strip(): k for k, ln in enumerate(lines) if ln.startswith(("discount:", "values:"))}
            if len(at) == 2:
                a, b = at["discount"], at["values"]
                lines[a], lines[b] = lines[b], lines[a]
        done.append(op)
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    return newline.join(lines), done


def same_model(a, b):
    assert a.discount == b.discount and a.name == b.name
    assert [x.name for x in a.agents] == [x.name for x in b.agents]
    assert [v.labels for v in a.variables_list()] == [v.labels for v in b.variables_list()]
    for x, y in zip(joint_tables(a), joint_tables(b)):
        assert np.array_equal(np.asarray(x), np.asarray(y)) and np.array_equal(np.signbit(x), np.signbit(y))


def test_independence_of_entries():
    assert independent("T: 0 0 : 0 : 0 : 1.0", "T: 0 1 : 0 : 0 : 0.7")
    assert independent("R: open-left open-left : tiger-left : * : * : -50",
                       "R: open-right open-right : tiger-right : * : * : -50")
    assert independent("R: listen listen: * : * : * : -2", "R: open-left open-left : tiger-left : * : * : -50")
    assert not independent("R: listen listen: * : * : * : -2", "R: listen listen : tiger-left : * : * : 5")
    assert not independent("T: 0 0 : 0 : 0 : 1.0", "T: * : 0 : 0 : 0.5")  # a wildcard overlaps
    assert not independent("T: 0 0 : 0 : 0 : 1.0", "T: listen listen : 0 : 0 : 0.5")  # names vs indices
    assert not independent("T: 0 0 : 0 : 0 : 1.0", "O: 0 1 : 0 : 0 : 0.5")
    assert not independent("T: 0 0 : 0 :", "T: 0 1 : 0 :")  # rows follow


NEUTRAL_SETTINGS = settings(max_examples=40, deadline=None, derandomize=True,
                            suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@pytest.mark.parametrize("name", SMALL_FILES)
def test_neutral_mutations_read_the_same_model(problems, tmp_path, name):
    lines = read_lines(problems, name)
    original = load_dpomdp(problems / f"{name}.dpomdp")
    path = tmp_path / f"{name}.dpomdp"  # the same name: the model is named after the file
    swaps = []

    @NEUTRAL_SETTINGS
    @given(neutral_mutants(lines))
    def run(mutant):
        text, done = mutant
        path.write_bytes(text.encode("utf-8"))
        same_model(load_dpomdp(path), original)
        swaps.extend(op for op in done if op.startswith("swap"))

    run()
    # the reordering mutations did happen (the files have independent entries to swap)
    assert "swap independent entries" in swaps
