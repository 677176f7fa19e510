"""``.dpomdp`` files changed in ways that do not change their meaning read as the same model.

The mutation fuzz (``test_models_dpomdp_mutation``) checks that mangled files load or
fail cleanly; this checks that accepted files are read *correctly*: whitespace
(spaces, tabs, blank lines, CRLF line endings), ``#`` comments (whole lines and
line ends), entries in another order where they are disjoint (the files the
writer produces name every entry once) and numbers spelled differently but
equal (``0.5`` as ``5.00000000000000000e-01``) leave every table, label and
the discount exactly as in the unmutated reading.
"""

import pytest
import random
import re
from functools import lru_cache

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import decpomdp as dp
from decpomdp.models import joint_tables

BUILTINS = ["dectiger", "broadcast", "recycling", "meeting"]
KINDS = ["reorder", "comments", "whitespace", "blank lines", "numbers", "crlf"]
ENTRY = re.compile(r"^\s*[TOR]\s*:")
FLOAT = re.compile(r"^[-+]?(\d+\.\d*|\.\d+)([eE][-+]?\d+)?$")

FUZZ = settings(max_examples=25, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@lru_cache(maxsize=None)
def written(name: str) -> str:
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"{name}.dpomdp"
        dp.save(dp.models.get(name), path)
        return path.read_text()


def mutate(text: str, kinds, seed: int) -> str:
    """``text`` with the semantically neutral changes ``kinds``, drawn from ``seed``."""
    rng = random.Random(seed)
    lines = text.split("\n")
    if "reorder" in kinds:
        first = next(i for i, line in enumerate(lines) if ENTRY.match(line))
        blocks, current = [], None
        for line in lines[first:]:
            if ENTRY.match(line) or current is None:
                current = [line]
                blocks.append(current)
            else:
                current.append(line)
        tail = blocks[-1][-1:] if blocks[-1][-1] == "" else []  # keep the final newline last
        if tail:
            blocks[-1] = blocks[-1][:-1]
        rng.shuffle(blocks)
        lines = lines[:first] + [line for block in blocks for line in block] + tail
    if "numbers" in kinds:
        def respell(token):
            return f"{float(token):.17e}" if FLOAT.match(token) and rng.random() < 0.5 else token
        lines = [line if line.lstrip().startswith("#") else " ".join(respell(t) for t in line.split(" "))
                 for line in lines]
    if "whitespace" in kinds:
        def space():
            return rng.choice([" ", "  ", "\t", " \t ", "   "])
        lines = [(space() if rng.random() < 0.2 else "") + re.sub(" ", lambda _: space(), line)
                 + (space() if rng.random() < 0.2 else "") if line and not line.lstrip().startswith("#") else line
                 for line in lines]
    if "comments" in kinds:
        out = []
        for line in lines:
            if rng.random() < 0.1:
                out.append("#" + rng.choice(["", " note", " T: 0 0 : 0 : 1.0", "# x : y", " agents: 7"]))
            if line and rng.random() < 0.1:
                line += rng.choice([" # trailing", "\t#", " #: 0.5 0.5", "#"])
            out.append(line)
        lines = out
    if "blank lines" in kinds:
        out = []
        for line in lines:
            out.append(line)
            if rng.random() < 0.1:
                out.append(rng.choice(["", " ", "\t"]))
        lines = out
    return ("\r\n" if "crlf" in kinds else "\n").join(lines)


def reading(path, discount=None):
    m = dp.load(path, discount=discount)
    labels = ([list(v.labels) for v in m.states], [list(a.action.labels) for a in m.agents],
              [list(a.observation.labels) for a in m.agents])
    return m, labels, joint_tables(m)


def assert_same_model(a, b):
    (ma, la, ta), (mb, lb, tb) = a, b
    assert (ma.n_agents, ma.n_states, ma.discount) == (mb.n_agents, mb.n_states, mb.discount)
    assert la == lb
    for x, y in zip(ta, tb):
        assert x.shape == y.shape and np.array_equal(x, y)


@pytest.mark.slow
@FUZZ
@given(name=st.sampled_from(BUILTINS), kinds=st.sets(st.sampled_from(KINDS), min_size=1),
       seed=st.integers(0, 2**32 - 1))
def test_neutral_changes_to_a_written_file_read_as_the_same_model(tmp_path_factory, name, kinds, seed):
    d = tmp_path_factory.mktemp("neutral")
    original, changed = d / "original" / f"{name}.dpomdp", d / "changed" / f"{name}.dpomdp"
    for path, text in ((original, written(name)), (changed, mutate(written(name), kinds, seed))):
        path.parent.mkdir()
        path.write_bytes(text.encode())
    assert_same_model(reading(changed), reading(original))


def test_the_mutations_change_the_text():
    text = written("dectiger")
    for kind in KINDS:
        assert mutate(text, {kind}, 1) != text, kind
    # Reordering moves whole entries: the same lines in another order.
    moved = mutate(text, {"reorder"}, 1)
    assert sorted(moved.split("\n")) == sorted(text.split("\n"))


@FUZZ
@given(name=st.sampled_from(["dectiger", "broadcastChannel", "recycling", "GridSmall"]),
       kinds=st.sets(st.sampled_from(["comments", "whitespace", "blank lines", "numbers", "crlf"]), min_size=1),
       seed=st.integers(0, 2**32 - 1))
def test_neutral_changes_to_a_benchmark_file_read_as_the_same_model(problems, tmp_path_factory, name, kinds, seed):
    # The files' entries overlap (wildcards, later entries win): their order is kept.
    text = (problems / f"{name}.dpomdp").read_text(encoding="latin-1")
    d = tmp_path_factory.mktemp("neutral")
    changed = d / f"{name}.dpomdp"
    changed.write_bytes(mutate(text, kinds, seed).encode("latin-1"))
    assert_same_model(reading(changed, 0.9), reading(problems / f"{name}.dpomdp", 0.9))
