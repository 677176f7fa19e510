"""Slow, obviously-correct references: the oracles the fast, planned paths are tested against.

The flattening functions enumerate every joint assignment with
``itertools.product`` and multiply factor entries one by one;
:class:`ReferenceCounts` takes each expected count by its own contraction
with the table left out.  Use them on small models only.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..dbn import Contraction, Factor
from .counts import CountPlans, _operands
from .locality import components, whole_model_components
from .messages import linear_messages
from .policy_network import compile_network
from .scale import reward_ranges, reward_scale


def _entry(factor, assignment) -> float:
    return float(factor.data[tuple(assignment[i] for i in factor.inds)])


def _product(factors, assignment) -> float:
    p = 1.0
    for f in factors:
        p *= _entry(f, assignment)
    return p


def flat_tables(model):
    """Explicit joint tables by enumeration.

    Returns
    -------
    b0 : (S,)            initial distribution over joint states
    T : (S, JA, S)       P(s' | s, ja)
    O : (JA, S, JO)      P(jo | ja, s')
    R : (S, JA)          sum of reward factors
    Joint states, actions and observations enumerate variables in model
    order, the first most significant.
    """
    states = [v.name for v in model.states]
    sizes = [v.size for v in model.states]
    actions = [a.action.name for a in model.agents]
    asizes = [a.action.size for a in model.agents]
    obs = [a.observation.name for a in model.agents]
    osizes = [a.observation.size for a in model.agents]
    joint_s = list(itertools.product(*[range(n) for n in sizes]))
    joint_a = list(itertools.product(*[range(n) for n in asizes]))
    joint_o = list(itertools.product(*[range(n) for n in osizes]))
    S, JA, JO = len(joint_s), len(joint_a), len(joint_o)
    b0 = np.zeros(S)
    T = np.zeros((S, JA, S))
    O = np.zeros((JA, S, JO))
    R = np.zeros((S, JA))
    for i, s in enumerate(joint_s):
        b0[i] = _product(model.initial, dict(zip(states, s)))
    for i, s in enumerate(joint_s):
        for j, a in enumerate(joint_a):
            base = dict(zip(states, s)) | dict(zip(actions, a))
            R[i, j] = sum(_entry(f, base) for f in model.rewards)
            for k, s2 in enumerate(joint_s):
                nxt = base | {name + "'": v for name, v in zip(states, s2)}
                T[i, j, k] = _product(model.transitions, nxt)
    for j, a in enumerate(joint_a):
        for k, s2 in enumerate(joint_s):
            base = dict(zip(actions, a)) | {name + "'": v for name, v in zip(states, s2)}
            for m, o in enumerate(joint_o):
                O[j, k, m] = _product(model.observations, base | {name + "'": v for name, v in zip(obs, o)})
    return b0, T, O, R


def flat_controller(controller):
    """One controller flattened by enumeration.

    Returns ``nu[n]`` and ``step[n, a, o, n'] = P(a | n) P(n' | n, a, o)`` (the
    product of all step tables), the joint node enumerating node roles, the
    first most significant.
    """
    roles = list(controller.nodes)
    joint_n = list(itertools.product(*[range(controller.nodes[r]) for r in roles]))
    A = controller.action_size()
    O = controller.observation_size() or 1
    N = len(joint_n)
    nu = np.zeros(N)
    step = np.zeros((N, A, O, N))
    for i, n in enumerate(joint_n):
        cur = dict(zip(roles, n))
        nu[i] = _product(controller.prior.values(), cur)
        for a in range(A):
            for o in range(O):
                for k, n2 in enumerate(joint_n):
                    full = cur | {"a": a, "o'": o} | {r + "'": v for r, v in zip(roles, n2)}
                    step[i, a, o, k] = _product(controller.step.values(), full)
    return nu, step


def joint_policy_tables(policy):
    """Flattened joint policy: ``nu[jn]`` and ``step[jn, ja, jo, jn']``."""
    flats = [flat_controller(c) for c in policy.controllers]
    nu, step = flats[0]
    for nu2, step2 in flats[1:]:
        nu = np.einsum("i,j->ij", nu, nu2).reshape(-1)
        n1, a1, o1, _ = step.shape
        n2, a2, o2, _ = step2.shape
        step = np.einsum("iaoI,jbpJ->ijabopIJ", step, step2).reshape(n1 * n2, a1 * a2, o1 * o2, n1 * n2)
    return nu, step


def reference_value(model, policy, discount=None) -> float:
    """``V(b0)`` by the explicit flattened joint Markov chain over (joint node, joint state).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> pol = dp.random_policy(m, nodes=2, seed=0)
    >>> abs(reference_value(m, pol) - dp.evaluate(m, pol)) < 1e-9
    True
    """
    gamma = model.discount if discount is None else discount
    b0, T, O, R = flat_tables(model)
    nu, step = joint_policy_tables(policy)
    JN, S = nu.size, b0.size
    pi = step[:, :, 0, :].sum(axis=2)  # P(a | n): the action does not depend on o'
    Rpi = np.einsum("na,sa->ns", pi, R)
    P = np.einsum("naoN,sat,ato->nsNt", step, T, O)
    A = np.eye(JN * S) - gamma * P.reshape(JN * S, JN * S)
    V = np.linalg.solve(A, Rpi.reshape(-1))
    return float(np.outer(nu, b0).reshape(-1) @ V)


def reference_e_step(model, policy, discount=None, counts: str = "leave-one-out") -> tuple:
    """``(counts per agent, likelihood)`` on the whole network: dense messages
    and one leave-one-out contraction per table (no locality, no sparse kernel;
    ``counts="gradient"`` takes the counts from the fast reverse-mode gradients).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> counts, L = reference_e_step(m, pol)
    >>> sorted(counts[1]), abs(L - dp.e_step(m, pol).likelihood) < 1e-12
    (['lam', 'nu', 'pi'], True)
    """
    return _group_counts(model, policy, [(model, list(range(len(model.rewards))), None)], discount, counts)


def reference_local_e_step(model, policy, discount=None, counts: str = "gradient") -> tuple:
    """``(counts per agent, likelihood)`` of the locality's definition on the
    whole network: each reward group of :func:`~decpomdp.inference.locality.components`
    on the whole model with the group's rewards, counting only the agents of
    the group's sub-network (the reference the decomposed engine must equal).
    ``counts``: ``"gradient"`` (fast) or ``"leave-one-out"`` (slow) counts.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.random_ndpomdp([(0, 1), (1, 2)], seed=0)
    >>> counts, L = reference_local_e_step(m, dp.random_policy(m, 2, seed=0))
    >>> [sorted(c) for c in counts]
    [['lam', 'nu', 'pi'], ['lam', 'nu', 'pi'], ['lam', 'nu', 'pi']]
    """
    local = components(model, policy)
    whole = whole_model_components(model, policy)
    jobs = [(w.model, list(w.rewards), set(c.agents)) for c, w in zip(local, whole)]
    return _group_counts(model, policy, jobs, discount, counts)


def _group_counts(model, policy, jobs, discount, method) -> tuple:
    if method not in ("gradient", "leave-one-out"):
        raise ValueError(f"counts must be 'gradient' or 'leave-one-out', not {method!r}")
    kind = CountPlans if method == "gradient" else ReferenceCounts
    total = reward_scale(model, discount)
    ranges = reward_ranges(model)
    counts = tuple({} for _ in range(model.n_agents))
    likelihood = 0.0
    for sub, rewards, keep in jobs:
        scale = total.part(sum(ranges[k][0] for k in rewards))
        net = compile_network(sub, policy)
        priors, tables = net.prior_tables(policy), net.step_tables(policy)
        msg = linear_messages(net, priors, tables, scale)
        likelihood += msg.likelihood
        prior, step = kind(net)(priors, tables, msg, scale)
        for (i, name), c in zip(net.prior_owners + net.step_owners, prior + step):
            if keep is None or i in keep:
                counts[i][name] = counts[i][name] + c if name in counts[i] else c
    return counts, likelihood


def _leave_out(operands, output, shape):
    """A contraction whose output may include indices no operand has (the
    derivative is then constant along them): those get a vector of ones."""
    present = {i for op in operands for i in op.inds}
    ones = [Factor(np.ones(n), [i]) for i, n in zip(output, shape) if i not in present]
    return Contraction(list(operands) + ones, output, engine="opt_einsum")


class ReferenceCounts:
    """:class:`CountPlans` by one opt_einsum contraction per factor and term,
    each with the factor left out: the slow reference of the tests."""

    def __init__(self, network):
        self.network = network
        model = network.model
        model_step, alpha, beta_next, beta_now, rewards_hat = _operands(network)
        slots = network.step_slots
        self.step_plans = []
        for j, slot in enumerate(slots):
            others = [k for k in range(len(slots)) if k != j]
            transition = _leave_out([alpha] + model_step + [slots[k] for k in others] + [beta_next],
                                    slot.inds, slot.shape)
            reward = None
            if j in network.current_step:
                cur = [k for k in network.current_step if k != j]
                reward = [(_leave_out([alpha, r] + [slots[k] for k in cur], slot.inds, slot.shape), cur)
                          for r in rewards_hat]
            self.step_plans.append((others, transition, reward))
        self.prior_plans = []
        for j, slot in enumerate(network.prior_slots):
            others = [k for k in range(len(network.prior_slots)) if k != j]
            self.prior_plans.append(
                (others, _leave_out(list(model.initial) + [network.prior_slots[k] for k in others] + [beta_now],
                                    slot.inds, slot.shape)))

    def __call__(self, priors, tables, msg, scale) -> tuple:
        gamma = scale.gamma
        rewards_hat = [(r.data - lo) / scale.span
                       for r, (lo, _) in zip(self.network.model.rewards, self.network.model.reward_ranges())]
        step_counts = []
        for j, (others, transition, reward) in enumerate(self.step_plans):
            grad = (gamma / (1 - gamma)) * transition(msg.alpha, *[tables[k] for k in others], msg.beta)
            if reward is not None:
                for (plan, cur), r in zip(reward, rewards_hat):
                    grad = grad + plan(msg.alpha, r, *[tables[k] for k in cur])
            step_counts.append(tables[j] * grad)
        prior_counts = []
        for j, (others, plan) in enumerate(self.prior_plans):
            prior_counts.append(priors[j] * plan(*[priors[k] for k in others], msg.beta))
        return prior_counts, step_counts
