"""Boyen-Koller messages over factored beliefs, and their adjoints: messages that never form the joint.

The exact engines work on the interface X = (state variables, controller
nodes), whose size is the product of all their sizes: 177,147 states x 1,024
joint nodes for fire fighting with ten agents.  Here the interface is split
into *clusters*, a partition of its variables (:mod:`decpomdp.inference.clusters`),
and the forward messages are products of cluster marginals, ``alpha_t(X) ~ m_t prod_c mu_{t,c}(X_c)``
(Boyen & Koller, "Tractable inference for complex stochastic processes", UAI
1998): each step propagates the product exactly through the two-slice
network and keeps each cluster's marginal.  The approximate likelihood is

    L = sum_t (1 - gamma) gamma^t m_t E_{mu_t}[R^],

Theorem 1's value of it the approximate value, and the mass ``m_t`` (1 for
normalised controller tables) carries what a table's scale does to the whole
product, so that ``L`` is, like the exact likelihood, of degree one in each
use of each table.

**Backward messages are the adjoints of the forward ones.**  The E-step's
expected counts are ``theta * dL/dtheta``, which for the exact likelihood are
exactly the expected counts of EM; here they are computed by reverse-mode
differentiation through the recursion: ``lambda_{t,c} = dL/dmu_{t,c}`` is a
message per cluster (the backward message is their sum over clusters),
kept centred (``<lambda_{t,c}, mu_{t,c}> = 0``, the mass going to ``m_t``,
whose adjoint is the future likelihood ``L_{>=t}``).  Each step's adjoint
comes from the gradients of the planned forward contractions; where the
forward marginals reach a fixed point the rest of the series is one linear
system, solved by GMRES (:mod:`scipy.sparse.linalg`).  The M-step is then
a growth transform of the approximate likelihood (counts cut at 0 where the
centred adjoints would make them negative).  With one cluster holding every
variable all of this is exact EM: the product of one marginal is the joint
and the adjoints are the exact backward messages.

Pajarinen & Peltonen, "Efficient planning for factored infinite-horizon
DEC-POMDPs" (IJCAI 2011) plan fire fighting and wireless networks of up to
ten agents with EM over factored messages.

Every contraction (per cluster forward, per reward expectation, per policy
factor's parents) and its gradient is planned once per (model, policy
structure, clusters) and reused at every step and E-step.
"""

from __future__ import annotations

import math

import numpy as np

from ..dbn import Contraction, Factor, Gradient, Slot, align, base_name, is_next, next_name
from ..runs import poll
from .linear import SolveError
from .scale import reward_ranges
from ..lazy import lazy_module

spla = lazy_module("scipy.sparse.linalg")

#: The forward series stops when its neglected tail weight ``gamma^(t+1)``
#: falls below this (the tail is then filled with the last marginals) ...
FORWARD_TOL = 1e-11
#: ... or as soon as no cluster marginal moves by more than this in one step
#: (a fixed point of the projected chain: the rest of the series is a linear system).
STATIONARY = 1e-13
#: Accuracy of the stationary tail's adjoint solve (relative, 2-norm).
ADJOINT_TOL = 1e-10


# -- the compiled network ------------------------------------------------------------------
class _Node:
    """One factor of a network: its operand (a constant or a slot) and its variables."""

    __slots__ = ("operand", "children", "parents", "slot", "current")

    def __init__(self, operand, children, slot=None):
        self.operand = operand
        self.children = tuple(children)
        self.parents = tuple(i for i in operand.inds if i not in self.children)
        self.slot = slot  # ("step" | "prior", index) for policy factors
        self.current = not any(is_next(i) for i in operand.inds)


class _Part:
    """A planned contraction (or gradient) and how to fill its slots."""

    __slots__ = ("fn", "spec", "policy", "mus")

    def __init__(self, fn, spec, policy=(), mus=()):
        self.fn = fn
        #: Per slot, in operand order: ("step" | "prior", j), ("mu", c) or ("extra", k).
        self.spec = tuple(spec)
        #: What a gradient differentiates by, in its order: policy slots, then clusters.
        self.policy = tuple(policy)
        self.mus = tuple(mus)

    def __call__(self, tables, mus, *extra):
        args = []
        for kind, k in self.spec:
            if kind == "mu":
                args.append(mus[k])
            elif kind == "extra":
                args.append(extra[k])
            else:
                args.append(tables[kind][k])
        return self.fn(*args)

    @property
    def largest(self) -> int:
        return self.fn.largest or 0

    @property
    def cost(self) -> int:
        """Index-space entries of one call (an estimate of its work)."""
        return self.fn.cost or 0


def _center(vectors, mus) -> list:
    """Each cluster's adjoint minus its mean under the cluster's marginal (the mass goes to ``m``)."""
    return [v - float(np.sum(v * m)) for v, m in zip(vectors, mus)]


class FactoredNetwork:
    """A model and a policy structure compiled for factored (Boyen-Koller) messages.

    Parameters
    ----------
    model : DecPOMDP
    policy : JointPolicy
        Only its structure is used.
    clusters : tuple of tuple of str
        A partition of the interface (:func:`~decpomdp.inference.clusters.check_clusters`).

    Attributes
    ----------
    clusters : tuple of tuple of str
    scopes : list of tuple of int
        Per reward factor (those with variables), the clusters it depends on
        once the policy has chosen the actions.

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.inference.clusters import default_clusters
    >>> m = dp.models.firefighting(3); pol = dp.random_policy(m, 2, seed=0)
    >>> net = FactoredNetwork(m, pol, default_clusters(m, pol))
    >>> net.scopes
    [(0, 1), (0, 1, 2), (1, 2, 3), (2, 3)]
    """

    def __init__(self, model, policy, clusters):
        self.model = model
        bound = policy.bind(model)
        self.clusters = tuple(tuple(c) for c in clusters)
        sizes = {v.name: v.size for v in model.variables_list()}
        sizes.update({v.name: v.size for v in bound.nodes})
        self.sizes = sizes
        self.cluster_of = {v: k for k, c in enumerate(self.clusters) for v in c}
        self.cluster_shapes = tuple(tuple(sizes[v] for v in c) for c in self.clusters)
        self.cluster_sizes = tuple(math.prod(s) for s in self.cluster_shapes)
        self.prior_owners = tuple((i, name) for i, name, part in bound.owners if part == "prior")
        self.step_owners = tuple((i, name) for i, name, part in bound.owners if part == "step")
        self.prior_slots = [Slot(f.inds, f.shape, f.name) for f in bound.prior]
        self.step_slots = [Slot(f.inds, f.shape, f.name) for f in bound.step]
        model_step = list(model.transitions) + list(model.observations)
        self._step_pool = ([_Node(f, f.children) for f in model_step]
                           + [_Node(s, f.children, ("step", j)) for j, (s, f) in enumerate(zip(self.step_slots,
                                                                                               bound.step))])
        self._initial_pool = ([_Node(f, f.children) for f in model.initial]
                              + [_Node(s, f.children, ("prior", j)) for j, (s, f) in enumerate(zip(self.prior_slots,
                                                                                                   bound.prior))])
        self._step_nodes = [len(model_step) + j for j in range(len(self.step_slots))]
        self._prior_nodes = [len(model.initial) + j for j in range(len(self.prior_slots))]
        self._defined = {id(pool): {c: k for k, node in enumerate(pool) for c in node.children}
                         for pool in (self._step_pool, self._initial_pool)}
        ranges = reward_ranges(model)
        # Constant rewards rescale to 0 and take no part.
        self.rewards = [(r, ranges[k][0]) for k, r in enumerate(model.rewards) if r.inds]
        self._rewards_hat: dict = {}
        self._build()

    # -- who influences what -------------------------------------------------------------
    def _reach(self, pool, targets, closure: str | None = None, within=None):
        """``(factor indices, clusters)``: the factors of ``pool`` that ``targets`` depend on and
        the clusters of the current-slice variables they start from; with ``closure``
        (``"all"`` or ``"current"``) also the policy factors (all, or the current-slice ones)
        whose parents those (or the variables ``within``) already give."""
        defined = self._defined[id(pool)]
        factors: set = set()
        clusters: set = set()
        seen: set = set()
        stack = list(targets)
        while stack:
            v = stack.pop()
            if v in seen:
                continue
            seen.add(v)
            k = defined.get(v)
            if k is not None:
                if k not in factors:
                    factors.add(k)
                    stack.extend(pool[k].parents)
            elif v in self.cluster_of:
                clusters.add(self.cluster_of[v])
            else:
                raise ValueError(f"variable {v!r} is defined by no factor of the network")
        if closure is not None:
            available = set(within) if within is not None else {v for c in clusters for v in self.clusters[c]}
            available |= {v for k in factors for v in pool[k].children}
            changed = True
            while changed:
                changed = False
                for k, node in enumerate(pool):
                    if (k in factors or node.slot is None or (closure == "current" and not node.current)
                            or not set(node.parents) <= available):
                        continue
                    factors.add(k)
                    available |= set(node.children)
                    changed = True
        return sorted(factors), sorted(clusters)

    def _mu_slot(self, c):
        return Slot(self.clusters[c], self.cluster_shapes[c], f"mu[{c}]")

    def _part(self, pool, factors, clusters, *, extras=(), constants=(), output=(), gradient=None):
        """Plan the contraction of ``pool[factors]``, ``constants``, the marginals of ``clusters``
        and the slots ``extras`` to ``output``; or, with ``gradient`` (``"policy"`` or
        ``"all"``), the gradient of its total by the policy slots (and the marginals)."""
        operands, spec, wrt, policy, mus = [], [], [], [], []
        for k in factors:
            node = pool[k]
            if node.slot is not None:
                if gradient:
                    wrt.append(len(operands))
                    policy.append(node.slot)
                spec.append(node.slot)
            operands.append(node.operand)
        operands += list(constants)
        for c in clusters:
            if gradient == "all":
                wrt.append(len(operands))
                mus.append(c)
            operands.append(self._mu_slot(c))
            spec.append(("mu", c))
        for k, extra in enumerate(extras):
            operands.append(extra)
            spec.append(("extra", k))
        present = {i for op in operands for i in op.inds}
        # Output variables no operand has: the result is constant along them.
        operands += [Factor(np.ones(self.sizes[base_name(i)]), [i]) for i in output if i not in present]
        if gradient:
            if not wrt:
                return _Part(Contraction(operands, ()), spec)
            return _Part(Gradient(operands, wrt), spec, policy, mus)
        return _Part(Contraction(operands, output), spec)

    def _build(self):
        step, initial, cl = self._step_pool, self._initial_pool, self.clusters
        order = [v for c in cl for v in c]
        # Forward: each cluster's next marginal from the current product, its gradient
        # against the next marginal's adjoint; the start and its gradient.
        self.forward, self.forward_grad, self.initial, self.initial_grad = [], [], [], []
        for c in range(len(cl)):
            targets = [next_name(v) for v in cl[c]]
            factors, clusters = self._reach(step, targets)
            self.forward.append(self._part(step, factors, clusters, output=targets))
            adjoint = Slot(targets, self.cluster_shapes[c], "lambda'")
            self.forward_grad.append(self._part(step, factors, clusters, extras=[adjoint], gradient="all"))
            factors, _ = self._reach(initial, cl[c])
            self.initial.append(self._part(initial, factors, (), output=cl[c]))
            self.initial_grad.append(self._part(initial, factors, (), extras=[Slot(cl[c], self.cluster_shapes[c],
                                                                                     "lambda")], gradient="policy"))
        # Rewards: with the actions chosen by the policy, over current interface variables;
        # their expectation under a product of marginals and its gradient; the gradient of
        # their occupancy-weighted sum by the action tables.
        self.reward_tables, self.scopes, self.scope_inds = [], [], []
        self.expect, self.expect_grad, self.reward_grad = [], [], []
        for r, _ in self.rewards:
            factors, _ = self._reach(step, [i for i in r.inds if i not in self.cluster_of])
            present = set(r.inds) | {i for k in factors for i in step[k].operand.inds}
            inds = tuple(v for v in order if v in present)
            self.reward_tables.append((self._part(step, factors, (), constants=[r], output=inds), inds))
            scope = tuple(sorted({self.cluster_of[v] for v in inds}))
            scope_inds = tuple(v for c in scope for v in cl[c])
            self.scopes.append(scope)
            self.scope_inds.append(scope_inds)
            table = Slot(inds, [self.sizes[v] for v in inds], "R^pi")
            operands = [self._mu_slot(c) for c in scope] + [table]
            spec = [("mu", c) for c in scope] + [("extra", 0)]
            self.expect.append(_Part(Contraction(operands, ()), spec))
            self.expect_grad.append(_Part(Gradient(operands, range(len(scope))), spec, (), scope))
            factors, _ = self._reach(step, r.inds, closure="current", within=scope_inds)
            occupancy = Slot(scope_inds, [self.sizes[v] for v in scope_inds], "Q")
            self.reward_grad.append(self._part(step, factors, (), extras=[occupancy, Slot(r.inds, r.shape, "R^")],
                                               gradient="policy"))
        # The occupancy of each policy factor's parents (a table's scale acts on the mass).
        self.step_parents = [self._parents(step, k) for k in self._step_nodes]
        self.prior_parents = [self._parents(initial, k) for k in self._prior_nodes]
        n_step, n_rewards = len(self.step_slots), len(self.rewards)
        reached = np.array([[("step", j) in p.policy for p in self.reward_grad] for j in range(n_step)],
                           dtype=bool).reshape(n_step, n_rewards)
        current = np.array([step[k].current for k in self._step_nodes], dtype=bool).reshape(n_step, 1)
        # The rewards whose expectation scales with a current-slice table without its part reaching it.
        self._reward_missed = (current & ~reached).astype(float)
        self._current = current[:, 0]

    def _parents(self, pool, k):
        parents = pool[k].parents
        if not parents:
            return None, ()
        factors, clusters = self._reach(pool, parents)
        return self._part(pool, factors, clusters, output=parents), parents

    # -- sizes ---------------------------------------------------------------------------
    def parts(self) -> list:
        """Every planned part (for size and memory estimates)."""
        out = list(self.forward) + list(self.forward_grad) + list(self.initial) + list(self.initial_grad)
        out += [p for p, _ in self.reward_tables] + list(self.expect) + list(self.expect_grad) + list(self.reward_grad)
        out += [p for p, _ in self.step_parents + self.prior_parents if p is not None]
        return out

    def scope_sizes(self) -> list:
        return [math.prod(self.sizes[v] for v in inds) for inds in self.scope_inds]

    def working_entries(self, steps: int) -> int:
        """Entries held at once by one E-step of ``steps`` forward steps: the stored marginals,
        the rewards' occupancies, adjoints and the largest intermediate (of a gradient: 3x)."""
        marginals = (steps + 8) * sum(self.cluster_sizes)
        scopes = 2 * sum(self.scope_sizes())
        return marginals + scopes + 6 * max((p.largest for p in self.parts()), default=0)

    # -- the policy's tables --------------------------------------------------------------
    def tables(self, policy) -> dict:
        """``{"prior": [...], "step": [...]}``: the arrays filling the policy slots."""
        cs = policy.controllers
        return {"prior": [cs[i].prior[name].data for i, name in self.prior_owners],
                "step": [cs[i].step[name].data for i, name in self.step_owners]}

    def rewards_pi(self, tables, span: float) -> list:
        """Each reward factor with the actions chosen by the policy, rescaled:
        ``(R_pi,r - Rmin_r) / span`` over its current interface variables."""
        return [(part(tables, ()) - lo) / span for (part, _), (_, lo) in zip(self.reward_tables, self.rewards)]

    def rewards_hat(self, span: float) -> list:
        """The rescaled reward factors' tables ``(R_r - Rmin_r) / span`` (kept per span)."""
        hat = self._rewards_hat.get(span)
        if hat is None:
            hat = self._rewards_hat[span] = [(r.data - lo) / span for r, lo in self.rewards]
        return hat

    # -- forward ---------------------------------------------------------------------------
    def _expected(self, tables, mu, rpi) -> np.ndarray:
        return np.array([float(part(tables, mu, t)) for part, t in zip(self.expect, rpi)])

    def trajectory(self, tables, rpi, gamma: float, keep: bool = True, tol: float = FORWARD_TOL):
        """The forward marginals ``mu_0 .. mu_T``, each step's expected rescaled rewards
        (one column per reward factor) and whether ``mu_T`` is a fixed point.

        The series weights are ``(1 - gamma) gamma^t`` for ``t < T`` and the tail
        ``gamma^T`` for ``mu_T`` (the marginals held from ``T`` on).  With ``keep``
        false only the last marginals are kept (a value needs no more).
        """
        mu = [m / m.sum() for m in (part(tables, ()) for part in self.initial)]
        mus, expected = [mu], [self._expected(tables, mu, rpi)]
        stationary = False
        tail = 1.0
        while True:
            poll()  # one long E-step honours the time limit and a stop request
            # Each marginal's mass is the product of its inputs' masses: a round-off
            # excess would compound (x3 per step with three inputs), so it is divided out.
            new = [m / m.sum() for m in (part(tables, mu) for part in self.forward)]
            moved = max(float(np.max(np.abs(a - b))) for a, b in zip(new, mu))
            mu = new
            tail *= gamma
            if keep:
                mus.append(mu)
            else:
                mus = [mu]
            expected.append(self._expected(tables, mu, rpi))
            if moved <= STATIONARY:
                stationary = True
                break
            if tail <= tol:
                break
        return mus, np.array(expected), stationary

    @staticmethod
    def weights(steps: int, gamma: float) -> np.ndarray:
        """The series weights of ``mu_0 .. mu_T`` (``T = steps``): ``(1 - gamma) gamma^t``, then the tail ``gamma^T``."""
        w = (1.0 - gamma) * gamma ** np.arange(steps + 1)
        w[-1] = gamma ** steps
        return w

    def likelihood(self, tables, span: float, gamma: float) -> float:
        """The forward likelihood ``L`` alone."""
        _, expected, _ = self.trajectory(tables, self.rewards_pi(tables, span), gamma, keep=False)
        return float(self.weights(len(expected) - 1, gamma) @ expected.sum(axis=1))

    # -- backward: adjoints and counts -----------------------------------------------------------
    def _expect_gradient(self, tables, mu, rpi) -> list:
        """``dE/dmu_c`` of the summed expected rescaled rewards, per cluster."""
        out = [np.zeros(s) for s in self.cluster_shapes]
        for part, t in zip(self.expect_grad, rpi):
            _, grads = part(tables, mu, t)
            for c, g in zip(part.mus, grads):
                out[c] += g
        return out

    def _vjp(self, tables, mu, adjoints, step_grads, scale: float = 1.0) -> list:
        """``J^T adjoints`` (per cluster) through one forward step from ``mu``; the policy's
        gradients times ``scale`` are added to ``step_grads`` (when given)."""
        out = [np.zeros(s) for s in self.cluster_shapes]
        for part, lam in zip(self.forward_grad, adjoints):
            _, grads = part(tables, mu, lam)
            n = len(part.policy)
            if step_grads is not None:
                for (_, j), g in zip(part.policy, grads[:n]):
                    step_grads[j] += scale * g
            for c, g in zip(part.mus, grads[n:]):
                out[c] += g
        return out

    def _stationary_adjoint(self, tables, mu, g, gamma: float) -> list:
        """``y = C(g + gamma J^T y)`` at the fixed point ``mu`` (``C`` centres): the shape of
        every adjoint of the stationary tail, by GMRES over the stacked clusters."""
        shapes = self.cluster_shapes
        cuts = np.cumsum([0] + list(self.cluster_sizes))

        def split(x):
            return [x[a:b].reshape(s) for a, b, s in zip(cuts[:-1], cuts[1:], shapes)]

        def stack(vs):
            return np.concatenate([v.reshape(-1) for v in vs])

        def matvec(x):
            y = split(x)
            return x - gamma * stack(_center(self._vjp(tables, mu, y, None), mu))

        rhs = stack(_center(g, mu))
        norm = float(np.linalg.norm(rhs))
        if norm == 0.0:
            return split(rhs)
        n = rhs.size
        A = spla.LinearOperator((n, n), matvec=matvec, dtype=float)
        x, info = spla.gmres(A, rhs, rtol=ADJOINT_TOL, atol=0.0, restart=min(n, 40), maxiter=10)
        residual = float(np.linalg.norm(rhs - matvec(x)))
        if not (np.all(np.isfinite(x)) and residual <= 10 * ADJOINT_TOL * norm):
            # The plain recursion converges like gamma^k: run it from GMRES's answer.
            limit = int(math.ceil(math.log(ADJOINT_TOL) / math.log(gamma))) + 10
            x = x if np.all(np.isfinite(x)) else rhs.copy()
            for _ in range(limit):
                x = rhs + (x - matvec(x))
            residual = float(np.linalg.norm(rhs - matvec(x)))
            if not residual <= 10 * ADJOINT_TOL * norm:
                raise SolveError(f"the factored engine's stationary adjoint over {n:,} entries (gamma {gamma:g}) "
                                 f"did not converge: residual {residual / norm:.3g} relative")
        return split(x)

    def counts(self, tables, span: float, gamma: float):
        """``(likelihood, prior_counts, step_counts)``: the forward likelihood and
        ``theta * dL/dtheta`` for every policy table (see the module notes)."""
        likelihood, prior_grads, step_grads = self.gradients(tables, span, gamma)
        prior_counts = [np.maximum(t * g, 0.0) for t, g in zip(tables["prior"], prior_grads)]
        step_counts = [np.maximum(t * g, 0.0) for t, g in zip(tables["step"], step_grads)]
        return likelihood, prior_counts, step_counts

    def gradients(self, tables, span: float, gamma: float):
        """``(likelihood, prior_grads, step_grads)``: the forward likelihood and ``dL/dtheta`` for
        every policy table, at every entry (zero ones too: what a choice not taken would be worth)."""
        rpi = self.rewards_pi(tables, span)
        mus, expected, stationary = self.trajectory(tables, rpi, gamma)
        T = len(mus) - 1
        w = self.weights(T, gamma)
        per_step = expected.sum(axis=1)
        future = np.cumsum((w * per_step)[::-1])[::-1]  # L_{>=t}
        likelihood = float(future[0])
        step_tables, prior_tables = tables["step"], tables["prior"]
        grads = [np.zeros_like(t) for t in step_tables]
        occupancy = [0.0] * len(step_tables)  # sum_t (mass weight) * occupancy of the parents
        scope_occupancy = [np.zeros([self.sizes[v] for v in inds]) for inds in self.scope_inds]

        def add_occupancy(mu, transition_weight, reward_weights):
            weights = transition_weight + self._reward_missed @ reward_weights
            for j, (part, _) in enumerate(self.step_parents):
                if weights[j] != 0.0:
                    occupancy[j] = occupancy[j] + weights[j] * (1.0 if part is None else part(tables, mu))

        def add_scopes(mu, weight):
            for k, scope in enumerate(self.scopes):
                product = np.ones(())
                for c in scope:
                    product = np.multiply.outer(product, mu[c])
                scope_occupancy[k] += weight * product

        # The tail, from T on (the marginals held at mu_T).
        mu = mus[T]
        g = self._expect_gradient(tables, mu, rpi)
        tail = w[T]
        add_scopes(mu, tail)
        if stationary:
            y = self._stationary_adjoint(tables, mu, g, gamma)
            lam = [(1.0 - gamma) * tail * v for v in y]  # lambda_T = w_T y, w_T = (1 - gamma) gamma^T
            self._vjp(tables, mu, y, grads, gamma * tail)  # sum_{t >= T} w_{t+1} = gamma^(T+1)
            add_occupancy(mu, gamma * tail / (1.0 - gamma) * per_step[T], tail * expected[T])
        else:  # the tail weight is below FORWARD_TOL: held constant, without dynamics
            lam = [tail * v for v in _center(g, mu)]
            add_occupancy(mu, 0.0, tail * expected[T])
        for t in range(T - 1, -1, -1):
            poll()
            mu = mus[t]
            back = self._vjp(tables, mu, lam, grads)
            g = self._expect_gradient(tables, mu, rpi)
            lam = _center([w[t] * a + b for a, b in zip(g, back)], mu)
            add_occupancy(mu, future[t + 1], w[t] * expected[t])
            add_scopes(mu, w[t])
        # The rewards' part of the action tables.
        for part, q, r_hat in zip(self.reward_grad, scope_occupancy, self.rewards_hat(span)):
            if part.policy:
                _, gs = part(tables, (), q, r_hat)
                for (_, j), gr in zip(part.policy, gs):
                    grads[j] += gr
        step_grads = []
        for j, gr in enumerate(grads):
            _, parents = self.step_parents[j]
            occ = occupancy[j]
            if not np.isscalar(occ):
                occ = align(occ, parents, self.step_slots[j].inds)
            step_grads.append(gr + occ)
        # The start: nu's counts from the first adjoints and the whole likelihood as mass.
        pgrads = [np.zeros_like(t) for t in prior_tables]
        for part, l0 in zip(self.initial_grad, lam):
            if part.policy:
                _, gs = part(tables, (), l0)
                for (_, j), gr in zip(part.policy, gs):
                    pgrads[j] += gr
        prior_grads = []
        for j, gr in enumerate(pgrads):
            part, parents = self.prior_parents[j]
            occ = likelihood if part is None else likelihood * align(part(tables, ()), parents,
                                                                     self.prior_slots[j].inds)
            prior_grads.append(gr + occ)
        return likelihood, prior_grads, step_grads
