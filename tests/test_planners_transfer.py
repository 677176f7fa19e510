"""The transfer planner: built-in families, casts of a smaller model's controllers by position,
and the planner behind the solver's protocol."""

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.models import BUILTINS, family_member, family_of
from decpomdp.planners import Context, PlannerError, TransferPlanner, agent_maps, transferred
from decpomdp.planners.periodic import interface_entries, mbdp_fits
from decpomdp.planners.transfer import SOURCE_ENTRIES, best_cast, source_agents
from decpomdp.solver import Settings
from decpomdp.solver import schedules
from decpomdp.solver.restarts import restart_seed, run_round


@pytest.mark.parametrize("n, k", [(n, k) for n in range(1, 12) for k in range(1, n + 1)])
def test_every_cast_keeps_the_ends_and_the_order(n, k):
    maps = agent_maps(n, k)
    assert maps and len(set(maps)) == len(maps)
    for m in maps:
        assert len(m) == n and m[0] == 0 and m[-1] == (k - 1 if n > 1 else 0)
        assert all(a <= b for a, b in zip(m, m[1:])) and set(m) <= set(range(k))


def test_the_casts_of_ten_agents_from_four_by_hand():
    maps = agent_maps(10, 4)
    assert maps[0] == (0, 1, 1, 1, 1, 2, 2, 2, 2, 3)  # the middle stretched: inner agents in two blocks of 4
    assert maps[1] == (0, 0, 0, 1, 1, 2, 2, 2, 3, 3)  # floor(4 j / 10)
    assert maps[2:] == [(0,) + (s,) * 8 + (3,) for s in (1, 2)]
    assert agent_maps(4, 4)[0] == (0, 1, 2, 3)  # the same number of agents: the identity first
    with pytest.raises(ValueError, match="source's agents must be in 1..3"):
        agent_maps(3, 4)


@pytest.mark.slow
def test_a_cast_runs_untied_copies_of_the_source_controllers():
    src, big = dp.models.get("firefighting:3"), dp.models.get("firefighting:4")
    policy = dp.random_policy(src, 2, seed=3)
    cast = transferred(policy, (0, 1, 1, 2))
    by_hand = dp.JointPolicy([policy.controllers[i] for i in (0, 1, 1, 2)])  # tied: the same object twice
    assert dp.evaluate(big, cast) == pytest.approx(dp.evaluate(big, by_hand), abs=1e-10)
    assert cast.controllers[1] is not cast.controllers[2] and len(cast.distinct()) == 4
    np.testing.assert_array_equal(cast.controllers[2].lam, policy.controllers[1].lam)


def test_the_best_cast_is_the_best_of_the_maps_by_enumeration():
    src, big = dp.models.get("recycling-team:3"), dp.models.get("recycling-team:5")
    policy = dp.random_policy(src, 2, seed=1)
    assert agent_maps(5, 3) == [(0, 1, 1, 1, 2), (0, 0, 1, 1, 2)]
    values = {m: dp.evaluate(big, transferred(policy, m)) for m in agent_maps(5, 3)}
    joint, value, m = best_cast(big, src, policy, lambda p: dp.evaluate(big, p))
    assert value == pytest.approx(max(values.values()), abs=1e-12) and values[m] == pytest.approx(value, abs=1e-12)
    assert dp.evaluate(big, joint) == pytest.approx(value, abs=1e-12)
    assert best_cast(big, dp.models.dectiger(), dp.random_policy(dp.models.dectiger(), 1, seed=0),
                     lambda p: 0.0) is None  # no agent of Dec-Tiger has the robots' alphabets


def test_families_are_recognised_and_others_are_not(tmp_path):
    for spec, name in [("firefighting:10", "firefighting"), ("recycling-team:4", "recycling-team"),
                       ("dectiger:3", "dectiger"), ("sensors-chain:5", "sensors-chain")]:
        assert family_of(dp.models.get(spec)).name == name
    for spec in ["broadcast", "recycling", "sensors-5P", "random-coupled:3", "sensors-random:6"]:
        assert family_of(dp.models.get(spec)) is None
    # a member written to a file and read back is still one; the same tables under another name are not
    tiger = dp.models.get("dectiger:3")
    path = tmp_path / "tiger3.dpomdp"
    dp.save(tiger, path)
    assert family_of(dp.load(path)).name == "dectiger"
    renamed = dp.DecPOMDP(tiger.agents, tiger.states, tiger.initial, tiger.transitions, tiger.observations,
                          tiger.rewards, tiger.discount, name="my-tiger")
    assert family_of(renamed) is None and dp.evaluate(renamed, dp.random_policy(renamed, 1, seed=0)) == \
        pytest.approx(dp.evaluate(tiger, dp.random_policy(tiger, 1, seed=0)))
    # every member of a family is named after it (what family_of looks at first)
    for entry in BUILTINS.values():
        if entry.family:
            assert all(entry(k).name.startswith(entry.name) for k in range(max(entry.minimum, 1), 6))


def test_a_family_member_comes_at_the_model_s_discount():
    m = dp.models.get("firefighting:6").with_discount(0.75)
    assert family_of(m).name == "firefighting"
    small = family_member(m, 3)
    assert small.n_agents == 3 and small.discount == 0.75 and small.name == dp.models.get("firefighting:3").name
    assert family_member(dp.models.get("recycling-team:4"), 1) is None  # below the family's smallest (2)


def test_the_source_is_the_largest_member_whose_solve_is_cheap():
    m = dp.models.get("firefighting:10")
    k = source_agents(m, lambda j: family_member(m, j))
    cheap = [j for j in range(1, 10) if mbdp_fits(family_member(m, j))
             and interface_entries(family_member(m, j), [3] * j) <= SOURCE_ENTRIES]
    assert k == max(cheap) == 4  # firefighting:5 at width 3 has 177,147 interface entries
    assert source_agents(dp.models.get("recycling-team:3"), lambda j: family_member(dp.models.get("recycling-team:3"), j)) == 2
    assert source_agents(m, lambda j: None) is None


def test_the_planner_refuses_models_without_a_source_by_name():
    with pytest.raises(PlannerError, match="sensors-5P has no smaller member of a built-in family"):
        TransferPlanner().source_model(dp.models.get("sensors-5P"))
    with pytest.raises(PlannerError, match="no smaller member of a built-in family with 3 agents"):
        TransferPlanner(agents=3).source_model(dp.models.get("firefighting:3"))
    for bad, match in [(dict(share=0.0), "share must be a number in"), (dict(share=1.0), "share must be"),
                       (dict(agents=0), "agents must be a positive integer"), (dict(grow=-1), "grow must be"),
                       (dict(source="firefighting:2", agents=2), "not both")]:
        with pytest.raises(ValueError, match=match):
            TransferPlanner(**bad)


def test_the_source_round_is_the_solve_of_the_same_settings():
    # run_round is the planners' way to the solver (they sit below it): the best of the same
    # restarts as dp.solve's, without bounds or estimate.
    m = dp.models.dectiger()
    s = Settings(nodes=2, restarts=3, max_iter=10, seed=4, discount=0.9, bounds=False, episodes=0)
    run, solved = run_round(m, s), dp.solve(m, s)
    assert run.value == pytest.approx(solved.value, abs=1e-12) and run.restart == solved.runs.index(
        max(solved.runs, key=lambda r: r.value))


def test_the_planner_needs_a_solve_s_context():
    ctx = Context(dp.models.dectiger(3), Settings(nodes=2), 0, np.random.SeedSequence(0))
    with pytest.raises(PlannerError, match="runs inside a solve"):
        TransferPlanner()(ctx)


@pytest.mark.slow
def test_a_source_whose_agents_do_not_fit_fails_the_restart_by_name():
    with pytest.raises(PlannerError, match="no agent of dectiger has the actions and observations"):
        dp.register_planner("transfer-from-tiger", TransferPlanner(source="dectiger"))
        try:
            dp.solve(dp.models.get("recycling-team:3"), algorithm="transfer-from-tiger", restarts=1, max_iter=5)
        finally:
            dp.planners.unregister_planner("transfer-from-tiger")


@pytest.mark.slow
def test_the_planner_starts_from_the_best_cast_and_reports_evaluate_s_value():
    m = dp.models.get("recycling-team:3")
    r = dp.solve(m, algorithm="transfer", nodes=2, restarts=1, max_iter=40, seed=2)
    run = r.runs[0]
    assert run.planner == "transfer" and run.history[0].phase == "transfer"
    assert {h.phase for h in run.history} <= {"transfer", "polish", "response", "grow"}
    assert r.value == pytest.approx(dp.evaluate(m, r.policy), abs=1e-9)
    assert r.value >= run.history[0].value - 1e-9
    # the start is the best cast of the source's solution, which the same settings reproduce
    src = family_member(m, 2)
    seed = int(restart_seed(2, 0).generate_state(1)[0])
    inner = Settings(nodes=2, restarts=1, max_iter=40, seed=seed, bounds=False, episodes=0, discount=m.discount)
    solved = dp.solve(src, inner)
    _, value, _ = best_cast(m, src, solved.policy, lambda p: dp.evaluate(m, p))
    assert run.history[0].value == pytest.approx(value, abs=1e-9)


def test_the_pipeline_runs_transfer_where_a_family_has_a_smaller_member():
    schedule = schedules.Pipeline()
    s = Settings()

    def names(spec, n=8):
        return [schedule.planner_for(dp.models.get(spec), s, k)[0] for k in range(n)]

    # cheap MBDP search: restart 6 (the second best-response) is transfer
    assert names("firefighting:4")[1] == "periodic" and names("firefighting:4")[6] == "transfer"
    # MBDP not cheap: transfer takes restart 1, the periodic start restart 6; restart 0 leaves it half the time
    ten = names("firefighting:10")
    assert ten[1] == "transfer" and ten[6] == "periodic"
    assert schedule.planner_for(dp.models.get("firefighting:10"), s, 0)[1].share == schedules.FIRST_SHARE
    # no family: as before
    assert names("sensors-5P")[6] == "best-response" and "transfer" not in names("sensors-5P")
    assert "transfer" not in names("dectiger", 8)  # two agents: the two-agent schedule
