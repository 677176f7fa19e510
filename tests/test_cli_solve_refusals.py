"""A hostile user of ``solve``: refused before the work, never a traceback, never a wrong number."""

import json
import os
import stat

import numpy as np
import pytest

import decpomdp as dp
from decpomdp import cli
from decpomdp.solver import CheckpointError, solve
from decpomdp.files import atomic_write, remove_stale_temporaries


def run_main(argv, capsys):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# -- 2: sizes estimated before anything is allocated ---------------------------------------
@pytest.mark.slow
def test_huge_controllers_are_refused_with_the_estimate_before_allocating(capsys, monkeypatch):
    monkeypatch.setenv("DECPOMDP_MEMORY_LIMIT", "1G")
    m = dp.models.recycling_robots()
    code, out, err = run_main(["solve", "recycling", "--nodes", "100000", "--quiet"], capsys)
    assert code == 2 and "Traceback" not in err
    assert "random controllers of 100000, 100000 nodes would need about" in err
    assert "more than the memory limit" in err and "use fewer controller nodes" in err
    # Controllers that fit, a chain that does not: every engine says why.
    code, out, err = run_main(["solve", "dectiger", "--nodes", "3000", "--quiet"], capsys)
    assert code == 2, err
    assert err.startswith("decpomdp solve: error: no engine applies to model dectiger: ")
    for engine in ("decomposed: ", "sparse: ", "dense: ", "series: the series engine"):
        assert engine in err
    with pytest.raises(dp.EngineError, match="series: the series engine .* would need about .* more than the "
                                             "memory limit of 1 GiB"):
        dp.plan(m, dp.random_policy(m, nodes=3000, seed=0))


# -- 3, 12: parameters checked at the boundary ------------------------------------------------
@pytest.mark.parametrize("option,value,message", [
    ("--max-iter", "-1", "max_iter must be >= 0, got -1"),
    ("--floor", "-0.5", r"floor must be in [0, 1), got -0.5"),
    ("--floor", "2", r"floor must be in [0, 1), got 2.0"),
    ("--tol", "nan", "tol must be finite, got nan"),
    ("--restarts", "0", "restarts must be >= 1, got 0"),
    ("--checkpoint-every", "0", "checkpoint_every must be >= 1, got 0"),
    ("--checkpoint-every", "-1", "checkpoint_every must be >= 1, got -1"),
    ("--every", "-1", "--every must be >= 0 (0: no progress lines), got -1"),
    ("--workers", "0", "workers must be >= 1, got 0"),
])
def test_out_of_range_solve_options_are_refused_with_the_range(tmp_path, capsys, option, value, message):
    base = {"--nodes": "2", "--restarts": "1", "--max-iter": "3"}
    base[option] = value
    argv = ["solve", "dectiger", "--quiet"] + [x for kv in base.items() for x in kv]
    if option == "--checkpoint-every":
        argv += ["--checkpoint", tmp_path / "ck.json"]
    code, out, err = run_main(argv, capsys)
    assert (code, out) == (2, "") and message in err and "Traceback" not in err
    assert not (tmp_path / "ck.json").exists()
    with pytest.raises(ValueError):
        dp.solve(dp.models.dectiger(), nodes=2.5)


# -- 7, 8: output paths checked before the work ------------------------------------------------
def test_out_and_checkpoint_naming_one_file_are_refused(tmp_path, capsys):
    same = tmp_path / "x.json"
    code, _, err = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "1", "--max-iter", "3",
                             "--out", same, "--checkpoint", same], capsys)
    assert code == 2 and "name the same file: the result would overwrite the checkpoint" in err
    assert not same.exists()
    # --resume continues checkpointing to its file: --out must not be it either.
    ck = tmp_path / "ck.json"
    assert run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "1", "--max-iter", "3", "--quiet",
                     "--checkpoint", ck], capsys)[0] == 0
    before = ck.read_text()
    code, _, err = run_main(["solve", "--resume", ck, "--out", ck], capsys)
    assert code == 2 and "--resume (where checkpoints continue)" in err and ck.read_text() == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_an_unwritable_out_is_refused_before_the_work(tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        code, _, err = run_main(["solve", "dectiger", "--out", locked / "p.json", "--quiet"], capsys)
    finally:
        locked.chmod(stat.S_IRWXU)
    assert code == 2 and "is not writable" in err


def test_an_out_that_is_a_directory_or_in_no_directory_is_refused_at_once(tmp_path, capsys):
    for target, message in ((tmp_path, "is a directory, not a file"), (tmp_path / "no" / "p.json", "no such directory")):
        code, out, err = run_main(["solve", "dectiger", "--nodes", "2", "--restarts", "50", "--max-iter", "5000",
                                   "--tol", "-1", "--out", target], capsys)
        assert code == 2 and message in err and out == ""  # nothing was solved: no progress line


# -- 9: a checkpoint identifies its model by content and its numbers are re-checked ------------
def small_checkpoint(tmp_path, model=None):
    path = tmp_path / "ck.json"
    solve(model or dp.models.dectiger(), nodes=2, restarts=2, seed=0, max_iter=20, checkpoint=path)
    return path


def test_a_checkpoint_of_an_edited_model_is_refused(tmp_path):
    m = dp.models.dectiger()
    path = small_checkpoint(tmp_path, m)
    r = m.rewards[0]
    changed = np.array(r.data)
    changed.flat[0] += 1.0  # one reward, same name and sizes
    edited = dp.DecPOMDP(m.agents, m.states, m.initial, m.transitions, m.observations,
                         [dp.Factor(changed, r.inds, name=r.name)], discount=m.discount, name=m.name)
    assert edited.digest() != m.digest() and edited.n_states == m.n_states
    with pytest.raises(CheckpointError, match=r"another model: digest .* \(the model's tables changed"):
        solve(edited, nodes=2, restarts=2, seed=0, max_iter=20, resume=path)


def test_a_checkpoint_whose_stored_value_was_edited_is_refused(tmp_path):
    path = small_checkpoint(tmp_path)
    doc = json.loads(path.read_text())
    doc["finished"][0]["value"] = 1e9
    path.write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="restart 0: stored value 1000000000.0 is not its policy's exact value"):
        solve(dp.models.dectiger(), nodes=2, restarts=2, seed=0, max_iter=20, resume=path)


def test_a_checkpoint_with_a_restart_index_out_of_range_is_refused(tmp_path, capsys):
    path = small_checkpoint(tmp_path)
    doc = json.loads(path.read_text())
    doc["finished"][1]["restart"] = 99
    path.write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match=r"restart\(s\) \[99\], outside 0..1"):
        solve(dp.models.dectiger(), nodes=2, restarts=2, seed=0, max_iter=20, resume=path)
    code, _, err = run_main(["solve", "dectiger", "--resume", path, "--quiet"], capsys)
    assert code == 2 and "outside 0..1" in err


# -- 18: stale temporary files of killed writers are cleaned ----------------------------------
def test_stale_temporaries_of_dead_writers_are_removed_on_the_next_write(tmp_path):
    target = tmp_path / "ck.json"
    dead = tmp_path / ".ck.json.999999999.tmp"
    live = tmp_path / f".ck.json.{os.getppid()}.tmp"  # a running process's write in flight stays
    other = tmp_path / ".other.json.999999999.tmp"
    for f in (dead, live, other):
        f.write_text("{")
    atomic_write(target, "{}")
    assert target.read_text() == "{}" and not dead.exists() and live.exists() and other.exists()
    assert remove_stale_temporaries(target) == []
