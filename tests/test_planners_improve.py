"""Deterministic improvement (sweeps, rounding, growth), the improve algorithm and the time budget."""

import json
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import decpomdp as dp
from builders import random_flat_model as random_model
from decpomdp import cli
from decpomdp.planners import Context
from decpomdp.planners.improve import GAIN_TOL, Grower, Improver, grown, improve_run, round_policy
from decpomdp.runs import RunResult
from decpomdp.inference import reference_value, reward_scale




@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_agents=st.integers(2, 3), nodes=st.integers(1, 3),
       deterministic=st.booleans())
def test_a_sweep_never_lowers_the_exact_value(seed, n_agents, nodes, deterministic):
    rng = np.random.default_rng(seed)
    m = random_model(rng, n_agents)
    start = dp.random_policy(m, nodes, seed=rng)
    if deterministic:
        start = round_policy(start)
    improver = Improver(m)
    values = []
    policy, value, rounds = improver.sweep(start, callback=lambda p, v: values.append(v) or False)
    before = dp.evaluate(m, start)
    assert value >= before - 1e-12 * max(1, abs(before))
    assert all(b > a for a, b in zip([before] + values, values))  # every accepted change strictly raised it
    assert value == pytest.approx(reference_value(m, policy), abs=1e-9)  # the value claimed is the exact one


def test_the_greedy_choice_is_the_best_one_step_deviation_of_a_node():
    """The gains' best action and successors maximise the one-step value of a
    node against the current policy: no other deterministic choice for that
    node scores higher by the same gains (checked by enumeration)."""
    m = dp.models.dectiger()
    p = dp.random_policy(m, 2, seed=3)
    g = dp.plan(m, p).engine.node_gains(p, reward_scale(m), 0)
    actions, successors, worth = g.best()
    Q, A, O, _ = g.future.shape
    for q in range(Q):
        scores = [g.reward[q, a] + sum(g.future[q, a, o, n[o]] for o in range(O))
                  for a in range(A) for n in np.ndindex(*(Q,) * O)]
        assert worth[q] == pytest.approx(max(scores), abs=1e-12)
        assert g.reward[q, actions[q]] + sum(g.future[q, actions[q], o, successors[q, o]] for o in range(O)) == \
            pytest.approx(max(scores), abs=1e-12)


def test_improving_a_run_is_never_worse_than_its_policy_or_the_rounding():
    m = dp.models.broadcast_channel()
    for seed in range(4):
        p = dp.random_policy(m, 3, seed=seed)
        v0 = dp.evaluate(m, p)
        context = Context(m, dp.Settings(nodes=3), seed, np.random.SeedSequence(seed))
        run = improve_run(context, RunResult(policy=p, value=v0, likelihood=reward_scale(m).likelihood(v0)))
        slack = GAIN_TOL * max(1.0, abs(v0))  # a rounding gaining less is not taken
        assert run.value >= v0 - 1e-12 and run.value >= dp.evaluate(m, round_policy(p)) - slack
        assert run.value == pytest.approx(dp.evaluate(m, run.policy), abs=1e-12)
        assert [h.value for h in run.history] == sorted(h.value for h in run.history)


def test_a_grown_controller_has_the_value_of_the_original_until_the_new_node_changes():
    m = dp.models.dectiger()
    c = dp.FSC.random(3, 3, 2, np.random.default_rng(1))
    other = dp.FSC.random(2, 3, 2, np.random.default_rng(2))
    for source in range(3):
        for observation in range(2):
            g = grown(c, source, observation)
            assert g.size == 4
            a, b = dp.JointPolicy([c, other]), dp.JointPolicy([g, other])
            assert dp.evaluate(m, b) == pytest.approx(dp.evaluate(m, a), abs=1e-10)
            assert reference_value(m, b) == pytest.approx(reference_value(m, a), abs=1e-10)
    policy = round_policy(dp.JointPolicy([c, other]))
    bigger, value, _ = Grower(m).grow(policy, dp.evaluate(m, policy), 0, max_nodes=5)
    assert value >= dp.evaluate(m, policy) and bigger.controllers[0].size in (3, 4)


def test_the_improve_algorithm_returns_at_least_em_and_says_what_ran():
    m = dp.models.dectiger()
    plain = dp.solve(m, nodes=3, restarts=2, seed=1, max_iter=200, algorithm="em")
    better = dp.solve(m, nodes=3, restarts=2, seed=1, max_iter=200, algorithm="improve")
    for a, b in zip(plain.runs, better.runs):
        assert b.value >= a.value - 1e-12
        assert b.value == pytest.approx(dp.evaluate(m, b.policy), abs=1e-12)
        assert {h.phase for h in b.history} <= {"em", "polish", "sweep"}
        L = [h.likelihood for h in b.history]
        assert all(y >= x - 1e-12 for x, y in zip(L, L[1:]))


def test_growth_begins_where_the_sweeps_stall_and_only_raises_the_value():
    """Meeting on a grid from 2 nodes: the improve restart with growth is the plain one (the same
    EM, rounding and sweeps, record for record) until its first growth, then rises, with at most
    2 nodes more per controller, to a value decpomdp evaluate repeats."""
    from decpomdp.planners import ImprovePlanner
    m = dp.models.get("meeting")
    settings = dp.Settings(nodes=2, max_iter=60)

    def run(planner):
        return planner(Context(m, settings, 0, np.random.SeedSequence(0), name="improve"))

    plain, grown_run = run(ImprovePlanner()), run(ImprovePlanner(grow=2))
    phases = [h.phase for h in grown_run.history]
    first = phases.index("grow")
    assert [(h.phase, h.value) for h in grown_run.history[:first]] == [(h.phase, h.value) for h in plain.history]
    assert grown_run.value > plain.value + 0.1
    assert all(2 <= c.size <= 4 for c in grown_run.policy.controllers) and max(
        c.size for c in grown_run.policy.controllers) > 2
    assert grown_run.value == pytest.approx(dp.evaluate(m, grown_run.policy), abs=1e-12)
    assert [h.value for h in grown_run.history[first:]] == sorted(h.value for h in grown_run.history[first:])
    with pytest.raises(ValueError, match="improve planner: grow must be an integer >= 0, got -1"):
        ImprovePlanner(grow=-1)


def test_every_pipeline_restart_with_untied_moore_controllers_grows():
    from decpomdp.planners import MealyPlanner, OpenLoopPlanner, LoopedTreesPlanner, TiedPlanner
    from decpomdp.solver.schedules import FALLBACK, GROWTH, SCHEDULE, SCHEDULE_MANY
    for planner in SCHEDULE + SCHEDULE_MANY + (FALLBACK,):
        if not isinstance(planner, (MealyPlanner, OpenLoopPlanner, LoopedTreesPlanner, TiedPlanner)):
            assert planner.grow == GROWTH, planner


@pytest.mark.slow
def test_the_time_limit_stops_the_solve_with_the_best_policy(tmp_path, capsys):
    out = tmp_path / "best.json"
    began = time.perf_counter()
    code = cli.main(["solve", "meeting:3", "--nodes", "3", "--restarts", "20", "--max-iter", "100000000",
                     "--tol", "-1", "--time-limit", "3", "--quiet", "--out", str(out)])
    seconds = time.perf_counter() - began
    assert code == 0 and 3 <= seconds < 8
    doc = json.loads(out.read_text())
    assert doc["runs"][-1]["stopped"] == "time_limit" and doc["interrupted"] is False
    m = dp.models.get("meeting:3")
    assert dp.evaluate(m, dp.JointPolicy.load(out)) == pytest.approx(doc["value"], abs=1e-9)
    capsys.readouterr()
    with pytest.raises(dp.SettingsError, match="time_limit must be > 0 seconds, got -1.0"):
        dp.solve(m, time_limit=-1)
