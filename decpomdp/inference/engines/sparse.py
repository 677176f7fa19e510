"""The reachability-sparse engine for flat models (:mod:`decpomdp.inference.block_chain`).

Each agent's controller is seen as a Moore controller over its joint node
(:class:`MooreView`): the product of its action tables is ``pi(a | n)``, of
its node tables ``lam(n' | n, o)``, of its prior tables ``nu(n)``.  That
covers the paper's FSC, tied controllers (one object for several agents)
and factored-node controllers (several node variables); a controller whose
node update depends on its action, or whose action depends on its
observation, is not a Moore controller and the plan says so.  The counts of
each original table are the Moore counts summed over the entries that use
it (every Moore entry uses exactly one entry of each table).

In an EM run the engine's state (:class:`AnchorState`) keeps the incomplete
LU of a recent policy (the *anchor*, renewed every :data:`ANCHOR_EVERY`
E-steps, or sooner once the solves have taken :data:`STALE_STEPS` Krylov
steps more than they did on it) as the preconditioner of the message
solves, and the last E-step's solutions as their starting points; a lone
E-step uses the chain averaged over nodes instead.  Where the Krylov solves fail (long
horizons: discounts near 1) and the linear-solve layer falls back to a
sparse LU, the state remembers it and solves directly first until the next
anchor.  The state saves the anchor's tables and the starting points, so a
run resumed from a checkpoint refactorises the same matrix and follows the
uninterrupted trajectory bit for bit.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from ...controllers import ACTION, OBSERVATION
from ...dbn import Contraction, Factor, Slot, next_name
from ...files import check_memory, decode_floats, encode_floats, format_bytes, memory_limit
from ..block_chain import (DENSE_KERNEL_FILL, KERNEL_BYTES_PER_ENTRY, MAX_JOINT_ENTRIES, CoarseStates, IncompleteLU,
                           joint_model_sizes, kernel_stats, sparse_network)
from ..gains import GainsError, NodeGains
from ..linear import MESSAGE_TOL, VALUE_TOL, DiscountedSystem
from .base import Assessment, Engine, EStep, interface_sizes, register

#: The automatic choice takes the sparse engine when the kernel's nonzero
#: fraction is at most this ...
MAX_DENSITY = 0.05
#: ... or this for a factored state, where the dense engine's contractions of
#: the factors cost more than a flat model's, so the sparse engine pays off
#: at a denser kernel (``python benchmarks/em_speed.py`` times both engines).
MAX_DENSITY_FACTORED = 0.25
#: ... and the interface (states x joint nodes) has at least this many
#: entries (below it a dense LU is cheaper than the Krylov iterations) ...
MIN_SIZE = 300
#: ... or this many for a factored state.
MIN_SIZE_FACTORED = 100
#: A run's anchor is renewed at least every ``ANCHOR_EVERY`` E-steps
#: (``python benchmarks/preconditioners.py`` measures the steps against the age) ...
ANCHOR_EVERY = 25
#: ... and once the Krylov steps beyond the anchor's first E-step's, summed
#: over its E-steps, exceed this many: about what a new incomplete LU costs
#: in Krylov steps, so the anchor is renewed once the steps it no longer
#: saves would have paid for a new one (``python benchmarks/factored.py --exact``
#: times EM runs).
STALE_STEPS = 40


# -- controllers as Moore controllers over their joint node -----------------------------
def moore_reason(controller) -> str | None:
    """Why ``controller`` is not a Moore controller over its joint node (None if it is).

    Examples
    --------
    >>> import decpomdp as dp
    >>> moore_reason(dp.FSC.uniform(2, 3, 2)) is None
    True
    """
    roles = set(controller.nodes)
    nexts = {next_name(r) for r in roles}
    for name, table in controller.step.items():
        children = set(table.children)
        if children == {ACTION}:
            bad = [i for i in table.parents if i not in roles]
            if bad:
                return f"action table {name!r} depends on {bad} (not only on the current node)"
        elif children <= nexts:
            if ACTION in table.inds:
                return f"node table {name!r} depends on the action"
        else:
            return f"table {name!r} defines {sorted(children)}: neither the action alone nor next nodes"
    for name, table in controller.prior.items():
        if not set(table.inds) <= roles:
            return f"prior table {name!r} has indices outside the node roles"
    return None


class MooreView:
    """A controller structure seen as ``nu(n)``, ``pi(a | n)``, ``lam(n' | n, o)``
    over its joint node ``n`` (node roles in order, the first most significant).

    Parameters
    ----------
    controller : Controller
        Any controller of the structure (only its structure is used).
    actions, observations : int
        The agent's action and observation counts.

    Examples
    --------
    >>> import decpomdp as dp
    >>> c = dp.FSC.uniform(2, 3, 2)
    >>> view = MooreView(c, 3, 2)
    >>> [t.shape for t in view.tables(c)], view.identity
    ([(2,), (2, 3), (2, 2, 2)], True)
    """

    def __init__(self, controller, actions: int, observations: int):
        reason = moore_reason(controller)
        if reason is not None:
            raise ValueError(reason)
        self.roles = tuple(controller.nodes)
        self.role_sizes = tuple(int(controller.nodes[r]) for r in self.roles)
        self.size = math.prod(self.role_sizes)
        self.actions, self.observations = actions, observations
        sizes = dict(zip(self.roles, self.role_sizes))
        sizes.update({next_name(r): n for r, n in zip(self.roles, self.role_sizes)})
        sizes[ACTION], sizes[OBSERVATION] = actions, observations
        self._sizes = sizes
        self.action_names = [n for n, t in controller.step.items() if set(t.children) == {ACTION}]
        self.node_names = [n for n in controller.step if n not in self.action_names]
        self.prior_names = list(controller.prior)
        self.pi_inds = (*self.roles, ACTION)
        self.lam_inds = (*self.roles, OBSERVATION, *(next_name(r) for r in self.roles))
        self.nu_inds = self.roles
        fsc_like = (len(self.roles) == 1 and len(self.action_names) == 1 and len(self.node_names) == 1
                    and len(self.prior_names) == 1)
        self.identity = fsc_like and (
            controller.step[self.action_names[0]].inds == self.pi_inds
            and controller.step[self.node_names[0]].inds == self.lam_inds
            and controller.prior[self.prior_names[0]].inds == self.nu_inds)

        def flatten(tables, output):
            slots = [Slot(t.inds, t.shape, name) for name, t in tables]
            present = {i for t in slots for i in t.inds}
            ones = [Factor(np.ones(sizes[i]), [i]) for i in output if i not in present]
            return Contraction(slots + ones, output)

        self._pi = flatten([(n, controller.step[n]) for n in self.action_names], self.pi_inds)
        self._lam = flatten([(n, controller.step[n]) for n in self.node_names], self.lam_inds)
        self._nu = flatten([(n, controller.prior[n]) for n in self.prior_names], self.nu_inds)
        self._inds = {n: t.inds for n, t in controller.tables.items()}

    def tables(self, controller) -> tuple:
        """``(nu (N,), pi (N, A), lam (N, O, N))`` of ``controller``."""
        step, prior = controller.step, controller.prior
        if self.identity:
            return (prior[self.prior_names[0]].data, step[self.action_names[0]].data,
                    step[self.node_names[0]].data)
        N, A, O = self.size, self.actions, self.observations
        return (self._nu(*[prior[n].data for n in self.prior_names]).reshape(N),
                self._pi(*[step[n].data for n in self.action_names]).reshape(N, A),
                self._lam(*[step[n].data for n in self.node_names]).reshape(N, O, N))

    def _split(self, count, inds, names) -> dict:
        full = count.reshape([self._sizes[i] for i in inds])
        out = {}
        for name in names:
            target = self._inds[name]
            drop = tuple(k for k, i in enumerate(inds) if i not in target)
            summed = full.sum(axis=drop) if drop else full
            kept = [i for i in inds if i in target]
            out[name] = summed.transpose([kept.index(i) for i in target])
        return out

    def counts(self, nu, pi, lam) -> dict:
        """Each table's expected counts from the Moore tables' counts."""
        if self.identity:
            return {self.prior_names[0]: nu, self.action_names[0]: pi, self.node_names[0]: lam}
        out = self._split(nu, self.nu_inds, self.prior_names)
        out.update(self._split(pi, self.pi_inds, self.action_names))
        out.update(self._split(lam, self.lam_inds, self.node_names))
        return out


# -- the engine's state in a run ---------------------------------------------------------------
class AnchorState:
    """A run's preconditioning policy and warm starts between E-steps.

    Attributes
    ----------
    anchor : list of (nu, pi, lam) or None
        The Moore tables of the policy whose incomplete LU preconditions the solves.
    age : int
        E-steps done in the run.
    since : int
        E-steps done on this anchor.
    base : int
        Krylov steps (both solves) of the anchor's first E-step.
    excess : int
        Krylov steps beyond ``base`` summed over the E-steps on this anchor.
    gamma : float or None
    ilu : IncompleteLU or None
        The anchor's factors (rebuilt from ``anchor`` when restored).
    direct : bool
        Whether the last E-step's Krylov solves failed (solve directly first).
    guess : (x_b, x_a) or None
        The last E-step's solutions, the next solves' starting points.

    ``to_dict()`` keeps everything but the factors (the tables at repr
    precision, the guesses exactly as base64), so a restored run follows
    the uninterrupted trajectory bit for bit.
    """

    __slots__ = ("anchor", "age", "since", "base", "excess", "gamma", "ilu", "direct", "guess")

    def __init__(self, anchor=None, age: int = 0, gamma=None, ilu=None, direct: bool = False, guess=None,
                 since: int = 0, base: int = 0, excess: int = 0):
        self.anchor, self.age, self.gamma, self.ilu, self.direct = anchor, int(age), gamma, ilu, bool(direct)
        self.guess, self.since, self.base, self.excess = guess, int(since), int(base), int(excess)

    def stale(self, gamma) -> bool:
        """Whether the next E-step needs a new anchor: none yet, another
        discount, :data:`ANCHOR_EVERY` E-steps on this one, or more than
        :data:`STALE_STEPS` Krylov steps spent beyond its first E-step's
        (early in a run the policy moves fast and an old factorisation soon
        stops helping; a new one costs about that many steps)."""
        return (self.anchor is None or self.gamma != gamma or self.since >= ANCHOR_EVERY
                or self.excess > STALE_STEPS)

    def to_dict(self) -> dict:
        anchor = None if self.anchor is None else [
            {"nu": nu.tolist(), "pi": pi.tolist(), "lam": lam.tolist()} for nu, pi, lam in self.anchor]
        guess = None if self.guess is None else [encode_floats(x) for x in self.guess]
        return {"engine": "sparse", "age": self.age, "since": self.since, "base": self.base, "excess": self.excess,
                "gamma": self.gamma, "anchor": anchor, "direct": self.direct, "guess": guess}

    def __getstate__(self):
        # Sent to a worker process: the factors are rebuilt there.
        return (self.anchor, self.age, self.gamma, self.direct, self.guess, self.since, self.base, self.excess)

    def __setstate__(self, state):
        self.anchor, self.age, self.gamma, self.direct, self.guess, self.since, self.base, self.excess = state
        self.ilu = None


# -- the engine ------------------------------------------------------------------------------------
@register
class SparseEngine(Engine):
    """Models with a sparse kernel (a factored state flattened): the joint
    chain as a block-sparse matrix over reachable state pairs, messages by
    preconditioned Krylov solves.

    Examples
    --------
    >>> import decpomdp as dp
    >>> from decpomdp.inference.engines.general import DenseEngine
    >>> from decpomdp.inference.scale import reward_scale
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0); scale = reward_scale(m)
    >>> abs(SparseEngine(m, pol).value(pol, scale) - DenseEngine(m, pol).value(pol, scale)) < 1e-9
    True
    """

    name = "sparse"
    summary = "the flattened state: block-sparse joint chain over reachable state pairs, preconditioned Krylov solves"

    @classmethod
    def assess(cls, model, policy) -> Assessment:
        S, JA, JO = joint_model_sizes(model)
        if S * JA * S > MAX_JOINT_ENTRIES or JA * S * JO > MAX_JOINT_ENTRIES:
            return Assessment(False, False, f"joint tables of {max(S * JA * S, JA * S * JO):,} entries "
                                            f"> {MAX_JOINT_ENTRIES:,.0f}")
        for i, c in enumerate(policy.controllers):
            reason = moore_reason(c)
            if reason is not None:
                return Assessment(False, False, f"agent {model.agents[i].name}'s controller is not a Moore "
                                                f"controller: {reason}")
        stats = kernel_stats(model)
        states, nodes = interface_sizes(model, policy)
        size = states * nodes
        # The kernel (and at most DENSE_KERNEL_FILL times its entries as a dense
        # table), the block chain's blocks three times (the reused buffer, the
        # transpose, the anchor's) and its (node, pair, observation) table.
        need = (stats.entries * (KERNEL_BYTES_PER_ENTRY + 8 * DENSE_KERNEL_FILL)
                + 8 * stats.pairs * nodes * (3 * nodes + JO))
        limit, _ = memory_limit()
        if limit is not None and need > limit:
            return Assessment(False, False, f"the kernel and {stats.pairs:,} blocks of {nodes} x {nodes} would "
                                            f"need {format_bytes(need)}, more than the memory limit "
                                            f"{format_bytes(limit)}")
        flat = len(model.states) == 1
        what = "one state variable" if flat else f"{len(model.states)} state variables flattened"
        most, least = (MAX_DENSITY, MIN_SIZE) if flat else (MAX_DENSITY_FACTORED, MIN_SIZE_FACTORED)
        if stats.density > most:
            return Assessment(True, False, f"kernel density {stats.density:.3g} > {most:g}")
        if size < least:
            return Assessment(True, False, f"{size:,} interface entries < {least:,} (a dense LU is cheaper)")
        return Assessment(True, True, f"{what}, kernel density {stats.density:.3g} <= {most:g}, "
                                      f"{size:,} interface entries >= {least:,}")

    def __init__(self, model, policy):
        super().__init__(model, policy)
        self.views = [MooreView(c, a.action.size, a.observation.size)
                      for c, a in zip(policy.controllers, model.agents)]
        self.network = sparse_network(model, tuple(v.size for v in self.views))
        self._by_action = None
        # The chain's buffers, one set per thread: a cached engine may serve
        # several restarts at once in a threaded Dask worker.
        self._local = threading.local()

    def _chain(self, t):
        """``(P, P.T)`` of joint tables ``t`` in this thread's reused buffers
        (valid until this thread's next call)."""
        chain = self.network.chain
        workspace = getattr(self._local, "workspace", None)
        if workspace is None:
            workspace = self._local.workspace = chain.workspace()
        return chain.matrices(t, workspace)

    size_meanings = {"kernel nonzeros": "entries P(s', o | s, a) above zero, the sparse kernel's",
                     "reachable state pairs": "pairs (s, s') one step can reach: the joint chain's blocks"}

    def sizes(self) -> dict:
        k = self.network.kernel
        return {"kernel nonzeros": k.size, "reachable state pairs": self.network.chain.n_blocks}

    def moore_tables(self, policy) -> list:
        """Each agent's ``(nu, pi, lam)`` over its joint node."""
        return [v.tables(c) for v, c in zip(self.views, policy.controllers)]

    # -- solves ---------------------------------------------------------------------------
    def _system(self, P, PT, gamma, preconditioner, direct_first: bool = False) -> DiscountedSystem:
        net = self.network
        shape = (net.S, net.JN)
        methods = ("direct", "krylov", "fixed_point") if direct_first else ("krylov", "direct", "fixed_point")
        return DiscountedSystem(gamma, shape, lambda x: (P @ x.reshape(-1)).reshape(shape),
                                lambda x: (PT @ x.reshape(-1)).reshape(shape), matrix=lambda: P,
                                preconditioner=preconditioner, methods=methods)

    def _solver(self, moore, t, gamma, state):
        """The system for the Moore tables ``moore`` (joint tables ``t``) and
        the engine's state after this E-step."""
        net = self.network
        P, PT = self._chain(t)
        if state is None:
            return self._system(P, PT, gamma, CoarseStates(P, gamma)), None
        refresh = state.stale(gamma)
        if refresh:
            anchor, ilu = moore, IncompleteLU(P, gamma)
        else:
            anchor, ilu = state.anchor, state.ilu
            if ilu is None:  # restored from a checkpoint or sent to a worker: the same matrix again
                ilu = IncompleteLU(net.chain.matrices(net.tables(anchor))[0], gamma)
        # Direct first after the last E-step's Krylov solves failed, until the
        # next anchor (the caller updates the flag, the steps and the guesses
        # from the solves' reports).
        direct = state.direct and not refresh
        return (self._system(P, PT, gamma, ilu, direct_first=direct),
                AnchorState(anchor, state.age + 1, gamma, ilu, direct, state.guess,
                            since=1 if refresh else state.since + 1, base=0 if refresh else state.base,
                            excess=0 if refresh else state.excess))

    def messages(self, policy, scale, state=None, tol: float = MESSAGE_TOL):
        """``(joint tables, alpha^, beta^, likelihood, new state)`` over (S, JN).

        With ``A = I - gamma P``, ``A x_b = r`` and ``A^T x_a = s0`` solved to
        ``tol`` (:mod:`decpomdp.inference.linear`), the likelihood
        ``(1 - gamma) s0 . x_b`` is taken as the bilinear form
        ``(1 - gamma) (s0 . x_b + x_a . (r - A x_b))``, whose error is the
        product of the two solves' errors (about ``tol**2``).
        """
        net = self.network
        gamma = scale.gamma
        moore = self.moore_tables(policy)
        t = net.tables(moore)
        reward = net.reward_table(t, scale.rmin, scale.span)
        start = net.initial_table(t)
        solver, new_state = self._solver(moore, t, gamma, state)
        guess = (None, None) if new_state is None or new_state.guess is None else new_state.guess
        x_b = solver.values(reward, tol, guess[0])
        first = solver.report
        x_a = solver.occupancy(start, tol, guess[1])
        if new_state is not None:
            reports = (first, solver.report)
            new_state.direct = any(r.method == "direct" for r in reports)
            steps = sum(r.steps for r in reports if r.method == "krylov")
            if new_state.since == 1:
                new_state.base = steps
            new_state.excess += max(steps - new_state.base, 0)
            new_state.guess = (x_b, x_a)
        residual = first.residual  # reward - A x_b, from the accuracy check
        likelihood = (1 - gamma) * (float(np.sum(start * x_b)) + float(np.sum(x_a * residual)))
        # Both solutions are nonnegative ((I - gamma P)^-1 = sum_k gamma^k P^k
        # and the right-hand sides are); an iterative solve leaves round-off of
        # either sign where they are 0 (unreachable (state, node) pairs), which
        # would give negative counts.
        beta = (1 - gamma) * np.maximum(x_b, 0.0)
        alpha = (1 - gamma) * np.maximum(x_a, 0.0)
        return t, alpha, beta, likelihood, new_state

    def e_step(self, policy, scale, state=None) -> EStep:
        net = self.network
        t, alpha, beta, likelihood, new_state = self.messages(policy, scale, state)
        nu, pi, lam = net.expected_counts(t, alpha, beta, net.reward_hat(scale.rmin, scale.span), scale.gamma)
        counts = tuple(view.counts(nu[i], pi[i], lam[i]) for i, view in enumerate(self.views))
        return EStep(counts, likelihood, scale.value(likelihood), new_state)

    def node_gains(self, policy, scale, agent: int) -> NodeGains:
        """:class:`~decpomdp.inference.gains.NodeGains` of a Moore FSC agent against ``policy``.

        With the joint chain's messages, ``W[a, o, n, m] = sum_{s, s'} alpha^(s, n)
        K[(s, a), (s', o)] beta^(s', m)`` is the value of every joint step; the
        agent's gains are ``W`` (and the rewards and start values) with the
        other agents' tables summed in.
        """
        view = self.views[agent]
        if not view.identity:
            raise GainsError(f"agent {agent}: node gains need a Moore FSC (tables nu, pi, lam)")
        net = self.network
        S, JA, JO, JN = net.S, net.JA, net.JO, net.JN
        check_memory(8 * (JA * JO * JN * JN + S * JO * JN),
                     f"the node gains of model {self.model.name} ({JA} x {JO} x {JN} x {JN} joint steps)",
                     "use fewer controller nodes")
        t, alpha, beta, _, _ = self.messages(policy, scale)
        if self._by_action is None:
            K = net.kernel.matrix  # rows (s, a)
            self._by_action = [K[a::JA].T.tocsr() for a in range(JA)]  # (s', o) x s
        W = np.empty((JA, JO, JN, JN))
        for a, Kt in enumerate(self._by_action):
            W[a] = np.einsum("ton,tm->onm", (Kt @ alpha).reshape(S, JO, JN), beta)
        D = net.reward_hat(scale.rmin, scale.span).T @ alpha  # (JA, JN)
        B = net.kernel.b0 @ beta  # (JN,)
        moore = self.moore_tables(policy)
        N = len(moore)
        A = [f"a{j}" for j in range(N)]
        O = [f"o{j}" for j in range(N)]
        Nn = [f"n{j}" for j in range(N)]
        M = [f"m{j}" for j in range(N)]
        sizes = dict(zip(A, net.asizes)) | dict(zip(O, net.osizes)) | dict(zip(Nn, net.sizes)) | dict(zip(M, net.sizes))

        def others(table, inds, extra, output):
            operands = [Factor.unchecked(table.reshape([sizes[i] for i in inds]), inds)]
            for j in range(N):
                if j != agent:
                    operands += extra(j)
            return Contraction(operands, output)()

        def pi(j):
            return [Factor.unchecked(moore[j][1], [Nn[j], A[j]])]

        def lam(j):
            return [Factor.unchecked(moore[j][1], [Nn[j], A[j]]), Factor.unchecked(moore[j][2], [Nn[j], O[j], M[j]])]

        k = scale.gamma / (1 - scale.gamma)
        i = agent
        future = k * others(W, A + O + Nn + M, lam, [Nn[i], A[i], O[i], M[i]])
        reward = others(D, A + Nn, pi, [Nn[i], A[i]])
        start = others(B, Nn, lambda j: [Factor.unchecked(moore[j][0], [Nn[j]])], [Nn[i]])
        return NodeGains(reward, future, start)

    def value(self, policy, scale) -> float:
        net = self.network
        gamma = scale.gamma
        t = net.tables(self.moore_tables(policy))
        P, PT = self._chain(t)
        V = self._system(P, PT, gamma, CoarseStates(P, gamma)).values(net.reward_table(t), VALUE_TOL)
        return float(np.sum(net.initial_table(t) * V))

    def start(self) -> AnchorState:
        return AnchorState()

    def restore(self, doc):
        if doc is None or isinstance(doc, AnchorState):
            return doc
        if doc.get("engine") != "sparse":
            raise ValueError(f"not a sparse engine state: {doc.get('engine')!r}")
        anchor = doc.get("anchor")
        if anchor is not None:
            anchor = [(np.asarray(a["nu"], dtype=float), np.asarray(a["pi"], dtype=float),
                       np.asarray(a["lam"], dtype=float)) for a in anchor]
        shape = (self.network.S, self.network.JN)
        guess = doc.get("guess")
        if guess is not None:
            guess = tuple(decode_floats(x, shape, "the sparse engine state's guess") for x in guess)
        age = int(doc["age"])
        # States written before warm starts: the anchor was refreshed every ANCHOR_EVERY E-steps.
        return AnchorState(anchor, age, doc.get("gamma"), direct=doc.get("direct", False), guess=guess,
                           since=doc.get("since", age % ANCHOR_EVERY or ANCHOR_EVERY), base=doc.get("base", 0),
                           excess=doc.get("excess", 0))
