"""Checkpoints written before the planners moved out of ``decpomdp.em`` still resume exactly.

``tests/data/checkpoint-*-before-planners.json`` were written by the solver
as it stood before (``benchmarks/behaviour.py`` fingerprints the same
solves): a pipeline solve cut inside restart 2's EM, and a plain-EM solve
cut inside restart 1.  Resumed now, each must end exactly where the same
solve run now in one go ends.
"""

import shutil
from pathlib import Path

import pytest

import decpomdp as dp

DATA = Path(__file__).resolve().parent / "data"

CASES = {
    "checkpoint-pipeline-before-planners.json": dict(nodes=2, restarts=4, max_iter=100, seed=5,
                                                     algorithm="pipeline"),
    "checkpoint-em-before-planners.json": dict(nodes=2, restarts=3, max_iter=50, seed=7, algorithm="em",
                                               accelerate="none"),
}


def _rows(run):
    return [(r.iteration, r.likelihood, r.value, r.e_steps, r.m_steps, r.phase) for r in run.history]


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_an_old_checkpoint_resumes_to_the_uninterrupted_solve(name, tmp_path):
    path = tmp_path / name
    shutil.copy(DATA / name, path)  # a resume writes its checkpoint back
    m = dp.models.dectiger()
    saved = dp.solver.load_checkpoint(path)
    assert saved.partial and not saved.complete  # cut inside a restart's EM
    again = dp.solver.resume(m, path)
    full = dp.solve(m, **CASES[name])
    # The restarts the checkpoint had finished are kept as they were (the pipeline has changed
    # since: its restarts now grow their controllers); the others run as an uninterrupted solve's.
    expected = [saved.finished[k] if k in saved.finished else run for k, run in enumerate(full.runs)]
    assert [_rows(r) for r in again.runs] == [_rows(r) for r in expected]
    assert [r.value for r in again.runs] == [r.value for r in expected]
    assert [r.stopped for r in again.runs] == [r.stopped for r in expected]
    assert again.value == max(r.value for r in expected) == pytest.approx(dp.evaluate(m, again.policy), abs=1e-12)
