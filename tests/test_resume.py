"""Resume: a checkpoint continues what it was (its time limit too), wherever and under whatever
name its model now is, and a malformed one is refused, never half-trusted."""

import json
import time

import pytest

import decpomdp as dp
from builders import CtrlC
from decpomdp import cli
from decpomdp.solver import CheckpointError, load_checkpoint


def run(capsys, *args):
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def interrupted_checkpoint(path, model, at=(1, 2), **fields):
    """A solve cut at restart ``at[0]``, record ``at[1]``, checkpointed to ``path``."""
    r = dp.solve(model, checkpoint=path, callback=CtrlC(*at), **fields)
    assert r.interrupted
    return r


# -- the time limit is part of what a checkpoint resumes ------------------------------------------
@pytest.mark.slow
def test_a_resumed_solve_keeps_its_time_limit(tmp_path):
    m, ck = dp.models.dectiger(), tmp_path / "ck.json"
    interrupted_checkpoint(ck, m, nodes=2, restarts=40, max_iter=200, tol=-1, seed=0, algorithm="em", time_limit=8)
    doc = json.loads(ck.read_text())
    assert doc["time_limit"] == 8 and load_checkpoint(ck).time_limit == 8
    # Killed at 7.5 s of the 8: half a second is left to the resumed solve.
    doc["elapsed"] = 7.5
    ck.write_text(json.dumps(doc))
    t0 = time.perf_counter()
    r = dp.solver.resume(m, ck)  # no time limit given: the checkpoint's
    seconds = time.perf_counter() - t0
    assert len(r.runs) < 40 and seconds < 5  # without the limit: 40 restarts of 200 iterations
    # The deadline falls inside a run (stopped there) or between two (no other one begun).
    assert r.runs[-1].stopped in (dp.runs.StopReason.TIME_LIMIT, dp.runs.StopReason.MAX_ITER)
    assert all(run.stopped == dp.runs.StopReason.MAX_ITER for run in r.runs[:-1])
    # Its own checkpoint keeps the limit for the next resume.
    assert json.loads(ck.read_text())["time_limit"] == 8


def test_a_resume_on_the_command_line_keeps_the_time_limit(tmp_path, capsys):
    m, ck = dp.models.dectiger(), tmp_path / "ck.json"
    interrupted_checkpoint(ck, m, nodes=2, restarts=40, max_iter=200, tol=-1, seed=0, algorithm="em", time_limit=8)
    doc = json.loads(ck.read_text())
    doc["elapsed"] = 7.9
    ck.write_text(json.dumps(doc))
    t0 = time.perf_counter()
    code, out, err = run(capsys, "solve", "dectiger", "--resume", ck, "--quiet", "--out", tmp_path / "p.json")
    assert code == 0, err
    assert time.perf_counter() - t0 < 5
    assert len(json.loads((tmp_path / "p.json").read_text())["runs"]) < 40


# -- what may change on resume: the final estimate's episodes ---------------------------------------
@pytest.mark.slow
def test_a_resume_may_change_the_episodes_of_the_estimate(tmp_path, capsys):
    m, ck = dp.models.dectiger(), tmp_path / "ck.json"
    interrupted_checkpoint(ck, m, nodes=2, restarts=3, max_iter=20, seed=0, episodes=50_000)
    code, out, err = run(capsys, "solve", "dectiger", "--resume", ck, "--episodes", "100", "--quiet")
    assert code == 0, err
    assert "other settings" not in err
    r = dp.solve(m, dp.Settings(nodes=2, restarts=3, max_iter=20, seed=0, episodes=100), resume=ck)
    assert len(r.runs) == 3
    # Settings that decide the restarts may not.
    code, out, err = run(capsys, "solve", "dectiger", "--resume", ck, "--max-iter", "30", "--quiet")
    assert code == 2 and "was made with other settings: --max-iter 30 (checkpoint: 20)" in err


# -- the model: by content, wherever it is -----------------------------------------------------------
def test_a_renamed_model_file_with_the_same_content_resumes(tmp_path, capsys):
    first, ck = tmp_path / "a.dpomdp", tmp_path / "ck.json"
    dp.save(dp.models.dectiger(), first)
    code, out, err = run(capsys, "solve", first, "--discount", "0.9", "--nodes", "2", "--restarts", "2",
                         "--max-iter", "10", "--quiet", "--checkpoint", ck)
    assert code == 0, err
    renamed = tmp_path / "b.dpomdp"
    first.rename(renamed)
    code, out, err = run(capsys, "solve", renamed, "--resume", ck, "--quiet", "--out", tmp_path / "p.json")
    assert code == 0, err
    # Another model under the old name is still refused, by its content.
    dp.save(dp.models.get("broadcast"), first)
    code, out, err = run(capsys, "solve", first, "--resume", ck, "--quiet")
    assert code == 2 and "checkpoint is of another model" in err


def test_a_relative_model_path_resumes_from_another_directory(tmp_path, capsys, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    dp.save(dp.models.dectiger(), work / "m.dpomdp")
    monkeypatch.chdir(work)
    interrupted = run(capsys, "solve", "m.dpomdp", "--discount", "0.9", "--nodes", "2", "--restarts", "2",
                      "--max-iter", "10", "--quiet", "--checkpoint", "ck.json")
    assert interrupted[0] == 0, interrupted[2]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    code, out, err = run(capsys, "solve", "--resume", work / "ck.json", "--quiet", "--out", "p.json")
    assert code == 0, err
    assert json.loads((elsewhere / "p.json").read_text())["model"] == str(work / "m.dpomdp")


# -- malformed checkpoints are refused ----------------------------------------------------------------
def test_a_checkpoint_missing_a_setting_is_refused_not_defaulted(tmp_path):
    m, ck = dp.models.dectiger(), tmp_path / "ck.json"
    dp.solve(m, nodes=2, restarts=2, max_iter=5, checkpoint=ck)
    doc = json.loads(ck.read_text())
    del doc["settings"]["nodes"]
    ck.write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match=r"missing settings \['nodes'\]"):
        load_checkpoint(ck)


def test_a_checkpoint_listing_a_restart_twice_is_refused(tmp_path):
    m, ck = dp.models.dectiger(), tmp_path / "ck.json"
    dp.solve(m, nodes=2, restarts=3, max_iter=5, checkpoint=ck)
    doc = json.loads(ck.read_text())
    doc["finished"].append(dict(doc["finished"][1]))
    ck.write_text(json.dumps(doc))
    with pytest.raises(CheckpointError, match="restart 1 is listed twice among the restarts finished"):
        load_checkpoint(ck)
