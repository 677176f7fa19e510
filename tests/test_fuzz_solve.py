"""Fuzzing ``solve``: mutated checkpoints and hostile command-line arguments.

Every case runs ``decpomdp solve`` in this process and must exit with 0 or 2
(never a traceback: ``cli.main`` lets any other exception through, which
fails the test), print an error line for a refusal, and leave no result or
checkpoint file with a non-finite number.
"""

import copy
import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from decpomdp import cli

HOSTILE = ["-1", "0", "nan", "inf", "-inf", "1e309", "abc", "", "2.5", "99999999999999999999", "1,0", "3,", "--",
           "\x00", "1e-400"]
#: Options with values that keep a valid run short (the fuzz must not start long solves).
OPTIONS = {
    "--nodes": ["1", "2", "1,2", "2,1,3", "200000", "1,99999999"],
    "--restarts": ["1", "2"],
    "--seed": ["0", "7", "-3", "18446744073709551616"],
    "--max-iter": ["0", "1", "3"],
    "--tol": ["1e-8", "-1", "0", "1e308"],
    "--floor": ["0", "0.01", "0.999", "1", "-0.0"],
    "--discount": ["0.5", "0.9", "1", "0", "1.5"],
    "--every": ["0", "1", "5"],
    "--checkpoint-every": ["1", "2", "0", "-5"],
    "--method": ["auto", "dense", "series", "sparse", "decomposed", "typo"],
    "--accelerate": ["none", "squarem", "fast"],
    "--workers": ["1", "0", "-2"],
}


def finite_json(path):
    """True when the JSON file at ``path`` (if any) holds only finite numbers."""
    if not path.exists():
        return True
    ok = True

    def check(x):
        nonlocal ok
        if isinstance(x, float) and not math.isfinite(x):
            ok = False
        elif isinstance(x, dict):
            for v in x.values():
                check(v)
        elif isinstance(x, list):
            for v in x:
                check(v)

    check(json.loads(path.read_text(), parse_constant=lambda c: float(c)))
    return ok


def run(argv, capsys):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err
    if code == 2:
        assert "error:" in err, err
    return code, err


@st.composite
def solve_arguments(draw):
    chosen = draw(st.lists(st.sampled_from(sorted(OPTIONS)), max_size=5, unique=True))
    argv = ["--quiet", "--max-iter", "3", "--restarts", "1"]
    for option in chosen:
        value = draw(st.one_of(st.sampled_from(OPTIONS[option]), st.sampled_from(HOSTILE)))
        argv += [option, value]
    return argv


@pytest.mark.slow
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(argv=solve_arguments(), model=st.sampled_from(["dectiger", "recycling", "broadcast:2", "meeting:x",
                                                        "firefighting:2", "nosuchmodel"]))
def test_hostile_solve_arguments_exit_0_or_2_and_write_finite_numbers(tmp_path_factory, capsys, argv, model):
    where = tmp_path_factory.mktemp("fuzz")
    out, ck = where / "out.json", where / "ck.json"
    extra = ["--out", out] + (["--checkpoint", ck] if "--checkpoint-every" in argv else [])
    try:
        run(["solve", model, *argv, *extra], capsys)
    except SystemExit as exc:  # argparse refusing an option's form: its own usage error, status 2
        assert exc.code == 2
        capsys.readouterr()
    assert finite_json(out) and finite_json(ck)


@pytest.fixture(scope="module")
def checkpoint_doc(tmp_path_factory):
    path = tmp_path_factory.mktemp("ck") / "ck.json"
    assert cli.main(["solve", "dectiger", "--nodes", "2", "--restarts", "2", "--max-iter", "6", "--quiet",
                     "--checkpoint", str(path)]) == 0
    return json.loads(path.read_text())


def _paths(doc, prefix=()):
    """Every (path of keys and indices) inside a JSON document."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):
            yield from _paths(v, prefix + (i,))


VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20), st.floats(allow_nan=True),
                   st.text(max_size=5), st.lists(st.integers(-3, 3), max_size=3),
                   st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


@st.composite
def mutated(draw, doc):
    doc = copy.deepcopy(doc)
    paths = [p for p in _paths(doc) if p]
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(paths))
        parent = doc
        try:
            for key in path[:-1]:
                parent = parent[key]
            if draw(st.booleans()) and isinstance(parent, dict):
                parent.pop(path[-1], None)
            else:
                parent[path[-1]] = draw(VALUES)
        except (KeyError, IndexError, TypeError):
            continue
    return doc


@pytest.mark.slow
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_checkpoints_resume_or_are_refused(tmp_path_factory, capsys, checkpoint_doc, data):
    doc = data.draw(mutated(checkpoint_doc))
    where = tmp_path_factory.mktemp("fuzz")
    ck, out = where / "ck.json", where / "out.json"
    ck.write_text(json.dumps(doc))
    code, err = run(["solve", "dectiger", "--resume", ck, "--out", out, "--quiet"], capsys)
    if code == 2:
        assert str(ck) in err or "checkpoint" in err or "setting" in err, err
    assert finite_json(out)
