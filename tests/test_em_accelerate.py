"""Accelerated EM: plain EM exactly when off, monotone when on, for any
controller structure, engine and number of agents; exact resumption."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import decpomdp as dp
from decpomdp.solver import Settings, load_checkpoint, resume, solve
from decpomdp.em import m_step, run_em
from decpomdp.runs import StopReason
from decpomdp.em.accelerate import project, squarem
from decpomdp.inference import EStep, plan, reward_scale
from builders import CtrlC, factored_node_controller, random_flat_model as random_model


def tables(policy):
    return [t.data for c in policy.controllers for t in c.tables.values()]


def assert_same_policy(p, q):
    assert all(np.array_equal(a, b) for a, b in zip(tables(p), tables(q)))


def monotone(history):
    L = [h.likelihood for h in history]
    return all(b >= a - 1e-12 * abs(a) for a, b in zip(L, L[1:]))


@pytest.mark.slow
@pytest.mark.parametrize("spec,nodes", [("dectiger", 2), ("meeting:3", 2), ("sensors-5P", 2)])
def test_accelerate_none_is_the_plain_em_loop_bit_for_bit(spec, nodes):
    """E-step, M-step, E-step, ...: with the engine's own state carried along
    (the sparse engine on meeting:3, the decomposed one on the sensor network)."""
    m = dp.models.get(spec)
    start = dp.random_policy(m, nodes, seed=1)
    r = run_em(m, start, max_iter=30, tol=-1, accelerate="none")
    engine = plan(m, start).engine
    scale = reward_scale(m)
    policy, state, likelihoods = start, engine.start(), []
    for _ in range(31):
        e = engine.e_step(policy, scale, state)
        state = e.state
        likelihoods.append(e.likelihood)
        policy = m_step(policy, e.counts)
    assert [h.likelihood for h in r.history] == likelihoods
    assert [(h.e_steps, h.m_steps) for h in r.history] == [(k + 1, k) for k in range(31)]


@pytest.mark.slow
def test_squarem_needs_fewer_e_steps_to_the_plain_likelihood_and_stays_monotone():
    m = dp.models.recycling_robots()
    start = dp.random_policy(m, 2, seed=0)
    plain = run_em(m, start, max_iter=3000, tol=1e-10, accelerate="none")
    fast = run_em(m, start, max_iter=3000, tol=1e-10, accelerate="squarem")
    assert monotone(fast.history)
    target = plain.history[-1].likelihood * (1 - 1e-6)
    reached = next(h.e_steps for h in fast.history if h.likelihood >= target)
    assert reached * 10 < plain.history[-1].e_steps
    assert fast.value == pytest.approx(dp.evaluate(m, fast.policy), rel=1e-12)
    # Each record counts the E- and M-steps up to it; extrapolated points add E-steps beyond the records.
    e = [h.e_steps for h in fast.history]
    assert e == sorted(e) and fast.e_steps >= len(fast.history)
    assert fast.state.accel_state["step_max"] > 1.0  # it did extrapolate with long steps


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["tied", "factored"])
def test_squarem_works_for_any_controller_structure(kind):
    m = dp.models.dectiger(3) if kind == "tied" else dp.models.dectiger()
    rng = np.random.default_rng(3)
    if kind == "tied":
        start = dp.JointPolicy.tied(dp.FSC.random(2, 3, 2, rng), 3)
    else:
        start = dp.JointPolicy([factored_node_controller(rng, 3, 2) for _ in range(2)])
    r = run_em(m, start, max_iter=200, tol=-1, accelerate="squarem")
    assert monotone(r.history) and r.value > dp.evaluate(m, start) + 1.0
    if kind == "tied":
        assert r.policy.controllers[0] is r.policy.controllers[1] is r.policy.controllers[2]
    for c in r.policy.controllers:  # projected tables are distributions
        for t in c.tables.values():
            dp.Factor(t.data, t.inds, children=t.children)




@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), nodes=st.integers(1, 3))
def test_squarem_is_monotone_on_random_three_agent_models(seed, nodes):
    rng = np.random.default_rng(seed)
    m = random_model(rng)
    r = run_em(m, dp.random_policy(m, nodes, seed=rng), max_iter=60, tol=-1, accelerate="squarem")
    assert monotone(r.history)
    assert r.history[-1].e_steps <= 61


def test_projection_cuts_negatives_and_keeps_distributions():
    p = dp.JointPolicy([dp.FSC.uniform(2, 3, 2)])
    vector = np.concatenate([[0.7, 0.3], [2.0, -1.0, 1.0, 0.0, 0.0, 0.0], np.full(8, 0.5)])
    q = project(p, vector, p).controllers[0]
    assert q.pi.tolist() == [[2 / 3, 0.0, 1 / 3], [1 / 3, 1 / 3, 1 / 3]]  # an empty row takes the fallback's
    assert q.nu.tolist() == [0.7, 0.3] and np.allclose(q.lam, 0.5)


@pytest.mark.slow
def test_an_accelerated_solve_resumes_from_its_checkpoint_bit_for_bit(tmp_path):
    m = dp.models.dectiger()
    fields = dict(nodes=3, restarts=2, seed=4, max_iter=300, tol=-1.0, accelerate="squarem")
    full = solve(m, **fields)

    path = tmp_path / "ck.json"
    cut = solve(m, **fields, callback=CtrlC(1, 40), checkpoint=path, checkpoint_every=7)
    assert cut.interrupted
    saved = load_checkpoint(path)
    assert saved.settings.accelerate == "squarem" and saved.partial[1].accel_state is not None
    again = resume(m, path)
    for a, b in zip(again.runs, full.runs):
        assert [h.likelihood for h in a.history] == [h.likelihood for h in b.history]
        assert [h.e_steps for h in a.history] == [h.e_steps for h in b.history]
    assert_same_policy(again.policy, full.policy)


@pytest.mark.slow
def test_parallel_accelerated_restarts_equal_the_sequential_ones():
    m = dp.models.broadcast_channel()
    fields = dict(nodes=2, restarts=2, seed=1, max_iter=120, accelerate="squarem")
    a, b = solve(m, **fields), solve(m, **fields, workers=2)
    assert [r.value for r in a.runs] == [r.value for r in b.runs]


def test_the_accelerator_is_a_setting_with_its_choices():
    with pytest.raises(dp.SettingsError, match="accelerate must be one of 'none', 'squarem', got 'fast'"):
        Settings(accelerate="fast")
    old = Settings.from_dict({k: v for k, v in Settings(accelerate="squarem").to_dict().items() if k != "accelerate"})
    assert old.accelerate == "none"  # files from before acceleration ran plain EM


class ScriptedIteration:
    """An :class:`~decpomdp.em.accelerate.Iteration` whose E-steps give scripted likelihoods:
    ``likelihoods[k]`` for the k-th policy of ``policies`` (the EM path p0 -> p1 -> p2 -> ...),
    ``candidate`` for any other policy (SQUAREM's extrapolated point)."""

    def __init__(self, policies, likelihoods, candidate):
        self.policies, self.likelihoods, self.candidate = policies, likelihoods, candidate
        self.e_steps = self.m_steps = 0
        self.floor = 0.0

    def _index(self, policy):
        return next((k for k, p in enumerate(self.policies) if p is policy), None)

    def e(self, policy):
        self.e_steps += 1
        k = self._index(policy)
        return EStep((), self.likelihoods[k] if k is not None else self.candidate, 0.0)

    def m(self, policy, estep):
        self.m_steps += 1
        k = self._index(policy)
        return self.policies[k + 1] if k is not None else self.policies[-1]


@pytest.mark.parametrize("candidate,accepted", [
    (0.30, False),  # between the first two iterates: above L(theta0), below L(theta1) -> rejected
    (0.49, False),  # just below L(theta1)
    (0.50, True),   # equal to L(theta1): accepted (the history stays monotone)
    (0.70, True),   # above every iterate
])
def test_squarem_accepts_an_extrapolated_point_only_at_or_above_the_first_em_iterate(candidate, accepted):
    """SQUAREM's rule: from theta0, EM gives theta1, theta2; the extrapolated point is kept only if
    its likelihood is at least L(theta1).  Comparing with L(theta0) instead would keep 0.30."""
    m = dp.models.dectiger()
    path = [dp.random_policy(m, 2, seed=k) for k in range(4)]  # distinct, so r and v are not 0
    em = ScriptedIteration(path, [0.10, 0.50, 0.60, 0.65], candidate)
    step = squarem(em, path[0], budget=10, state={"step_max": 4.0})
    kept = [estep.likelihood for _, estep, _, _ in step.accepted]
    if accepted:
        assert kept == [0.10, 0.50, candidate] and step.next is path[-1]  # M(E(candidate))
        assert step.state["step_max"] in (4.0, 16.0)
    else:
        assert kept == [0.10, 0.50] and step.next is path[2]  # the plain EM point theta2
        assert step.state["step_max"] == 1.0  # the maximal step shrinks (4 / 4)
    assert all(b >= a for a, b in zip(kept, kept[1:]))


@pytest.mark.parametrize("accelerate", ["squarem", "none"])
def test_a_run_past_its_deadline_stops_after_its_first_e_step(accelerate):
    """The first E-step always runs (a run has a policy to return); SQUAREM's next E-steps of
    the same cycle are cut, so a late run passes its deadline by one E-step, not three."""
    import time
    m = dp.models.dectiger()
    start = dp.random_policy(m, 2, seed=0)
    r = run_em(m, start, max_iter=30, tol=-1, accelerate=accelerate, deadline=time.perf_counter())
    assert [h.e_steps for h in r.history] == [1]
    assert r.stopped == StopReason.TIME_LIMIT
    assert abs(r.value - dp.evaluate(m, start)) < 1e-9  # the one evaluated policy is the result
