"""The pipeline schedule and its planners: starts, reported values, time limit, Mealy drawings."""

import itertools
import json
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import decpomdp as dp
from builders import CtrlC, random_flat_model as random_model
from decpomdp import cli
from decpomdp.controllers import FSC, Mealy
from decpomdp.draw import draw_policy, policy_dot
from decpomdp.controllers import JointPolicy
from decpomdp.inference import reference_value
from decpomdp.planners import Context, best_open_loop, grow_run
from decpomdp.planners import open_loop as open_loop_module
from decpomdp.planners import periodic as periodic_module
from decpomdp.planners.mbdp import mbdp_search
from decpomdp.runs import RunResult
from decpomdp.solver import Settings
from decpomdp.solver import schedules as pipeline
from decpomdp.solver.restarts import restart_seed, run_restart



def test_the_schedule_takes_turns(problems):
    m = dp.models.dectiger()
    schedule = pipeline.Pipeline()
    kinds = [schedule.planner_for(m, Settings(algorithm="pipeline"), k)[0] for k in range(9)]
    assert kinds == ["improve", "periodic", "mealy", "periodic", "periodic", "open-loop", "periodic", "periodic",
                     "improve"]
    assert [p.layers for p in pipeline.SCHEDULE if isinstance(p, dp.planners.PeriodicPlanner)] == [3, 5, 3, 4, 3]
    # Above two agents restart 0 is EM's followed by best responses and growth; restarts 2 and 4 tie the
    # controllers of interchangeable agents where there are some, and are best responses elsewhere.
    # Restart 6 transfers a solution of a smaller member of the model's family where there is one.
    many = [schedule.planner_for(dp.models.get("dectiger:3"), Settings(), k)[0] for k in range(7)]
    assert many == ["best-response", "periodic", "tied", "point-periodic", "looped-trees", "mealy", "transfer"]
    fire = [schedule.planner_for(dp.models.get("firefighting:3"), Settings(), k)[0] for k in range(6)]
    assert fire == ["best-response", "periodic", "best-response", "point-periodic", "best-response", "mealy"]
    # Restart 3 is of period 2 (restart 1's is 3), from as many MBDP rounds as restart 1's.
    assert schedule.planner_for(dp.models.get("firefighting:3"), Settings(), 3)[1] == dp.planners.PointPeriodicPlanner(
        2, 0, grow=pipeline.GROWTH, start_rounds=dp.planners.periodic.PERIODIC_ROUNDS)
    assert schedule.planner_for(dp.models.get("firefighting:3"), Settings(), 0)[1].grow == pipeline.GROWTH
    # A 1-node Mealy controller on Mars is 256 x 9^2 interface entries: not cheap, a periodic start instead,
    # and EM on that (20 nodes) is not cheap either: its MBDP start improved by point-based backups.
    mars = dp.load(problems / "Mars.dpomdp", discount=0.9)
    fallback = pipeline.FALLBACK
    assert schedule.planner_for(mars, Settings(), 2)[1] == dp.planners.PointPeriodicPlanner(
        fallback.layers, fallback.extra, grow=fallback.grow, start_rounds=dp.planners.periodic.PERIODIC_ROUNDS)
    # On Mars every periodic start of the first round is point-based; on Dec-Tiger (2 states) none is.
    assert [schedule.planner_for(mars, Settings(), k)[0] for k in range(8)] == [
        "improve", "point-periodic", "point-periodic", "point-periodic", "point-periodic", "open-loop",
        "point-periodic", "point-periodic"]
    # In every round: the MBDP start is drawn from the restart's seed (a random start instead, as
    # where EM is cheap, would be far below it).
    assert schedule.planner_for(mars, Settings(), 12)[1] == schedule.planner_for(mars, Settings(), 4)[1]
    assert schedule.planner_for(dp.models.dectiger(), Settings(), 12)[1].start == "random"


@pytest.mark.slow
def test_dectiger_restart_1_passes_13_and_reports_the_exact_value():
    m = dp.models.dectiger().with_discount(0.9)
    s = Settings(algorithm="pipeline", max_iter=300)
    r = run_restart(m, 1, None, s)
    assert r.value == pytest.approx(13.4486, abs=1e-3)  # always listening: -20; Peri: 13.45
    assert abs(r.value - dp.evaluate(m, r.policy)) <= 1e-9
    assert abs(r.value - reference_value(m, r.policy)) <= 1e-9
    assert r.history[0].phase == "mbdp" and [h.iteration for h in r.history] == list(range(len(r.history)))
    assert {h.phase for h in r.history} <= {"mbdp", "em", "polish", "sweep"}


def test_restart_2_is_recycling_s_one_node_mealy_controller():
    m = dp.models.get("recycling").with_discount(0.9)
    s = Settings(algorithm="pipeline", max_iter=500, restarts=11)
    values = [run_restart(m, k, None, s) for k in (2, 10)]  # both Mealy restarts
    assert all(isinstance(c, Mealy) and c.size == 1 for r in values for c in r.policy.controllers)
    assert max(r.value for r in values) == pytest.approx(31.929, abs=1e-3)


@pytest.mark.slow
def test_an_mbdp_controller_kept_as_it_is_reports_evaluate_s_value(monkeypatch):
    monkeypatch.setattr(periodic_module, "CHEAP", 0)  # no EM: the MBDP controller is the result
    for spec in ("broadcast", "meeting", "dectiger:3"):
        m = dp.models.get(spec).with_discount(0.9)
        r = run_restart(m, 1, None, Settings(algorithm="pipeline"))
        assert r.stopped == "finished" and [h.phase for h in r.history] == ["mbdp"] and r.state is None
        assert abs(r.value - dp.evaluate(m, r.policy)) <= 1e-9, spec


@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_agents=st.integers(2, 3), layers=st.integers(1, 3),
       width=st.integers(1, 2))
def test_mbdp_values_equal_the_brute_force_value_of_the_plain_fsc(seed, n_agents, layers, width):
    """The value the pipeline reports for an MBDP controller is the periodic evaluation; it equals
    the brute-force reference of the same controller as a plain Moore FSC."""
    m = random_model(np.random.default_rng(seed), n_agents)
    r = mbdp_search(m, layers, width, seed=seed, rounds=1)
    plain = dp.JointPolicy([FSC(c.nu, c.pi, c.lam) for c in r.policy.controllers])
    assert r.value == pytest.approx(reference_value(m, plain), abs=1e-9)


def test_open_loop_is_the_best_one_node_policy_by_enumeration():
    m = dp.models.get("dectiger:3").with_discount(0.9)
    policy, value = best_open_loop(m)
    A = [a.action.size for a in m.agents]
    best = max(reference_value(m, dp.JointPolicy([FSC.deterministic([a], [[0, 0]], n) for a, n in zip(j, A)]))
               for j in itertools.product(*(range(n) for n in A)))
    assert value == pytest.approx(best, abs=1e-9)
    assert value == pytest.approx(reference_value(m, policy), abs=1e-9)


def test_open_loop_by_coordinate_ascent_beyond_the_enumeration(monkeypatch):
    monkeypatch.setattr(open_loop_module, "OPEN_LOOP_ENUMERATION", 1)
    m = dp.models.dectiger()
    policy, value = best_open_loop(m)
    assert [c.size for c in policy.controllers] == [1, 1]
    assert value == pytest.approx(-20.0, abs=1e-9)  # always listen is the best one-node policy


@pytest.mark.slow
def test_pipeline_solve_beats_em_from_the_same_seed_on_dectiger():
    m = dp.models.dectiger()
    em = dp.solve(m, algorithm="em", restarts=3, seed=0, max_iter=300, discount=0.9)
    pipe = dp.solve(m, algorithm="pipeline", restarts=3, seed=0, max_iter=300, discount=0.9)
    assert pipe.value >= 13.0 > em.value
    assert len(pipe.runs) == 3 and [r.restart for r in pipe.runs] == [0, 1, 2]


@pytest.mark.slow
def test_cli_pipeline_value_equals_evaluate_of_its_file(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert cli.main(["solve", "broadcast", "--discount", "0.9", "--algorithm", "pipeline", "--restarts", "3",
                     "--max-iter", "300", "--out", str(out), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["value"] >= 9.25  # broadcast's best known 9.271; plain EM 9.100
    capsys.readouterr()
    assert cli.main(["evaluate", "broadcast", str(out), "--discount", "0.9"]) == 0
    printed = capsys.readouterr().out
    value = float(printed.split()[-1]) if printed.split()[-1][0].isdigit() else None
    exact = dp.evaluate(dp.models.get("broadcast").with_discount(0.9), JointPolicy.load(out))
    assert abs(doc["value"] - exact) <= 1e-9
    if value is not None:
        assert abs(value - doc["value"]) <= 1e-6 * max(1, abs(value))


@pytest.mark.slow
def test_the_time_limit_stops_the_pipeline_with_the_best_policy_written(tmp_path):
    out = tmp_path / "p.json"
    t = time.perf_counter()
    assert cli.main(["solve", "recycling", "--discount", "0.9", "--algorithm", "pipeline", "--restarts", "10000",
                     "--time-limit", "4", "--out", str(out), "--quiet"]) == 0
    wall = time.perf_counter() - t
    assert wall < 4 + 6
    doc = json.loads(out.read_text())
    m = dp.models.get("recycling").with_discount(0.9)
    assert abs(doc["value"] - dp.evaluate(m, JointPolicy.load(out))) <= 1e-9
    assert doc["value"] >= max(r["value"] for r in doc["restarts"]) - 1e-12
    assert len(doc["restarts"]) < 10000


def test_old_settings_files_load_as_em():
    doc = Settings(algorithm="pipeline").to_dict()
    assert Settings.from_dict(doc).algorithm == "pipeline"
    del doc["algorithm"]
    assert Settings.from_dict(doc).algorithm == "em"


# -- drawing Mealy controllers --------------------------------------------------------------
def test_policy_dot_labels_a_mealy_edge_with_its_observation_and_action():
    m = dp.models.dectiger()
    # Listen first; after hearing left open right, after hearing right open left; one node.
    c = Mealy.deterministic([[2, 1, 0]], [[0, 0, 0]], n_actions=3)
    text = policy_dot(dp.JointPolicy([c, c]), m)
    labels = [m.agents[0].observation.labels[o] for o in range(2)]
    actions = list(m.agents[0].action.labels)
    # Probabilities of 1 are not printed; the three rows (2 observations and the start) move to
    # the one node, so each agent has one edge listing them.
    assert f'first {actions[0]}' in text and f"first {actions[0]} 1" not in text
    assert (f'label="{labels[0]} / {actions[2]}, {labels[1]} / {actions[1]}, start / {actions[0]}"') in text
    assert text.count("->") == 2


@pytest.mark.slow
def test_draw_policy_draws_mealy_and_refuses_other_controllers(tmp_path):
    m = dp.models.get("recycling")
    fig = draw_policy(dp.random_policy(m, 2, seed=0, kind="mealy"), tmp_path / "m.png", model=m)
    assert len(fig.axes) == 2 and (tmp_path / "m.png").stat().st_size > 1000

    class Other:
        size = 1

    with pytest.raises(TypeError, match="agent 0: cannot draw a Other controller"):
        policy_dot(type("P", (), {"controllers": [Other()]})(), None)


def test_restart_0_is_em_s_restart_0_with_sweeps_so_one_restart_never_ends_below_em():
    m = dp.models.recycling_robots()
    em = dp.solve(m, nodes=2, restarts=1, seed=0, algorithm="em")
    pipe = dp.solve(m, nodes=2, restarts=1, seed=0)  # the default: the pipeline
    assert Settings().algorithm == "pipeline"
    assert pipe.value >= em.value - 1e-12 and round(em.value, 3) == 31.496


@pytest.mark.slow
def test_the_pipeline_resumes_and_runs_on_workers_to_the_sequential_result(tmp_path):
    m = dp.models.dectiger()
    fields = dict(nodes=2, restarts=3, seed=0, max_iter=60)
    reference = dp.solve(m, **fields)
    path = tmp_path / "ck.json"

    first = dp.solve(m, **fields, callback=CtrlC(1, 3), checkpoint=path)
    assert first.interrupted
    again = dp.solver.resume(m, path)
    assert [r.value for r in again.runs] == [r.value for r in reference.runs]
    assert [len(r.history) for r in again.runs] == [len(r.history) for r in reference.runs]
    there = dp.solve(m, **fields, workers=2)
    assert [r.value for r in there.runs] == [r.value for r in reference.runs]
    assert reference.value > dp.solve(m, **fields, algorithm="em").value + 10  # EM: -20, always listening


@pytest.mark.slow
@pytest.mark.parametrize("name,cap", [("meeting", 3), ("recycling", 2), ("meeting", (2, 1))])
def test_growth_adds_nodes_up_to_the_cap_only_where_the_exact_value_rises(name, cap):
    m = dp.models.get(name).with_discount(0.9)
    s = Settings(nodes=cap)
    p, v = best_open_loop(m)
    start = RunResult(policy=p, value=v, likelihood=dp.inference.reward_scale(m).likelihood(v))
    start.history.append(dp.runs.Record(0, start.likelihood, v, 0.0, 0, 0, "open-loop"))
    r = grow_run(Context(m, s, 0, np.random.SeedSequence(0)), start)
    caps = [cap] * 2 if isinstance(cap, int) else list(cap)
    sizes = [c.size for c in r.policy.controllers]
    assert all(1 <= n <= c for n, c in zip(sizes, caps)) and sum(sizes) > 2
    values = [h.value for h in r.history]
    assert values == sorted(values) and values[-1] > v + 1e-6  # every accepted change raised the value
    assert {h.phase for h in r.history[1:]} <= {"grow", "sweep"} and r.history[1].phase == "grow"
    assert r.value == pytest.approx(dp.evaluate(m, r.policy), abs=1e-9)
    assert r.value == pytest.approx(reference_value(m, r.policy), abs=1e-9)


@pytest.mark.slow
def test_a_cut_outside_em_keeps_the_best_policy_its_records_reached(tmp_path):
    """Ctrl-C at a sweep record (outside EM's own handler): the restart returns the best policy
    reported so far, with `decpomdp evaluate`'s value, and a resume reruns it to the full result."""
    m = dp.models.dectiger()
    fields = dict(nodes=2, restarts=2, seed=0, max_iter=60)
    full = dp.solve(m, **fields)
    phases = [h.phase for h in full.runs[0].history]
    assert "sweep" in phases or "polish" in phases
    seen = []

    def ctrl_c_at_a_sweep(k, record, policy):
        seen.append((k, record.value))
        if record.phase in ("polish", "sweep"):
            raise KeyboardInterrupt

    path = tmp_path / "ck.json"
    cut = dp.solve(m, **fields, callback=ctrl_c_at_a_sweep, checkpoint=path)
    assert cut.interrupted and cut.runs[0].stopped == "interrupted"
    assert cut.value == pytest.approx(max(v for k, v in seen if k == 0), abs=1e-9)
    assert cut.value == pytest.approx(dp.evaluate(m, cut.policy), abs=1e-12)
    again = dp.solver.resume(m, path)
    assert [r.value for r in again.runs] == [r.value for r in full.runs]


def test_the_result_file_reports_the_sizes_reached(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert cli.main(["solve", "dectiger", "--nodes", "2", "--restarts", "2", "--max-iter", "100", "--out", str(out),
                     "--quiet"]) == 0
    doc = json.loads(out.read_text())
    policy = dp.JointPolicy.load(out)
    assert doc["sizes"] == [c.size for c in policy.controllers] and doc["nodes"] == 2
    assert [r["sizes"] for r in doc["restarts"]][0] == [2, 2]  # restart 0: EM's, 2 nodes
    assert doc["restarts"][1]["sizes"][0] % 2 == 0 and doc["restarts"][1]["sizes"][0] > 2  # periodic 3 x 2


@pytest.mark.slow
def test_a_time_limit_without_restarts_restarts_until_the_time_is_up(tmp_path, capsys):
    from decpomdp.solver.settings import TIME_LIMIT_RESTARTS
    m = dp.models.dectiger()
    # Short EM restarts (about 60 ms each here), so that even a loaded
    # machine fits several times the default 10 in the limit.
    r = dp.solve(m, nodes=2, max_iter=5, time_limit=2, algorithm="em")
    assert len(r.runs) > 10  # more than the default 10 restarts
    out = tmp_path / "r.json"
    t0 = time.perf_counter()
    assert cli.main(["solve", "dectiger", "--nodes", "2", "--max-iter", "5", "--algorithm", "em", "--time-limit", "2",
                     "--out", str(out), "--quiet"]) == 0
    assert time.perf_counter() - t0 < 8
    doc = json.loads(out.read_text())
    assert len(doc["restarts"]) > 10 and TIME_LIMIT_RESTARTS > len(doc["restarts"])
    assert doc["value"] == pytest.approx(dp.evaluate(m, dp.JointPolicy.load(out)), abs=1e-9)


def test_the_periodic_start_keeps_the_mbdp_controller_when_em_from_it_ends_lower(monkeypatch):
    """Forced: EM from the MBDP start ends below the MBDP controller.  The restart's result is then
    the MBDP controller itself, reported with decpomdp evaluate's value (the search's own, to its
    tolerance), and its history still shows the EM that ran."""
    m = dp.models.dectiger().with_discount(0.9)
    worse = dp.JointPolicy([FSC.deterministic([1], [[0, 0]], 3)] * 2)  # both open the left door blindly
    worse_value = dp.evaluate(m, worse)
    scale = dp.inference.reward_scale(m)

    def em_ending_lower(context, start):
        record = dp.runs.Record(0, scale.likelihood(worse_value), worse_value, 0.0, 1, 0)
        context.report(record, worse)
        return RunResult(policy=worse, value=worse_value, likelihood=record.likelihood, history=[record],
                         stopped="max_iter")

    monkeypatch.setattr(periodic_module, "em_run", em_ending_lower)
    monkeypatch.setattr(periodic_module, "improve_run", lambda context, run, grow=0: run)
    r = run_restart(m, 1, None, Settings())  # the pipeline's restart 1: periodic 3 x 3
    search = mbdp_search(m, 3, 3, seed=np.random.default_rng(dp.solver.restart_seed(0, 1)), rounds=4)
    assert search.value > worse_value + 1
    assert r.planner == "periodic" and [h.phase for h in r.history] == ["mbdp", "em"]
    assert r.value == search.value == pytest.approx(dp.evaluate(m, r.policy), abs=1e-9)
    assert r.value == pytest.approx(reference_value(m, r.policy), abs=1e-9)
    assert all(np.array_equal(a.lam, b.lam) for a, b in zip(r.policy.controllers, search.policy.controllers))


def test_a_periodic_restart_cut_inside_its_em_keeps_the_better_of_its_start_and_em_so_far():
    """Ctrl-C at the first EM record after the MBDP start: EM from the smoothed start begins below
    the start's value, so the restart's result is the MBDP controller, with evaluate's value."""
    m = dp.models.dectiger().with_discount(0.9)
    seen = []

    def ctrl_c_in_em(record, policy):
        seen.append(record)
        if record.phase == "em":
            raise KeyboardInterrupt

    r = run_restart(m, 1, None, Settings(max_iter=300), callback=ctrl_c_in_em)
    assert [h.phase for h in seen] == ["mbdp", "em"] and seen[1].value < seen[0].value
    assert r.interrupted and r.stopped == "interrupted" and r.state is not None  # a resume continues EM
    assert r.value == seen[0].value == pytest.approx(dp.evaluate(m, r.policy), abs=1e-9)
@pytest.mark.slow
def test_no_restart_of_a_later_round_repeats_the_first_round():
    """With more than 8 restarts, restart k + 8 starts from restart k + 8's own seed: never the same
    start (and so the same run) as restart k, whatever the planner of that slot."""
    m, s = dp.models.dectiger(), Settings(nodes=3, restarts=18, max_iter=3, seed=0)
    for k in range(8):
        first, later = run_restart(m, k, None, s), run_restart(m, k + 8, None, s)
        assert first.seed != later.seed
        assert first.history[0].likelihood != later.history[0].likelihood, (k, first.planner, later.planner)
    # The first round is the schedule as it was: the MBDP periodic starts and the open-loop start.
    assert [pipeline.Pipeline().planner_for(m, s, k)[1] for k in range(8)] == list(pipeline.SCHEDULE)


@pytest.mark.slow
def test_a_two_agent_periodic_start_too_large_for_em_is_improved_point_based_never_below_mbdp():
    """meeting:3, restart 1 (3 layers x 3 nodes, 81 x 9^2 interface entries: EM not cheap): the
    pipeline's point-based start from the same MBDP controller as the periodic planner's."""
    m = dp.models.get("meeting:3").with_discount(0.9)
    point = run_restart(m, 1, None, Settings(algorithm="pipeline"))
    mbdp = run_restart(m, 1, None, Settings(algorithm="periodic"))
    assert (point.planner, mbdp.planner) == ("point-periodic", "periodic")
    assert point.value > mbdp.value + 0.1  # 4.51 against 3.65
    assert abs(point.value - dp.evaluate(m, point.policy)) <= 1e-9
    # The point-based search from the periodic planner's own MBDP controller (its seed, width, rounds).
    search = dp.planners.point_periodic_search(m, 3, 3, seed=np.random.default_rng(restart_seed(Settings().seed, 1)),
                                               start_rounds=dp.planners.periodic.PERIODIC_ROUNDS)
    assert search.start_value == pytest.approx(mbdp.value, abs=1e-9)
    assert point.value == pytest.approx(search.value, abs=1e-9)
