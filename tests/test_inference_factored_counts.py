"""The factored engine's expected counts against an independently written, unnormalised recursion.

The engine's counts are ``theta * dL/dtheta`` of its approximate likelihood
(Boyen-Koller messages over clusters).  Central differences *along the
simplex* cannot see a gradient term that is constant within a row, yet such
a term moves the M-step.  So the reference here is the approximate likelihood
written out for any nonnegative tables, normalised or not, on the flat joint
tables (no code of the factored engine):

    L = sum_t (1 - gamma) gamma^t m_t E_{mu_t}[R^],

where ``m_t`` is the mass of the unnormalised product propagated one exact
step, and each cluster's marginal ``mu_{t+1,c}`` is the normalised marginal
of that step taken with the policy tables its variables descend from (Boyen
and Koller's projection: a cluster's next marginal depends on its
ancestors only; a table outside them only scales the mass).  Its
derivatives along directions that leave the simplex (each table scaled
entry by entry, and each row scaled whole) must equal the counts' sums.
"""

import itertools

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.inference import reward_scale
from decpomdp.models import joint_tables


def ancestor_tables(model, cluster) -> set:
    """``(agent, table)`` of the policy tables the next-slice variables of ``cluster`` descend from
    within one step (from the model's factors: transitions, observations, and the controllers'
    pi(a | n), lam(n' | n, o'))."""
    defined = {f.children[0]: f for f in list(model.transitions) + list(model.observations)}
    agent_of_action = {a.action.name: i for i, a in enumerate(model.agents)}
    agent_of_observation = {a.observation.next: i for i, a in enumerate(model.agents)}
    found, stack, seen = set(), [], set()
    for v in cluster:
        stack.append(f"{v}'" if not v.startswith("n_") else v + "'")
    while stack:
        v = stack.pop()
        if v in seen:
            continue
        seen.add(v)
        if v.startswith("n_") and v.endswith("'"):  # lam(n' | n, o')
            i = int(v[2:-1]) - 1
            found.add((i, "lam"))
            stack.append(model.agents[i].observation.next)
        elif v in agent_of_action:  # pi(a | n)
            found.add((agent_of_action[v], "pi"))
        elif v in defined:
            stack.extend(x for x in defined[v].inds if x != v)
        elif v in agent_of_observation:
            raise AssertionError(f"observation {v} has no factor")
    return found


def reference_likelihood(model, clusters, tables, horizon_tol=1e-14):
    """The approximate likelihood of raw controller tables ``tables[i] = (nu, pi, lam)`` (see the
    module notes), by explicit products over the whole interface (states, then nodes)."""
    b0, T, O, R = joint_tables(model)
    scale = reward_scale(model)
    gamma = scale.gamma
    state_sizes = [v.size for v in model.states]
    n = model.n_agents
    A = [a.action.size for a in model.agents]
    Obs = [a.observation.size for a in model.agents]
    Q = [t[0].shape[0] for t in tables]
    names = [v.name for v in model.states] + [f"n_{i + 1}" for i in range(n)]
    sizes = state_sizes + Q
    S = int(np.prod(state_sizes))
    acts = np.array(list(itertools.product(*(range(a) for a in A))))  # joint action -> per agent
    obs = np.array(list(itertools.product(*(range(o) for o in Obs))))
    nodes = list(itertools.product(*(range(q) for q in Q)))

    def normalised(x):
        return x / x.sum(axis=-1, keepdims=True)

    def joint_step_tables(raw):
        """P(a | n) over joint nodes and actions, P(n' | n, o) over joint nodes and observations,
        P(n_0), from per-agent (nu, pi, lam)."""
        act = np.array([[np.prod([raw[i][1][ns[i], acts[a, i]] for i in range(n)]) for a in range(len(acts))]
                        for ns in nodes])
        succ = np.array([[[np.prod([raw[i][2][ns[i], obs[o, i], nxt[i]] for i in range(n)]) for nxt in nodes]
                          for o in range(len(obs))] for ns in nodes])
        start = np.array([np.prod([raw[i][0][ns[i]] for i in range(n)]) for ns in nodes])
        return act, succ, start

    def seen_by(cluster):
        """The tables with the raw rows the cluster's marginal sees; the others normalised."""
        raw = ancestor_tables(model, cluster)
        return [(tables[i][0] if f"n_{i + 1}" in cluster else normalised(tables[i][0]),
                 tables[i][1] if (i, "pi") in raw else normalised(tables[i][1]),
                 tables[i][2] if (i, "lam") in raw else normalised(tables[i][2])) for i in range(n)]

    act, succ, start = joint_step_tables(tables)
    per_cluster = [joint_step_tables(seen_by(c)) for c in clusters]
    r_hat = (R - scale.rmin) / scale.span  # (S, JA)

    def marginal(joint, cluster):
        full = joint.reshape(sizes)
        keep = tuple(names.index(v) for v in cluster)
        mu = full.sum(axis=tuple(k for k in range(len(names)) if k not in keep))
        return keep, mu / mu.sum()

    def product(mass, marginals):
        out = np.ones(sizes)
        for keep, mu in marginals:
            shape = [sizes[k] if k in keep else 1 for k in range(len(names))]
            out = out * np.transpose(mu, np.argsort(keep)).reshape(shape)
        return mass * out.reshape(S, len(nodes))

    # The one-step kernels over (s, n) -> (s', n'), exact for the whole product and per cluster.
    step = "na,sax,axo,nom->snxm"
    kernel = np.einsum(step, act, T, O, succ, optimize=True).reshape(S * len(nodes), -1)
    kernels = [np.einsum(step, a, T, O, sc, optimize=True).reshape(S * len(nodes), -1) for a, sc, _ in per_cluster]
    reward = np.einsum("na,sa->sn", act, r_hat).ravel()
    mass = float(b0.sum() * start.sum())
    marginals = [marginal(np.outer(b0, s0), c) for c, (_, _, s0) in zip(clusters, per_cluster)]
    likelihood, weight = 0.0, 1.0 - gamma
    while weight * max(mass, 1.0) > horizon_tol:
        joint = product(mass, marginals).ravel()  # over (s, n)
        likelihood += weight * float(joint @ reward)
        mass = float((joint @ kernel).sum())
        marginals = [marginal(joint @ k, c) for c, k in zip(clusters, kernels)]
        weight *= gamma
    return likelihood


def _raw(policy):
    return [(c.nu.copy(), c.pi.copy(), c.lam.copy()) for c in policy.controllers]


@pytest.fixture(scope="module")
def firefighting():
    m = dp.models.firefighting(2)
    policy = dp.random_policy(m, 2, seed=3)
    plan = dp.plan(m, policy, "factored")
    return m, policy, plan.engine.clusters


@pytest.mark.slow
def test_the_reference_is_the_engine_s_likelihood(firefighting):
    m, policy, clusters = firefighting
    assert len(clusters) > 1  # a real approximation: the exact likelihood differs
    ref = reference_likelihood(m, clusters, _raw(policy))
    engine = dp.e_step(m, policy, method="factored").likelihood
    assert ref == pytest.approx(engine, abs=1e-10)
    assert abs(engine - dp.e_step(m, policy, method="dense").likelihood) > 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("table", [0, 1, 2], ids=["nu", "pi", "lam"])
def test_counts_are_the_derivatives_along_directions_off_the_simplex(firefighting, table):
    """For a direction ``theta * u`` (u random, not summing to zero in a row), the reference's
    derivative equals ``sum(u * counts)``; row scalings (u = 1 on one row) check every row's sum."""
    m, policy, clusters = firefighting
    counts = dp.e_step(m, policy, method="factored").counts
    name = ("nu", "pi", "lam")[table]
    rng = np.random.default_rng(table)
    h = 1e-5
    for agent in range(m.n_agents):
        theta = _raw(policy)[agent][table]
        rows = theta.reshape(-1, theta.shape[-1])
        directions = [rng.uniform(0.5, 1.5, theta.shape)]  # every entry scaled differently
        for r in range(rows.shape[0]):  # each row scaled as a whole
            u = np.zeros(rows.shape)
            u[r] = 1.0
            directions.append(u.reshape(theta.shape))
        for u in directions:
            values = []
            for sign in (1, -1):
                raw = _raw(policy)
                parts = list(raw[agent])
                parts[table] = theta * (1 + sign * h * u)
                raw[agent] = tuple(parts)
                values.append(reference_likelihood(m, clusters, raw))
            derivative = (values[0] - values[1]) / (2 * h)
            assert derivative == pytest.approx(float(np.sum(u * counts[agent][name])), rel=1e-6, abs=1e-9), \
                (agent, name)
