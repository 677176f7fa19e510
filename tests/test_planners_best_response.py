"""Best responses against brute force: every deterministic controller of an agent, with every
start node, evaluated by ``dp.evaluate`` (not by the engine the planner uses)."""

import itertools

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.planners import alternate, best_response, round_policy
from decpomdp.planners.best_response import response_count


def every_controller(size, n_actions, n_observations):
    """Every deterministic Moore FSC of ``size`` nodes, every start node included."""
    per_node = list(itertools.product(range(n_actions), itertools.product(range(size), repeat=n_observations)))
    for start in range(size):
        for choice in itertools.product(per_node, repeat=size):
            yield dp.FSC.deterministic([a for a, _ in choice], [list(s) for _, s in choice], n_actions, start)


def brute_force(model, policy, agent):
    """The best value agent ``agent`` reaches against the others, by evaluating every controller."""
    c, a = policy.controllers[agent], model.agents[agent]
    return max(dp.evaluate(model, policy.replace({id(c): other}))
               for other in every_controller(c.size, a.action.size, a.observation.size))


def one_node_changes(model, policy, agent):
    """Every policy that differs from ``policy`` in one node of the agent (its action and successors) or its start."""
    c, a = policy.controllers[agent], model.agents[agent]
    actions, successors = c.pi.argmax(axis=1), c.lam.argmax(axis=2)
    for q in range(c.size):
        for act in range(a.action.size):
            for succ in itertools.product(range(c.size), repeat=a.observation.size):
                acts, succs = actions.copy(), successors.copy()
                acts[q], succs[q] = act, succ
                yield policy.replace({id(c): dp.FSC.deterministic(acts, succs, a.action.size, int(c.nu.argmax()))})
    for start in range(c.size):
        yield policy.replace({id(c): dp.FSC.deterministic(actions, successors, a.action.size, start)})


CASES = [("dectiger", 2, 0), ("dectiger", 2, 1), ("dectiger:3", 1, 2), ("firefighting:2", 2, 1)]


@pytest.mark.parametrize("spec,nodes,agent", CASES)
def test_an_enumerated_best_response_is_the_brute_force_best(spec, nodes, agent):
    m = dp.models.get(spec)
    policy = round_policy(dp.random_policy(m, nodes, seed=3))
    a = m.agents[agent]
    assert response_count(nodes, a.action.size, a.observation.size) <= 2000  # enumerated, not greedy
    r = best_response(m, policy, agent)
    want = brute_force(m, policy, agent)
    assert r.exhaustive
    assert abs(r.value - want) < 1e-9
    assert abs(dp.evaluate(m, r.policy) - r.value) < 1e-9
    others = [i for i in range(m.n_agents) if i != agent]
    assert all(r.policy.controllers[i] is policy.controllers[i] for i in others)


@pytest.mark.parametrize("seed", [5, 6])  # 5: the gains' updates stall early; 6: it stops short of the best
def test_a_greedy_best_response_is_a_local_optimum_below_the_enumerated_one(seed):
    m = dp.models.dectiger()
    policy = round_policy(dp.random_policy(m, 2, seed=seed))
    start = dp.evaluate(m, policy)
    greedy = best_response(m, policy, 0, budget=100)  # one node's 12 choices, not all 144 controllers
    assert not greedy.exhaustive
    assert start - 1e-9 <= greedy.value <= brute_force(m, policy, 0) + 1e-9
    assert greedy.value > start + 1e-6  # it moved
    best_single = max(dp.evaluate(m, p) for p in one_node_changes(m, greedy.policy, 0))
    assert best_single <= greedy.value + 1e-9  # no one node's change helps any more


def test_alternating_best_responses_end_where_no_agent_can_improve_alone():
    m = dp.models.dectiger()
    policy = round_policy(dp.random_policy(m, 2, seed=6))
    p, v, rounds = alternate(m, policy)
    assert rounds >= 2 and v >= dp.evaluate(m, policy) - 1e-9
    assert abs(dp.evaluate(m, p) - v) < 1e-9
    for agent in range(2):
        assert brute_force(m, p, agent) <= v + 1e-9


def test_a_tied_controller_responds_for_every_agent_that_shares_it():
    m = dp.models.dectiger(3)
    shared = round_policy(dp.random_policy(m, 1, seed=0)).controllers[0]
    policy = dp.JointPolicy([shared] * 3)
    p, v, _ = alternate(m, policy)
    assert p.ties == [(0, 1, 2)]
    everyone = max(dp.evaluate(m, dp.JointPolicy([c] * 3)) for c in every_controller(1, 3, 2))
    assert abs(v - everyone) < 1e-9


def test_the_best_response_planner_is_never_below_em_s_restart():
    m = dp.models.dectiger()
    em = dp.solve(m, algorithm="em", nodes=2, restarts=2, max_iter=40, seed=1, bounds=False)
    br = dp.solve(m, algorithm="best-response", nodes=2, restarts=2, max_iter=40, seed=1, bounds=False)
    for a, b in zip(em.runs, br.runs):
        assert b.value >= a.value - 1e-9
        assert b.planner == "best-response"
    assert abs(dp.evaluate(m, br.policy) - br.value) < 1e-9
    assert {h.phase for h in br.runs[0].history} <= {"em", "polish", "response"}
    for agent in range(2):  # it stopped where no agent improves alone
        assert brute_force(m, br.policy, agent) <= br.value + 1e-9


def test_under_a_time_limit_em_leaves_the_responses_their_share():
    """Fire fighting's EM runs for a minute and more; with 4 s, EM stops at half of them and the
    responses and growth use the rest, within the limit."""
    from decpomdp.planners import Context
    from decpomdp.planners.best_response import BestResponsePlanner
    from decpomdp.runs import Clock

    m = dp.models.get("firefighting:3")
    planner = BestResponsePlanner(grow=1, em_share=0.5)
    context = Context(m, dp.Settings(nodes=2), 0, np.random.SeedSequence(0), clock=Clock.started(4.0))
    run = planner(context)
    em = [h for h in run.history if h.phase == "em"]
    assert em and em[-1].seconds < 2.5
    assert {h.phase for h in run.history} & {"response", "grow"}
    assert run.value > em[-1].value
    assert abs(run.value - dp.evaluate(m, run.policy)) < 1e-9
    assert context.clock.seconds() < 4.0 + 2.0


def test_a_share_of_the_time_leaves_the_rest_to_the_restarts_after_it():
    """With share 0.25 of 4 s the whole restart (EM's half of it, then the responses) ends near 1 s."""
    from decpomdp.planners import Context
    from decpomdp.planners.best_response import BestResponsePlanner
    from decpomdp.runs import Clock

    m = dp.models.get("firefighting:3")
    context = Context(m, dp.Settings(nodes=2), 0, np.random.SeedSequence(0), clock=Clock.started(4.0))
    run = BestResponsePlanner(grow=1, em_share=0.5, share=0.25)(context)
    em = [h for h in run.history if h.phase == "em"]
    assert em and em[-1].seconds < 0.5 + 0.5  # EM's half of the restart's second, one iteration late at most
    assert run.history[-1].seconds < 1.0 + 1.0 and context.clock.seconds() < 2.5
    assert not context.late() and run.stopped.value == "time_limit"  # its own share ended, not the solve's
    with pytest.raises(ValueError, match="share must be a number in \\(0, 1\\], got 0"):
        BestResponsePlanner(share=0)


def test_the_n_agent_pipeline_leaves_the_periodic_start_its_time_where_mbdp_is_cheap():
    """Fire fighting with 3 agents: restart 0 (EM's restart, responses) would take the whole limit;
    it takes half, and the MBDP periodic start of restart 1 runs in the other half."""
    from decpomdp.solver.schedules import FIRST_SHARE, Pipeline
    m = dp.models.get("firefighting:3")
    assert Pipeline().planner_for(m, dp.Settings(), 0)[1].share == FIRST_SHARE
    # no cheap MBDP search and no smaller member of a family to transfer from: restart 0 takes it all
    assert Pipeline().planner_for(dp.models.get("sensors-20D"), dp.Settings(), 0)[1].share == 1.0
    r = dp.solve(m, nodes=2, time_limit=6.0, episodes=0)
    planners = [run.planner for run in r.runs]
    assert planners[:2] == ["best-response", "periodic"], planners
    assert r.runs[0].history[-1].seconds < FIRST_SHARE * 6.0 + 1.5
    assert r.value >= r.runs[1].value
