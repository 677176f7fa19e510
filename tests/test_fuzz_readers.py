"""Fuzzing the readers with mutated real files.

Real files are mutated by hypothesis: ``.dpomdp`` benchmark files, SDM'Studio
``.ndpomdp`` files and policy files written by the library (lines and tokens
deleted, duplicated, swapped or replaced by hostile ones such as huge counts,
``1e308``, ``nan``, a byte order mark; JSON values replaced by strings,
booleans, huge numbers, deep nesting).  Each mutant is read by the library
and by the command line, and:

* the library returns a model or policy, or raises a ValueError subclass
  (the parse errors, :class:`~decpomdp.files.ResourceError`, ModelError,
  PolicyError) whose message names the file, never another exception;
* the command line exits with 0 or 2, never a traceback, an error line
  naming the file, and prints a finite value for an accepted policy;
* memory stays bounded: everything runs in a child process under an
  address-space limit (4 GiB) with ``DECPOMDP_MEMORY_LIMIT=1G``, and no
  mutant may reach a ``MemoryError`` (the estimates must refuse first);
* no mutant takes more than 5 seconds.

The suite runs 600 cases; ``python
tests/fuzz_inputs.py --cases 10000`` runs the long version (the same
code, random seeds) and prints the counts.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import io
import json
import math
import sys
import tempfile
import time
import warnings
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, seed as fixed_seed, settings
from hypothesis import strategies as st

import fuzzing
from fuzzing import ADDRESS_SPACE, DPOMDP_POOL, MEMORY_LIMIT, text_mutants

HERE = Path(__file__).resolve().parent
PROBLEMS = HERE.parent.parent / "shared" / "problems"

#: Files mutated, by kind; the share of the cases each gets.
DPOMDP_FILES = ["dectiger", "broadcastChannel", "recycling", "GridSmall"]
NDPOMDP_FILES = ["example4_3-1", "example5P_3-1", "example4_star_3-1"]
SHARES = {"dpomdp": 0.45, "ndpomdp": 0.25, "policy": 0.3}

#: The child's address-space limit and the memory limit its estimates use.

#: Seconds one mutant may take.
CASE_SECONDS = 5.0

#: Mutants in the suite's run.
SUITE_CASES = 600

ND_POOL = ["NumOfAgents=5", "NumOfAgents=99999999999", "NumOfStates=99999999999", "NumOfStates=40000",
           "NumOfActions=2:2:99999999999:2", "NumOfObservations=99999999999", "NumOfObservations=0", "Network",
           "StartingBelief", "Reward", "Transitions", "Observations", "/*", "*/", "x", "0:x:0xxx", "1:3:11xx",
           "0", "1", "7", "-1", "0.5", "1e308", "-1e308", "nan", "inf", "1.0000001", "\ufeff", "=", ":"]


# -- mutations ----------------------------------------------------------------------------------

HOSTILE_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-3, 3), st.sampled_from([10 ** 400, -1, 2, 0.5, 1.0000000001]),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
    st.sampled_from([[], {}, [[]], [1.0], [[1.0, 0.0]], "0.5", "nan"]),
    st.recursive(st.floats(0, 1), lambda inner: st.lists(inner, max_size=3), max_leaves=6),
)


@st.composite
def policy_mutants(draw, doc):
    """A policy document with values replaced, keys added or removed, lists cut or
    extended, or its JSON text damaged."""
    doc = json.loads(json.dumps(doc))

    def hostile():
        # a copy: sampled_from hands out the same list objects, which later edits would change
        return copy.deepcopy(draw(HOSTILE_VALUES))

    for _ in range(draw(st.integers(1, 3))):
        # A random place: walk down from the top.
        parent, key = None, None
        node = doc
        for _ in range(draw(st.integers(1, 6))):
            if isinstance(node, dict) and node:
                k = draw(st.sampled_from(sorted(node)))
            elif isinstance(node, list) and node:
                k = draw(st.integers(0, len(node) - 1))
            else:
                break
            parent, key, node = node, k, node[k]
        op = draw(st.sampled_from(["replace", "delete", "add key", "append", "cut", "deep"]))
        if parent is None:
            if op == "add key" and isinstance(doc, dict):
                doc[draw(st.sampled_from(["extra", "digest", "model", "discount", "format", "agents"]))] = \
                    hostile()
            continue
        if op == "replace":
            parent[key] = hostile()
        elif op == "delete":
            del parent[key]
        elif op == "add key" and isinstance(node, dict):
            node[draw(st.sampled_from(["nu", "pi", "lam", "lamda", "x"]))] = hostile()
        elif op == "append" and isinstance(node, list):
            node.append(hostile() if not node else copy.deepcopy(node[-1]))
        elif op == "cut" and isinstance(node, list):
            del node[draw(st.integers(0, len(node))):]
        elif op == "deep":
            parent[key] = json.loads("[" * 50 + "1" + "]" * 50)
    text = json.dumps(doc, indent=draw(st.sampled_from([None, 1])))
    damage = draw(st.sampled_from(["none", "none", "truncate", "insert", "deep text", "binary"]))
    if damage == "truncate":
        text = text[: draw(st.integers(0, len(text)))]
    elif damage == "insert":
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.sampled_from(["[", "]", "{", ",", "NaN", "Infinity", '"', "1e999"])) + text[at:]
    elif damage == "deep text":
        text = "[" * 100000
    return text.encode("utf-8") if damage != "binary" else b"\x80\xff" + text.encode("utf-8")


# -- checks -------------------------------------------------------------------------------------

def library_errors():
    from decpomdp import (CheckpointError, DpomdpParseError, ModelError, NdpomdpParseError, PolicyError,
                          ResourceError)

    return (DpomdpParseError, NdpomdpParseError, ResourceError, ModelError, PolicyError, CheckpointError)


def run_cli(args):
    from decpomdp.cli import main

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        status = main([str(a) for a in args])
    return status, out.getvalue(), err.getvalue()


def check_model_file(path, stats):
    import decpomdp as dp

    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            model = dp.load(path)
        except library_errors() as exc:
            assert str(path) in str(exc), exc
            accepted = False
        else:
            assert isinstance(model, dp.DecPOMDP)
            accepted = True
    status, out, err = run_cli(["info", path])
    assert status in (0, 2), (status, err)
    assert "Traceback" not in err and "out of memory" not in err, err
    assert status == (0 if accepted else 2), (accepted, status, err)
    if status == 2:
        last = err.strip().splitlines()[-1]
        assert last.startswith("decpomdp info: error: ") and str(path) in last, err
    assert time.perf_counter() - start < CASE_SECONDS
    stats["accepted" if accepted else "refused"] += 1
    stats["distinct"].add(hashlib.sha1(Path(path).read_bytes()).hexdigest())


def check_policy_file(path, stats):
    import decpomdp as dp

    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            policy = dp.JointPolicy.load(path)
        except library_errors() as exc:
            assert str(path) in str(exc), exc
            accepted = False
        else:
            accepted = True
    status, out, err = run_cli(["evaluate", "dectiger", path])
    assert status in (0, 2), (status, err)
    assert "Traceback" not in err and "out of memory" not in err, err
    if status == 0:
        assert accepted and math.isfinite(float(out)), (out, err)
    else:
        last = err.strip().splitlines()[-1]
        assert last.startswith("decpomdp evaluate: error: ") and str(path) in last, err
        if accepted:  # read, but not a policy for dectiger
            assert f"{path}: does not fit model dectiger: " in last, last
            assert len(policy.controllers) != 2 or policy.structure != dp.random_policy(
                dp.models.dectiger(), [2, 3]).structure
    assert time.perf_counter() - start < CASE_SECONDS
    stats["accepted" if status == 0 else "refused"] += 1
    stats["distinct"].add(hashlib.sha1(Path(path).read_bytes()).hexdigest())


def run_kind(kind, cases, seed, workdir, stats):
    """``cases`` hypothesis examples of one kind (derandomized when ``seed`` is None)."""
    import decpomdp as dp

    config = settings(max_examples=max(cases, 1), deadline=None, database=None, derandomize=seed is None,
                      suppress_health_check=list(HealthCheck))
    if kind == "policy":
        m = dp.models.dectiger()
        doc = dp.random_policy(m, nodes=[2, 3], seed=0).to_dict(m.discount, model="dectiger", digest=m.digest())
        path = workdir / "mutant.json"

        @config
        @given(policy_mutants(doc))
        def case(data):
            path.write_bytes(data)
            check_policy_file(path, stats[kind])
    else:
        names = DPOMDP_FILES if kind == "dpomdp" else NDPOMDP_FILES
        folder = PROBLEMS if kind == "dpomdp" else PROBLEMS / "ndpomdp"
        texts = {n: (folder / f"{n}.{kind}").read_text(encoding="utf-8", errors="surrogateescape").split("\n")
                 for n in names}
        pool = DPOMDP_POOL if kind == "dpomdp" else ND_POOL
        path = workdir / f"mutant.{kind}"

        @config
        @given(st.sampled_from(names).flatmap(lambda n: text_mutants(texts[n], pool)))
        def case(text):
            path.write_bytes(text.encode("utf-8", errors="surrogateescape"))
            check_model_file(path, stats[kind])

    if seed is not None:
        case = fixed_seed(seed)(case)
    case()


def run_all(cases, seed=None):
    """Run ``cases`` mutants in all; the counts per kind (raises at the first failure)."""
    stats = {kind: {"accepted": 0, "refused": 0, "distinct": set()} for kind in SHARES}
    with tempfile.TemporaryDirectory() as tmp:
        for kind, share in SHARES.items():
            run_kind(kind, int(round(cases * share)), seed, Path(tmp), stats)
    for counts in stats.values():
        counts["distinct"] = len(counts["distinct"])
    return stats


def run_child(cases: int, seed=None, timeout=600):
    """:func:`run_all` in a child process under the address-space limit (:func:`fuzzing.run_child`)."""
    return fuzzing.run_child("test_fuzz_readers", cases, seed, timeout)


@pytest.mark.slow
def test_mutated_files_are_read_or_refused_clearly_under_a_memory_limit(problems):
    start = time.perf_counter()
    status, stats, err = run_child(SUITE_CASES, timeout=300)
    assert status == 0, err[-4000:]
    total = sum(s["accepted"] + s["refused"] for s in stats.values())
    assert total >= SUITE_CASES - 5 and sum(s["distinct"] for s in stats.values()) >= SUITE_CASES // 2, stats
    for kind, counts in stats.items():
        # both outcomes occur for every kind: the mutations are neither all harmless nor all fatal
        assert counts["accepted"] > 0 and counts["refused"] > 0, stats
    assert time.perf_counter() - start < 120


def test_the_checks_catch_what_they_should(tmp_path, problems):
    # A reader that raised another exception, or a message without the file, must fail the checks.
    stats = {"accepted": 0, "refused": 0, "distinct": set()}
    good = tmp_path / "tiger.dpomdp"
    good.write_text((problems / "dectiger.dpomdp").read_text())
    check_model_file(good, stats)
    bad = tmp_path / "bad.dpomdp"
    bad.write_text("agents: 2\n")
    check_model_file(bad, stats)
    assert stats["accepted"] == 1 and stats["refused"] == 1 and len(stats["distinct"]) == 2
    import decpomdp as dp

    real = dp.load

    def broken(path, **kw):
        raise IndexError("boom")

    dp.load = broken
    try:
        try:
            check_model_file(good, stats)
        except IndexError:
            pass
        else:
            raise AssertionError("an IndexError from the reader went unnoticed")
    finally:
        dp.load = real


def main(argv=None):
    parser = argparse.ArgumentParser(description="fuzz the readers with mutated real files")
    parser.add_argument("--cases", type=int, default=10000, help="mutants in all (default 10000)")
    parser.add_argument("--seed", type=int, default=None, help="hypothesis seed (default: derandomized)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    status, stats, err = run_child(args.cases, args.seed, timeout=24 * 3600)
    if status != 0:
        print(err[-8000:], file=sys.stderr)
        print(f"FAILED (status {status}) after {time.perf_counter() - start:.0f} s", file=sys.stderr)
        return 1
    for kind, counts in stats.items():
        print(f"{kind:8s} {counts['accepted'] + counts['refused']:6d} cases ({counts['distinct']} distinct files): "
              f"{counts['accepted']:6d} accepted, {counts['refused']:6d} refused with a message naming the file")
    print(f"all {sum(c['accepted'] + c['refused'] for c in stats.values())} cases passed in "
          f"{time.perf_counter() - start:.0f} s (address space {ADDRESS_SPACE // 2**30} GiB, "
          f"DECPOMDP_MEMORY_LIMIT={MEMORY_LIMIT})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
