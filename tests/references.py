"""Independent references for the engine tests.

Nothing here uses the library's networks, messages, counts or engines: the
model is flattened by :func:`decpomdp.inference.reference.flat_tables`
(enumeration) and each reward factor by :func:`reward_tables` below, each
controller by :func:`flat_controller` (enumeration over node, action,
observation and next node), and the likelihood of Theorem 1 is one dense
solve over (joint node, joint state):

    L = (1 - g) (nu x b0) . (I - g P)^-1 R^_pi,   R^ = sum_k (R_k - min R_k) / span,

``span`` being the sum of every reward factor's range (the mixture's
weights).  The tables may be anything -- complex, unnormalised -- so the
expected counts can be checked as ``count(theta) = theta * dL/dtheta``
(Kumar & Zilberstein's counts are the derivative of the likelihood, a
polynomial in the parameters of each T-step DBN) by complex-step
differentiation: ``dL/dtheta = Im L(theta + i h) / h``, exact to round-off
for analytic L, with no step-size error.
"""

from __future__ import annotations

import itertools

import numpy as np

from decpomdp.controllers import ACTION, OBSERVATION
from decpomdp.inference.reference import flat_tables

#: Complex step.
H = 1e-30


def _assignments(sizes):
    return list(itertools.product(*[range(n) for n in sizes]))


def reward_tables(model) -> list:
    """Each reward factor as ``R_k[joint state, joint action]`` by enumeration
    (joint states and actions in model order, the first most significant, as
    in ``flat_tables``)."""
    states = [v.name for v in model.states]
    actions = [a.action.name for a in model.agents]
    joint_s = _assignments([v.size for v in model.states])
    joint_a = _assignments([a.action.size for a in model.agents])
    out = []
    for f in model.rewards:
        assert set(f.inds) <= set(states) | set(actions), f.inds
        R = np.zeros((len(joint_s), len(joint_a)))
        for i, s in enumerate(joint_s):
            for j, a in enumerate(joint_a):
                where = dict(zip(states, s)) | dict(zip(actions, a))
                R[i, j] = f.data[tuple(where[x] for x in f.inds)]
        out.append(R)
    return out


def flat_controller(controller, tables=None):
    """``(nu[n], act[n, a], step[n, a, o, n'])`` of one controller by enumeration.

    ``tables`` (name -> array; default the controller's own) may be complex
    or unnormalised.  ``step`` multiplies every step table, ``act`` only the
    tables of the current slice (node roles and the action: what chooses the
    action whose reward is collected).
    """
    tables = {n: t.data for n, t in controller.tables.items()} if tables is None else tables
    roles = list(controller.nodes)
    nodes = _assignments([controller.nodes[r] for r in roles])
    A = controller.action_size()
    O = controller.observation_size() or 1
    N = len(nodes)
    inds = {name: t.inds for name, t in controller.tables.items()}
    current = set(roles) | {ACTION}
    dtype = np.result_type(*[np.asarray(t) for t in tables.values()])
    nu, act, step = np.ones(N, dtype), np.ones((N, A), dtype), np.ones((N, A, O, N), dtype)
    for i, n in enumerate(nodes):
        now = dict(zip(roles, n))
        for name in controller.prior:
            nu[i] *= tables[name][tuple(now[x] for x in inds[name])]
        for a in range(A):
            for o in range(O):
                for k, n2 in enumerate(nodes):
                    full = now | {ACTION: a, OBSERVATION: o} | {r + "'": v for r, v in zip(roles, n2)}
                    for name in controller.step:
                        v = tables[name][tuple(full[x] for x in inds[name])]
                        step[i, a, o, k] *= v
                        if o == 0 and k == 0 and set(inds[name]) <= current:
                            act[i, a] *= v
    return nu, act, step


class Enumeration:
    """A model flattened once; :meth:`likelihood` of any joint tables."""

    def __init__(self, model, discount=None):
        self.model = model
        self.gamma = model.discount if discount is None else discount
        b0, T, O, _ = flat_tables(model)
        self.b0 = b0
        self.K = np.einsum("sat,atj->sajt", T, O)  # P(s', jo | s, ja)
        self.R = reward_tables(model)
        lows = [R.min() for R in self.R]
        span = sum(R.max() - R.min() for R in self.R)
        self.span = span if span > 0 else 1.0
        self.rhat = [(R - lo) / self.span for R, lo in zip(self.R, lows)]
        self.rmin = sum(lows)

    def chain(self, flats, rewards=None):
        """``(start, P, r)`` over (joint node, joint state) of per-agent
        ``(nu, act, step)`` (see :func:`flat_controller`), counting the reward
        factors ``rewards`` (indices; default all)."""
        nu, act, step = flats[0]
        for nu2, act2, step2 in flats[1:]:
            n1, a1, o1, _ = step.shape
            n2, a2, o2, _ = step2.shape
            nu = np.einsum("i,j->ij", nu, nu2).reshape(-1)
            act = np.einsum("ia,jb->ijab", act, act2).reshape(n1 * n2, a1 * a2)
            step = np.einsum("iaoI,jbpJ->ijabopIJ", step, step2).reshape(n1 * n2, a1 * a2, o1 * o2, n1 * n2)
        rewards = range(len(self.R)) if rewards is None else rewards
        rhat = sum(self.rhat[k] for k in rewards)
        N, S = nu.size, self.b0.size
        # P[(n, s), (m, t)] = sum_{a, j} step[n, a, j, m] K[s, a, j, t], as one matrix product.
        AJ = step.shape[1] * step.shape[2]
        P = (step.transpose(0, 3, 1, 2).reshape(N * N, AJ) @ self.K.transpose(1, 2, 0, 3).reshape(AJ, S * S))
        P = P.reshape(N, N, S, S).transpose(0, 2, 1, 3).reshape(N * S, N * S)
        r = np.einsum("na,sa->ns", act, rhat).reshape(-1)
        return np.einsum("n,s->ns", nu, self.b0).reshape(-1), P, r

    def likelihood(self, flats, rewards=None):
        """``L`` of per-agent ``(nu, act, step)``, counting the reward factors ``rewards``."""
        start, P, r = self.chain(flats, rewards)
        return (1 - self.gamma) * (start @ np.linalg.solve(np.eye(r.size) - self.gamma * P, r))

    def policy_likelihood(self, policy, rewards=None) -> float:
        return float(np.real(self.likelihood([flat_controller(c) for c in policy.controllers], rewards)))

    def value(self, policy) -> float:
        """Theorem 1 read backwards: ``V = (span L + Rmin) / (1 - g)``."""
        return (self.span * self.policy_likelihood(policy) + self.rmin) / (1 - self.gamma)

    def counts(self, policy, rewards_of=None, tables=None) -> tuple:
        """Per agent ``{table: theta * dL/dtheta}`` by complex steps, entry by entry.

        ``rewards_of[i]``: the reward factors agent ``i``'s counts come from
        (default all); ``tables``: only these table names.
        """
        base = [flat_controller(c) for c in policy.controllers]
        out = []
        for i, c in enumerate(policy.controllers):
            mine = {}
            rewards = None if rewards_of is None else rewards_of[i]
            for name, t in c.tables.items():
                if tables is not None and name not in tables:
                    continue
                grad = np.zeros(t.shape)
                for idx in np.ndindex(t.shape):
                    data = {n: u.data.astype(complex) for n, u in c.tables.items()}
                    data[name][idx] += 1j * H
                    flats = list(base)
                    flats[i] = flat_controller(c, data)
                    grad[idx] = np.imag(self.likelihood(flats, rewards)) / H
                mine[name] = t.data * grad
            out.append(mine)
        return tuple(out)

    def directional(self, policy, i, name, direction, rewards=None) -> float:
        """``sum(direction * dL/dtheta)`` for agent ``i``'s table ``name`` (one complex step)."""
        c = policy.controllers[i]
        data = {n: u.data.astype(complex) for n, u in c.tables.items()}
        data[name] = data[name] + 1j * H * direction
        flats = [flat_controller(d) for d in policy.controllers]
        flats[i] = flat_controller(c, data)
        return float(np.imag(self.likelihood(flats, rewards)) / H)
