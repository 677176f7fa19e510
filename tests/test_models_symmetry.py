"""Interchangeable agents: detection on symmetric and asymmetric models, against the definition
(a swap of two agents that is a symmetry leaves every policy's value unchanged once the policy's
controllers are swapped too), and the tied planner that uses them."""

import itertools
import json

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.cli import main
from decpomdp.dbn import Factor, Variable
from decpomdp.models import DecPOMDP, interchangeable_agents, is_symmetric, swap_is_symmetry
from decpomdp.planners.em_starts import shared_classes, tie


def parts(m):
    return dict(agents=m.agents, states=m.states, initial=m.initial, transitions=m.transitions,
                observations=m.observations, rewards=m.rewards, discount=m.discount)


def hearing_worse(m, agent: int, accuracy: float = 0.7):
    """``m`` (Dec-Tiger) with ``agent`` hearing correctly with ``accuracy`` while all listen."""
    p = parts(m)
    obs = list(p["observations"])
    f = obs[agent]
    data = f.data.copy()
    listen = (0,) * m.n_agents
    data[listen] = [[accuracy, 1 - accuracy], [1 - accuracy, accuracy]]
    obs[agent] = Factor(data, f.inds, children=f.children, name=f.name)
    p["observations"] = obs
    return DecPOMDP(**p, name=f"{m.name}-deaf-{agent}")


def swapped(policy, i, j):
    controllers = list(policy.controllers)
    controllers[i], controllers[j] = controllers[j], controllers[i]
    return dp.JointPolicy(controllers)


def values_unchanged_by_swap(m, i, j, seeds=range(4)) -> bool:
    """The definition: every (random) policy and its swapped twin have the same value."""
    for seed in seeds:
        pol = dp.random_policy(m, [1 + (k + seed) % 3 for k in range(m.n_agents)], seed=seed)
        try:
            twin = dp.evaluate(m, swapped(pol, i, j))
        except dp.PolicyError:  # the agents differ in their actions or observations: no swap at all
            return False
        if abs(dp.evaluate(m, pol) - twin) > 1e-9:
            return False
    return True


@pytest.mark.parametrize("n", [2, 3, 4])
def test_dectiger_agents_are_all_interchangeable(n):
    m = dp.models.dectiger(n)
    assert interchangeable_agents(m) == [tuple(range(n))] and is_symmetric(m)
    for i, j in itertools.combinations(range(n), 2):
        assert values_unchanged_by_swap(m, i, j)


def test_an_agent_that_hears_worse_is_its_own_class():
    m = hearing_worse(dp.models.dectiger(3), 2)
    assert interchangeable_agents(m) == [(0, 1), (2,)] and not is_symmetric(m)
    assert swap_is_symmetry(m, 0, 1) and not swap_is_symmetry(m, 0, 2)
    assert values_unchanged_by_swap(m, 0, 1)
    assert not values_unchanged_by_swap(m, 0, 2)  # the swap the detection refuses changes values


@pytest.mark.parametrize("spec", ["firefighting:3", "recycling-team:3", "sensors-chain:4", "meeting"])
def test_agents_at_different_places_are_not_interchangeable_by_their_variables_alone(spec):
    m = dp.models.get(spec)
    assert interchangeable_agents(m) == [(i,) for i in range(m.n_agents)]
    assert not values_unchanged_by_swap(m, 0, 1)


def test_agents_with_other_action_labels_are_not_interchangeable():
    m = dp.models.dectiger()
    renamed = dp.Agent(m.agents[1].name, Variable(m.agents[1].action.name, ["stay", "left", "right"]),
                       m.agents[1].observation)
    p = parts(m)
    p["agents"] = [m.agents[0], renamed]
    assert interchangeable_agents(DecPOMDP(**p)) == [(0,), (1,)]


def test_shared_classes_split_where_the_sizes_asked_differ():
    m = dp.models.dectiger(3)
    assert shared_classes(m, 2) == [(0, 1, 2)]
    assert shared_classes(m, (2, 3, 2)) == [(0, 2), (1,)]


def test_tie_and_ties():
    m = dp.models.dectiger(3)
    pol = dp.random_policy(m, 2, seed=0)
    assert pol.ties == [(0,), (1,), (2,)]
    tied = tie(pol, [(0, 1, 2)])
    assert tied.ties == [(0, 1, 2)] and all(c is tied.controllers[0] for c in tied.controllers)
    # read back from its file, a tied policy's agents are equal controllers: still reported tied
    assert dp.JointPolicy.from_dict(json.loads(json.dumps(tied.to_dict()))).ties == [(0, 1, 2)]


def test_the_tied_planner_shares_one_controller_per_class_and_reports_evaluate_s_value():
    m = hearing_worse(dp.models.dectiger(3), 2)
    r = dp.solve(m, algorithm="tied", nodes=2, restarts=2, max_iter=40, seed=1)
    assert [run.planner for run in r.runs] == ["tied", "tied"]
    for run in r.runs:
        a, b, c = run.policy.controllers
        assert a is b and c is not a  # (rounded, the third may come to equal them: ties compares tables)
        assert run.value == pytest.approx(dp.evaluate(m, run.policy), abs=1e-9)


@pytest.mark.slow
def test_tied_solves_say_so_in_the_summary_and_the_result_file(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert main(["solve", "dectiger:3", "--algorithm", "tied", "--nodes", "2", "--restarts", "1", "--max-iter", "20",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "  tied: agents 1, 2, 3 share one controller" in text
    assert "tied across interchangeable agents (agents 1, 2, 3 share one of 2 nodes)" in text
    doc = json.loads(out.read_text())
    assert doc["tied"] == [[0, 1, 2]]
    assert main(["evaluate", "dectiger:3", str(out)]) == 0
    assert f"{doc['value']:.6g}"[:6] in capsys.readouterr().out


@pytest.mark.slow
def test_a_tied_restart_cut_and_resumed_equals_the_uninterrupted_one(tmp_path):
    m = dp.models.dectiger(3)
    settings = dict(algorithm="tied", nodes=2, restarts=1, max_iter=30, seed=2, accelerate="none")
    whole = dp.solve(m, **settings)
    seen = []

    def cut(k, record, policy):
        seen.append(record)
        if len(seen) == 12:
            raise KeyboardInterrupt

    ck = tmp_path / "ck.json"
    part = dp.solve(m, **settings, callback=cut, checkpoint=ck, checkpoint_every=1)
    assert part.interrupted
    resumed = dp.solver.resume(m, ck)
    assert resumed.policy.ties == [(0, 1, 2)]
    assert all(c is resumed.policy.controllers[0] for c in resumed.policy.controllers)  # tied again, not equal
    assert resumed.value == whole.value
    assert [h.likelihood for h in resumed.runs[0].history] == [h.likelihood for h in whole.runs[0].history]
    assert np.array_equal(resumed.policy.controllers[0].lam, whole.policy.controllers[0].lam)
