"""The reachability-sparse path against the general one, and EM on every benchmark file."""

import numpy as np
import pytest

import decpomdp as dp
from decpomdp.em import run_em
from decpomdp.inference import block_chain, reward_scale
from decpomdp.inference.engines.sparse import MESSAGE_TOL
from decpomdp.inference.linear import DiscountedSystem
from decpomdp.inference.block_chain import CoarseStates, IncompleteLU
from builders import assert_counts_close

FILES = ["dectiger", "broadcastChannel", "recycling", "GridSmall", "boxPushingUAI07", "Mars", "fireFighting_2_3_3"]


@pytest.mark.parametrize("name,nodes", [("dectiger", (2, 3)), ("GridSmall", (2, 2)), ("boxPushingUAI07", (2, 1))])
def test_sparse_counts_equal_general_counts(problems, name, nodes):
    m = dp.load(problems / f"{name}.dpomdp", discount=0.9)
    policy = dp.random_policy(m, nodes=nodes, seed=3)
    general = dp.e_step(m, policy, method="dense")
    fast = dp.e_step(m, policy, method="sparse")
    assert fast.likelihood == pytest.approx(general.likelihood, abs=1e-12)
    assert_counts_close(fast.counts, general.counts, atol=1e-10)
    assert dp.evaluate(m, policy, method="sparse") == pytest.approx(dp.evaluate(m, policy, method="dense"), abs=1e-9)


def test_kernel_entries_reproduce_the_joint_tables(problems):
    m = dp.load(problems / "Mars.dpomdp", discount=0.9)
    k = block_chain.kernel(m)
    _, T, O, _ = dp.models.joint_tables(m)
    ja = np.ravel_multi_index(tuple(k.actions), k.action_sizes)
    jo = np.ravel_multi_index(tuple(k.observations), k.observation_sizes)
    np.testing.assert_allclose(k.weight, T[k.s, ja, k.s_next] * O[ja, k.s_next, jo], rtol=0, atol=0)
    # Entries: for each (ja, s'), (number of s with T > 0) x (number of jo with O > 0).
    assert k.size == int(((T > 0).sum(axis=0) * (O > 0).sum(axis=2)).sum())


@pytest.mark.slow
@pytest.mark.parametrize("name", FILES)
def test_em_is_monotone_and_theorem1_holds_on_every_benchmark(problems, name):
    m = dp.load(problems / f"{name}.dpomdp", discount=0.9)
    r = run_em(m, dp.random_policy(m, nodes=2, seed=0), max_iter=12, tol=-1)
    L = [h.likelihood for h in r.history]
    assert all(b >= a - 1e-12 * abs(a) for a, b in zip(L, L[1:]))
    assert L[-1] > L[0]
    assert r.history[-1].value == pytest.approx(dp.evaluate(m, r.policy, method="dense"), abs=1e-6)


def _network(problems, name, nodes, seed):
    """``(model, policy, sparse network, joint tables)`` for a benchmark file and a random policy."""
    m = dp.load(problems / f"{name}.dpomdp", discount=0.9)
    policy = dp.random_policy(m, nodes=nodes, seed=seed)
    net = block_chain.sparse_network(m, tuple(c.size for c in policy.controllers))
    return m, policy, net, net.tables(_moore(policy))


def _moore(policy):
    return [(c.nu, c.pi, c.lam) for c in policy.controllers]


def _solvers(net, t, gamma, anchor_tables):
    """Coarse-state preconditioned, unpreconditioned kernel steps, another policy's ILU."""
    P, PT = net.chain.matrices(t)
    shape = (net.S, net.JN)

    def system(backup, forward, preconditioner):
        return DiscountedSystem(gamma, shape, backup, forward, preconditioner=preconditioner, methods=("krylov",))

    def blocks(x):
        return (P @ x.reshape(-1)).reshape(shape)

    def blocks_t(x):
        return (PT @ x.reshape(-1)).reshape(shape)

    anchor = IncompleteLU(net.chain.matrices(anchor_tables)[0], gamma)
    return [system(blocks, blocks_t, CoarseStates(P, gamma)),
            system(lambda x: net.backup(t, x), lambda x: net.forward(t, x), None), system(blocks, blocks_t, anchor)]


def _joint_chain_dense(net, t):
    """``P[(s, n), (s', m)]`` column by column from the kernel backup (the reference)."""
    n = net.S * net.JN
    eye = np.eye(n)
    return np.stack([net.backup(t, eye[j].reshape(net.S, net.JN)).ravel() for j in range(n)], axis=1)


@pytest.mark.slow
@pytest.mark.parametrize("name,nodes,layout", [("dectiger", (2, 3), "dense"), ("boxPushingUAI07", (2, 2), "segments"),
                                                ("Mars", (2, 1), "segments"), ("fireFighting_2_3_3", (2, 1), "observations")])
def test_block_chain_equals_the_kernel_steps(problems, name, nodes, layout):
    m, policy, net, t = _network(problems, name, nodes, seed=4)
    assert net.chain.layout == layout
    P, PT = net.chain.matrices(t)
    assert P.data.flags.c_contiguous  # else scipy copies the blocks at every product
    dense = _joint_chain_dense(net, t)
    np.testing.assert_allclose(P.toarray(), dense, rtol=0, atol=1e-15)
    np.testing.assert_allclose(PT.toarray(), dense.T, rtol=0, atol=1e-15)
    # Into a reused workspace: the same matrices, and another policy's overwrite them.
    workspace = net.chain.workspace()
    again, _ = net.chain.matrices(t, workspace)
    np.testing.assert_array_equal(again.toarray(), P.toarray())
    other = net.tables(_moore(dp.random_policy(m, nodes=nodes, seed=7)))
    np.testing.assert_array_equal(net.chain.matrices(other, workspace)[0].toarray(),
                                  net.chain.matrices(other)[0].toarray())
    np.testing.assert_allclose(dense.sum(axis=1), 1.0, atol=1e-12)  # a stochastic matrix
    # Blocks only where the kernel reaches: (s, s') with some T(s'|s,a) > 0.
    _, T, _, _ = dp.models.joint_tables(m)
    reach = (T.sum(axis=1) > 0)
    assert net.chain.n_blocks == int(reach.sum())


@pytest.mark.parametrize("spec", ["meeting:3", "recycling-team:3"])
def test_block_chain_with_one_observation_per_pair_equals_the_kernel_steps(spec):
    """The ``segments`` layout without segment sums (one joint observation per reachable pair)."""
    m = dp.models.get(spec)
    policy = dp.random_policy(m, nodes=2, seed=3)
    net = block_chain.sparse_network(m, tuple(c.size for c in policy.controllers))
    assert net.chain.layout == "segments" and net.chain._single
    t = net.tables(_moore(policy))
    P, PT = net.chain.matrices(t, net.chain.workspace())
    assert P.data.flags.c_contiguous  # else scipy copies the blocks at every product
    dense = _joint_chain_dense(net, t)
    np.testing.assert_allclose(P.toarray(), dense, rtol=0, atol=1e-15)
    np.testing.assert_allclose(PT.toarray(), dense.T, rtol=0, atol=1e-15)


@pytest.mark.parametrize("name,nodes", [("dectiger", (2, 2)), ("boxPushingUAI07", (2, 2))])
def test_preconditioned_solves_equal_dense_solves(problems, name, nodes):
    m, policy, net, t = _network(problems, name, nodes, seed=5)
    A = np.eye(net.S * net.JN) - 0.9 * _joint_chain_dense(net, t)
    b = np.random.default_rng(6).random((net.S, net.JN))
    anchor = net.tables(_moore(dp.random_policy(m, nodes=nodes, seed=50)))  # another policy's incomplete LU
    solvers = _solvers(net, t, 0.9, anchor)
    assert [type(s.preconditioner).__name__ for s in solvers] == ["CoarseStates", "NoneType", "IncompleteLU"]
    # Dec-Tiger's chain is wholly stored (coarser factors), box pushing's is 10% stored.
    assert solvers[2].preconditioner.drop_tol == {"dectiger": 1e-2, "boxPushingUAI07": 1e-3}[name]
    for solver in solvers:
        np.testing.assert_allclose(solver.values(b).ravel(), np.linalg.solve(A, b.ravel()), atol=1e-11)
        np.testing.assert_allclose(solver.occupancy(b).ravel(), np.linalg.solve(A.T, b.ravel()), atol=1e-11)


@pytest.mark.slow
def test_coarse_states_preconditioner_is_exact_on_node_constant_vectors(problems):
    """``A M`` is the identity on vectors constant over nodes when the coarse
    chain is exact there, i.e. when P maps such vectors to such vectors (a
    one-node controller); and the preconditioner halves GMRES's work on Mars."""
    m, one, net, t = _network(problems, "Mars", 1, seed=0)
    P, _ = net.chain.matrices(t)
    y = np.random.default_rng(7).random((net.S, 1))
    x = CoarseStates(P, 0.9).apply(y)
    np.testing.assert_allclose(x.ravel() - 0.9 * (P @ x.ravel()), y.ravel(), atol=1e-12)

    m, policy, net, t = _network(problems, "Mars", 3, seed=0)
    steps = {}
    coarse, plain, _ = _solvers(net, t, 0.9, t)
    for blocks, solver in ((True, coarse), (False, plain)):
        calls = []
        backup = solver._backup
        solver._backup = lambda v: calls.append(1) or backup(v)
        solver.values(net.reward_table(t))
        steps[blocks] = len(calls)
    assert steps[True] <= 0.6 * steps[False], steps


@pytest.mark.slow
def test_sparse_messages_are_nonnegative_where_nodes_are_unreachable(problems):
    """Node 2 is never entered and node 0 is the start: the true occupancy is 0
    on (s, n) with n = 2 and wherever s is unreachable; the solves' round-off
    there (about 1e-14 of either sign) must not reach the counts as negatives."""
    m = dp.load(problems / "Mars.dpomdp", discount=0.9)
    policy = dp.random_policy(m, nodes=3, seed=0)
    nu = np.array([1.0, 0.0, 0.0])
    lam = np.zeros_like(policy.controllers[0].lam)
    lam[..., 0], lam[..., 1] = 0.7, 0.3
    policy = dp.JointPolicy([c.with_tables({"nu": nu, "lam": lam}) for c in policy.controllers])
    plan = dp.plan(m, policy)
    assert plan.name == "sparse"
    net = plan.engine.network
    t, alpha, beta, likelihood, _ = plan.engine.messages(policy, reward_scale(m))
    assert alpha.min() >= 0 and beta.min() >= 0
    node_two = np.array([2 in np.unravel_index(j, net.sizes) for j in range(net.JN)])
    assert alpha[:, node_two].max() < MESSAGE_TOL  # round-off of the solve only
    counts = dp.e_step(m, policy).counts
    assert all(c.min() >= 0 for per_agent in counts for c in per_agent.values())
    new = dp.em.m_step(policy, counts)
    for c in new.controllers:
        assert min(c.nu.min(), c.pi.min(), c.lam.min()) >= 0
    assert likelihood == pytest.approx(dp.e_step(m, policy, method="dense").likelihood, rel=1e-10)


def test_likelihood_is_second_order_in_the_solve_tolerance(problems):
    """With solves to 1e-3, ``s0 . beta`` errs by about 3e-8 while the bilinear
    form returned as the likelihood errs by about the square of that."""
    m = dp.load(problems / "boxPushingUAI07.dpomdp", discount=0.9)
    policy = dp.random_policy(m, nodes=2, seed=9)
    exact = dp.e_step(m, policy, method="dense").likelihood
    engine = dp.plan(m, policy, "sparse").engine
    t, alpha, beta, likelihood, _ = engine.messages(policy, reward_scale(m), tol=1e-3)
    first_order = float(np.sum(engine.network.initial_table(t) * beta))
    assert abs(first_order - exact) > 1e-8
    assert abs(likelihood - exact) < 1e-11
    assert abs(likelihood - exact) < 1e-3 * abs(first_order - exact)


# -- any Moore controller on the sparse engine ----------------------------------------------
@pytest.mark.slow
def test_tied_and_factored_node_controllers_run_on_the_sparse_engine(problems):
    from builders import factored_node_controller

    m = dp.load(problems / "Mars.dpomdp", discount=0.9)
    rng = np.random.default_rng(12)
    shared = dp.FSC.random(2, m.agents[0].action.size, m.agents[0].observation.size, rng)
    tied = dp.JointPolicy.tied(shared, 2)
    factored = dp.JointPolicy([factored_node_controller(rng, m.agents[0].action.size, m.agents[0].observation.size),
                               dp.FSC.random(2, m.agents[1].action.size, m.agents[1].observation.size, rng)])
    for policy in (tied, factored):
        plan = dp.plan(m, policy)
        assert plan.name == "sparse", str(plan)
        fast = dp.e_step(m, policy)
        general = dp.e_step(m, policy, method="dense")
        assert fast.likelihood == pytest.approx(general.likelihood, abs=1e-12)
        assert_counts_close(fast.counts, general.counts, atol=1e-9)
        assert dp.evaluate(m, policy) == pytest.approx(dp.evaluate(m, policy, method="dense"), abs=1e-9)
    # The factored controller's tables keep their own shapes and names.
    assert {n: c.shape for n, c in dp.e_step(m, factored).counts[0].items()} == {
        n: t.shape for n, t in factored.controllers[0].tables.items()}


def test_the_plan_says_why_a_non_moore_controller_cannot_use_the_sparse_engine():
    m = dp.models.dectiger()
    c = dp.FSC.uniform(2, 3, 2)
    # The action depends on the last observation: not a Moore controller.
    mealy = dp.Controller({"n": 2}, prior=dict(c.prior), step={
        "pi": dp.Factor(np.full((2, 2, 3), 1 / 3), ["n", "o'", "a"], children=["a"]), "lam": c.step["lam"]})
    with pytest.raises(dp.EngineError, match="not a Moore controller: action table 'pi' depends on"):
        dp.plan(m, dp.JointPolicy([mealy, c]), "sparse")


def test_the_bilinear_likelihood_corrects_the_krylov_solves_error_with_the_right_sign_and_size(problems):
    """The sparse engine's likelihood ``(1-g)(s0 . x_b + x_a . (r - A x_b))`` against the dense
    engine's exact one, with the solves loosened to 1e-2: the plain term ``(1-g) s0 . x_b`` is off
    by the solve's error, the correction has that error's sign and size, and what is left is about
    the product of the two solves' errors."""
    m = dp.load(problems / "boxPushingUAI07.dpomdp", discount=0.9)
    policy = dp.random_policy(m, 2, seed=1)
    scale = reward_scale(m)
    exact = dp.e_step(m, policy, method="dense").likelihood
    engine = dp.plan(m, policy, "sparse").engine
    tables, alpha, beta, likelihood, _ = engine.messages(policy, scale, tol=1e-2)
    plain = float(np.sum(engine.network.initial_table(tables) * beta))
    correction = likelihood - plain
    assert abs(plain - exact) > 1e-9  # the loose solve leaves a visible error ...
    assert np.sign(correction) == np.sign(exact - plain)  # ... which the correction moves towards
    assert abs(correction - (exact - plain)) < abs(exact - plain) / 100  # and nearly cancels
    assert abs(likelihood - exact) < 1e-8
