"""The reachability-sparse path for flat models (the paper's section 4.2.4).

For most benchmarks the combined transition-observation kernel
``P(s' | s, a) P(o | a, s')`` has only a few nonzero ``(s', o)`` per ``(s, a)``
(Mars rovers: 16,128 of 151 million entries).  The kernel is stored as a
sparse ``(s, a) x (s', o)`` matrix (:class:`SparseKernel2D`).  Per iteration:

* the joint controller tables (products of the agents' tables) are
  contracted by planned opt_einsum expressions (:class:`JointPolicyTables`);
* the joint chain ``P[(s, n), (s', m)]`` is assembled as a block-sparse
  matrix with one dense node-by-node block per reachable state pair
  (:class:`BlockChain`; needs scipy, extra ``[fast]``);
* the messages, ``(I - gamma P) beta = r`` and ``(I - gamma P^T) alpha = b0``,
  are solved by GMRES (:func:`gmres`), preconditioned in an EM run by the
  incomplete LU of a recent *anchor* policy (:class:`IncompleteLU`) and in a
  lone E-step by the chain averaged over nodes, solved exactly
  (:class:`CoarseStates`); :class:`ChainSolver` ties these together;
* the expected counts take one kernel product each way
  (:meth:`SparseNetwork.expected_counts`).

Without scipy the kernel products run on sorted entry lists and the messages
are solved by unpreconditioned GMRES over the kernel steps
(:meth:`SparseNetwork.backup`, :meth:`SparseNetwork.forward`), which are also
the reference the block chain is tested against.

Applies to models with one state variable and Moore FSC controllers; anything
else takes the general path of :mod:`decpomdp.inference.network`.
"""

from __future__ import annotations


import math

import numpy as np

from ..controllers import FSC
from ..models.flat import joint_tables
from .plans import Contraction, Slot


#: Use the sparse path when the kernel's nonzero fraction is below this.
MAX_DENSITY = 0.05
#: ... and the interface (states x joint nodes) has at least this many entries
#: (below it the dense LU is cheaper than the Krylov iterations).
MIN_SIZE = 300
#: Largest dense joint table flattened to find the kernel's entries.
MAX_JOINT_ENTRIES = 5e7


class SparseKernel:
    """Nonzero entries of ``T(s'|s,a) O(o|a,s')`` of a flat model.

    Attributes
    ----------
    s, s_next : (E,) int      state and next state of each entry
    actions, observations : (N, E) int   per-agent action and observation
    weight : (E,) float       ``T * O``
    density : float           E / (S * JA * S * JO)
    """

    def __init__(self, model):
        b0, T, O, R = joint_tables(model)
        S, JA, _ = T.shape
        JO = O.shape[2]
        self.b0, self.R = b0, R
        s, ja, s2 = np.nonzero(T)
        # For each (ja, s') the nonzero joint observations, expanded per T entry.
        o_rows, o_cols = np.nonzero(O.reshape(JA * S, JO))
        counts = np.bincount(o_rows, minlength=JA * S)
        starts = np.concatenate([[0], np.cumsum(counts)])
        row = ja * S + s2  # the observation row of each T entry
        reps = counts[row]
        entry = np.repeat(np.arange(s.size), reps)
        first = np.repeat(np.cumsum(reps) - reps, reps)  # where each T entry's block starts
        jo = o_cols[starts[row][entry] + (np.arange(entry.size) - first)]
        self.s = s[entry]
        self.s_next = s2[entry]
        ja_e = ja[entry]
        self.weight = T[s, ja, s2][entry] * O[ja_e, self.s_next, jo]
        asizes = [a.action.size for a in model.agents]
        osizes = [a.observation.size for a in model.agents]
        self.action_sizes, self.observation_sizes = asizes, osizes
        self.actions = np.array(np.unravel_index(ja_e, asizes))
        self.observations = np.array(np.unravel_index(jo, osizes))
        self.n_states = S
        self.size = self.s.size
        self.density = self.size / float(S * JA * S * JO)


def kernel(model, force: bool = False) -> SparseKernel | None:
    """The model's cached :class:`SparseKernel`, or None where the sparse path
    does not apply (``force``: build it for any flat model, e.g. to test)."""
    if force:
        return SparseKernel(model)
    cache = model.cache("sparse_kernel")
    if "kernel" in cache:
        return cache["kernel"]
    result = None
    if len(model.states) == 1 and model.n_agents >= 1:
        S = model.n_states
        JA = int(np.prod([a.action.size for a in model.agents]))
        JO = int(np.prod([a.observation.size for a in model.agents]))
        if S * JA * S <= MAX_JOINT_ENTRIES and JA * S * JO <= MAX_JOINT_ENTRIES:
            k = SparseKernel(model)
            result = k if k.density <= MAX_DENSITY else None
    cache["kernel"] = result
    return result


def applies(model, policy) -> bool:
    """True when the sparse path should be used for ``model`` and ``policy``."""
    if not all(isinstance(c, FSC) for c in policy.controllers):
        return False
    if kernel(model) is None:
        return False
    size = model.n_states * int(np.prod([c.size for c in policy.controllers]))
    return size >= MIN_SIZE


class SparseKernel2D:
    """``K[(s, ja), (s', jo)]`` for products both ways.

    Uses ``scipy.sparse`` CSR matrices when scipy is installed (optional
    extra ``[fast]``; 13x faster here), else sorted entry lists and
    ``numpy.add.reduceat``.
    """

    def __init__(self, k: SparseKernel, JA: int, JO: int, use_scipy: bool | None = None):
        rows = k.s * JA + np.ravel_multi_index(tuple(k.actions), k.action_sizes)
        cols = k.s_next * JO + np.ravel_multi_index(tuple(k.observations), k.observation_sizes)
        self.n_rows, self.n_cols = k.n_states * JA, k.n_states * JO
        self.by_row = self._sorted(rows, cols, k.weight)
        self.by_col = self._sorted(cols, rows, k.weight)
        self.csr = self.csr_t = None
        if use_scipy is not False:
            try:
                import scipy.sparse as sp
            except ImportError:
                if use_scipy:
                    raise
            else:
                self.csr = sp.csr_matrix((k.weight, (rows, cols)), shape=(self.n_rows, self.n_cols))
                self.csr_t = self.csr.T.tocsr()

    @staticmethod
    def _sorted(keys, others, weight):
        order = np.argsort(keys, kind="stable")
        uniq, starts = np.unique(keys[order], return_index=True)
        return uniq, starts, others[order], weight[order][:, None]

    def _apply(self, lists, x, n_out):
        uniq, starts, others, weight = lists
        out = np.zeros((n_out, x.shape[1]))
        out[uniq] = np.add.reduceat(weight * x[others], starts, axis=0)
        return out

    def dot(self, x):
        """``K @ x`` for ``x`` of shape (S*JO, M)."""
        if self.csr is not None:
            return self.csr @ x
        return self._apply(self.by_row, x, self.n_rows)

    def tdot(self, x):
        """``K.T @ x`` for ``x`` of shape (S*JA, M)."""
        if self.csr_t is not None:
            return self.csr_t @ x
        return self._apply(self.by_col, x, self.n_cols)


class BlockChain:
    """The joint chain ``P[(s, n), (s', m)]`` as block-sparse matrices, rebuilt per iteration.

    Only reachable state pairs ``(s, s')`` carry a block (Mars rovers: 3,040
    of 65,536), each a dense ``JN x JN`` table over (node, next node)::

        P[(s, n), (s', m)] = sum_{a, o} pi(a | n) K[(s, a), (s', o)] lam(m | n, o)

    Everything that depends only on the kernel's pattern (the pairs, which
    ``(pair, o)`` combinations occur, the transposed block order) is worked
    out once; an iteration costs one sparse product with the joint action
    table and one elementwise product with the joint node table.  A matrix
    product with the block matrix is then 3-4x cheaper than the kernel's
    three-step backup (:meth:`SparseNetwork.backup`, kept as the reference),
    and preconditioned GMRES needs about 20 of them per message (Mars rovers,
    3 nodes).  Needs ``scipy.sparse``.
    """

    def __init__(self, k: SparseKernel, JA: int, JO: int, JN: int):
        import scipy.sparse as sp

        self._sp = sp
        S = k.n_states
        self.S, self.JN, self.JO = S, JN, JO
        ja = np.ravel_multi_index(tuple(k.actions), k.action_sizes)
        jo = np.ravel_multi_index(tuple(k.observations), k.observation_sizes)
        pair_key = k.s * S + k.s_next  # sorted by s, then s' (block-row order)
        pairs, pair_of_entry = np.unique(pair_key, return_inverse=True)
        combos, combo_of_entry = np.unique(pair_of_entry * JO + jo, return_inverse=True)
        self.combo_obs = combos % JO
        combo_pair = combos // JO
        # Combinations are sorted by pair: the first of each pair starts its segment.
        self.combo_starts = np.flatnonzero(np.r_[True, combo_pair[1:] != combo_pair[:-1]])
        self.single = combos.size == pairs.size  # one observation per pair: no segment sums
        self.weights = sp.csr_matrix((k.weight, (combo_of_entry, ja)), shape=(combos.size, JA))
        rows, cols = pairs // S, pairs % S
        self.indices = cols.astype(np.int32)
        self.indptr = np.searchsorted(rows, np.arange(S + 1)).astype(np.int32)
        order_t = np.lexsort((rows, cols))  # the transpose's blocks, by s' then s
        self.order_t = order_t
        self.indices_t = rows[order_t].astype(np.int32)
        self.indptr_t = np.searchsorted(cols[order_t], np.arange(S + 1)).astype(np.int32)
        self.n_blocks = pairs.size

    def blocks(self, t: "JointPolicyTables"):
        """``(n_blocks, JN, JN)``: each reachable pair's table ``[n, m]``."""
        c = self.weights @ t.pi  # [(pair, o), n] = sum_a K pi
        lam = t.lam.reshape(self.JN, self.JO, self.JN).transpose(1, 2, 0)  # [o, n, m]
        g = c[:, :, None] * lam[self.combo_obs]
        return g if self.single else np.add.reduceat(g, self.combo_starts, axis=0)

    def matrices(self, t: "JointPolicyTables"):
        """``(P, P.T)`` as ``scipy.sparse.bsr_matrix`` over the flattened (S, JN) interface."""
        data = np.ascontiguousarray(self.blocks(t))  # scipy would copy a strided one every product
        shape = (self.S * self.JN,) * 2
        bsr = self._sp.bsr_matrix
        forward = bsr((data, self.indices, self.indptr), shape=shape)
        data_t = np.ascontiguousarray(data[self.order_t].transpose(0, 2, 1))
        return forward, bsr((data_t, self.indices_t, self.indptr_t), shape=shape)


class CoarseStates:
    """The chain averaged over joint nodes: ``(I - gamma Pc)`` with
    ``Pc[s, s'] = (1/JN) sum_{n, m} P[(s, n), (s', m)]``, factorised once.

    The slow modes of the joint chain (Mars rovers: the 25 eigenvalues above
    0.6 of a random 3-node policy) lie almost wholly in the vectors that are
    constant over nodes (98.7% or more of each of the 12 leading
    eigenvectors' norm), so solving that subspace exactly halves GMRES's
    steps (37 to 18; ``python benchmarks/gmres_steps.py --eig``).  The two-level right
    preconditioner is ``M = Pr Ac^-1 R + (I - Pr R)``, ``R`` the average over
    nodes and ``Pr`` the copy to every node; ``M`` is invertible for any
    policy (``Ac`` is, for ``gamma < 1``), so GMRES converges whatever the
    subspace catches.  The transposed system uses ``Ac^T`` (the Galerkin
    coarse operator of ``A^T``) with the same factors.
    """

    #: Dense LU up to this many states, sparse LU above.
    DENSE_MAX = 600

    def __init__(self, matrix, gamma: float):
        S, JN = matrix.shape[0] // matrix.blocksize[0], matrix.blocksize[0]
        sums = matrix.data.reshape(matrix.data.shape[0], -1).sum(axis=1) * (gamma / JN)
        rows = np.repeat(np.arange(S), np.diff(matrix.indptr))
        self._average = np.full(JN, 1.0 / JN)
        if S <= self.DENSE_MAX:
            # LAPACK directly: the solve runs once per GMRES step, and the
            # scipy.linalg wrappers' checks cost more than its arithmetic.
            from scipy.linalg.lapack import dgetrf, dgetrs

            coarse = np.eye(S, order="F")
            coarse[rows, matrix.indices] -= sums  # (s, s') pairs are unique
            lu, piv, info = dgetrf(coarse, overwrite_a=1)
            if info != 0:  # cannot happen for gamma < 1 (diagonally dominant)
                raise np.linalg.LinAlgError(f"coarse chain matrix is singular (LAPACK info {info})")
            self._solve = lambda c, trans: dgetrs(lu, piv, c, trans=trans)[0]
        else:
            import scipy.sparse as sp
            import scipy.sparse.linalg as spla

            coarse = sp.identity(S, format="csc") - sp.csc_matrix((sums, (rows, matrix.indices)), shape=(S, S))
            lu = spla.splu(coarse)
            self._solve = lambda c, trans: lu.solve(c, trans="T" if trans else "N")

    def apply(self, y, transpose: bool = False):
        """``M y`` (or the transposed system's ``M``) for ``y`` of shape (S, JN)."""
        mean = y @ self._average
        return y + (self._solve(mean, 1 if transpose else 0) - mean)[:, None]


class IncompleteLU:
    """An incomplete LU factorisation of ``I - gamma P`` of an *anchor* policy,
    as the preconditioner for the policies of the following EM iterations.

    Once controllers are nearly deterministic the joint chain is nearly a
    set of cycles, whose slow modes are not constant over nodes: the
    coarse-state preconditioner stops helping (Mars rovers, 3 nodes, after
    2,000 iterations: 40 GMRES steps with it, 41 without; box pushing: 40
    against 18), while an ILU cuts the steps to 7.  Factorising costs 20-30
    ms there (two or three E-steps), but the factors of a policy 25
    iterations old still give 8-14 steps, so a run refactorises only every
    few iterations (see :data:`decpomdp.em.run.ANCHOR_EVERY`).
    ``scipy.sparse.linalg.spilu`` with ``drop_tol=1e-3``, ``fill_factor=5``:
    1e-2 (fill factor 3) keeps 40% of the fill but needs 14-17 steps; 1e-4
    (10) saves 1-2 steps for 50% more fill.  All measured by
    ``python benchmarks/gmres_steps.py [--drop-tol D --fill-factor F]``.
    """

    DROP_TOL = 1e-3
    FILL_FACTOR = 5

    def __init__(self, matrix, gamma: float):
        import scipy.sparse as sp
        import scipy.sparse.linalg as spla

        n = matrix.shape[0]
        system = (sp.identity(n, format="csc") - gamma * matrix.tocsc()).tocsc()
        self._ilu = spla.spilu(system, drop_tol=self.DROP_TOL, fill_factor=self.FILL_FACTOR)

    def apply(self, y, transpose: bool = False):
        """``(LU)^-1 y`` (``(LU)^-T y`` for the transposed system), ``y`` of shape (S, JN)."""
        return self._ilu.solve(y.reshape(-1), trans="T" if transpose else "N").reshape(y.shape)


class ChainSolver:
    """Solves ``(I - gamma P) x = b`` (values) and ``(I - gamma P^T) x = b``
    (occupancies) on (S, JN) arrays by GMRES, with an optional preconditioner
    (:class:`CoarseStates` or :class:`IncompleteLU`: anything with
    ``apply(y, transpose)``).

    ``backup(x)`` is ``P x`` and ``forward(x)`` is ``P^T x``, both on (S, JN) arrays.

    Examples
    --------
    >>> import numpy as np, decpomdp as dp
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> net = compile_sparse(m, pol, force=True); t = net.tables(pol)
    >>> V = net.solver(t, 0.9).values(net.reward_table(t))  # (I - 0.9 P) V = R_pi
    >>> bool(abs(np.sum(net.initial_table(t) * V) - dp.evaluate(m, pol, discount=0.9)) < 1e-9)
    True
    """

    def __init__(self, gamma, shape, backup, forward, preconditioner=None):
        self.gamma, self.shape, self.preconditioner = gamma, shape, preconditioner
        self._backup, self._forward = backup, forward

    def _solve(self, step, b, tol, transpose):
        gamma = self.gamma
        apply = (lambda x: x - gamma * step(x))
        M = self.preconditioner
        precondition = None if M is None else (lambda y: M.apply(y, transpose))
        return gmres(apply, b.reshape(self.shape), tol=tol, precondition=precondition)

    def operator(self, x):
        """``(I - gamma P) x``."""
        return x - self.gamma * self._backup(x)

    def values(self, b, tol: float = 1e-12):
        """``x`` with ``x - gamma P x = b``: discounted sums of ``b`` along the chain."""
        return self._solve(self._backup, b, tol, False)

    def occupancy(self, b, tol: float = 1e-12):
        """``x`` with ``x - gamma P^T x = b``: discounted occupancies from ``b``."""
        return self._solve(self._forward, b, tol, True)


class JointPolicyTables:
    """One iteration's joint controller tables (the sparse path works on the joint node).

    Attributes
    ----------
    pi : (JA, JN)        ``prod_i pi_i(a_i | n_i)``
    lam : (JN, JO * JN)  ``prod_i lam_i(m_i | n_i, o_i)`` indexed ``[m, (o, n)]``
    nu : (JN,)           ``prod_i nu_i(n_i)``
    """

    __slots__ = ("pi", "lam", "nu")

    def __init__(self, pi, lam, nu):
        self.pi, self.lam, self.nu = pi, lam, nu


class SparseNetwork:
    """Message steps and expected counts with the kernel as a sparse matrix.

    The interface is ``(s, joint node)`` flattened to (S, JN).  A backup is
    ``V @ lam`` (dense product into ``W[(s', o), n]``), the sparse kernel
    product into ``U[(s, a), n]``, and a weighted sum with the joint action
    table; a forward step runs the pieces in reverse.  The joint tables are
    products of the agents' tables, contracted once per iteration by planned
    opt_einsum expressions.
    """

    def __init__(self, model, policy, k: SparseKernel | None = None):
        k = kernel(model) if k is None else k
        self.model, self.kernel = model, k
        N = len(policy.controllers)
        self.sizes = tuple(c.size for c in policy.controllers)
        self.n_agents = N
        self.asizes, self.osizes = tuple(k.action_sizes), tuple(k.observation_sizes)
        self.JA, self.JO, self.JN = (int(np.prod(x)) for x in (self.asizes, self.osizes, self.sizes))
        self.S = k.n_states
        self.matrix = SparseKernel2D(k, self.JA, self.JO)
        n = [f"n{i}" for i in range(N)]
        m = [f"m{i}" for i in range(N)]
        a = [f"a{i}" for i in range(N)]
        o = [f"o{i}" for i in range(N)]
        self._joint_pi = Contraction(
            [Slot([n[i], a[i]], (self.sizes[i], self.asizes[i]), f"pi{i}") for i in range(N)], [*a, *n])
        self._joint_lam = Contraction(
            [Slot([n[i], o[i], m[i]], (self.sizes[i], self.osizes[i], self.sizes[i]), f"lam{i}")
             for i in range(N)], [*m, *o, *n])
        self._joint_nu = Contraction([Slot([n[i]], (self.sizes[i],), f"nu{i}") for i in range(N)], n)
        self._anchor = None  # (anchor policy, gamma, IncompleteLU) of the last anchored solve
        try:
            self.chain = BlockChain(k, self.JA, self.JO, self.JN)
        except ImportError:  # scipy is the optional extra [fast]
            self.chain = None

    # -- tables -------------------------------------------------------------------
    def tables(self, policy) -> JointPolicyTables:
        cs = policy.controllers
        return JointPolicyTables(
            self._joint_pi(*[c.pi for c in cs]).reshape(self.JA, self.JN),
            self._joint_lam(*[c.lam for c in cs]).reshape(self.JN, self.JO * self.JN),
            self._joint_nu(*[c.nu for c in cs]).reshape(self.JN),
        )

    def reward_hat(self, rmin: float = 0.0, span: float = 1.0):
        """``(R(s, ja) - rmin) / span`` as (S, JA)."""
        return (self.kernel.R.reshape(self.S, self.JA) - rmin) / span

    def reward_table(self, t: JointPolicyTables, rmin: float = 0.0, span: float = 1.0):
        return self.reward_hat(rmin, span) @ t.pi

    def initial_table(self, t: JointPolicyTables):
        return np.outer(self.kernel.b0, t.nu)

    # -- message steps ------------------------------------------------------------------
    def _pull(self, t, V):
        """``U[(s, a), n] = sum_{s', o, m} K lam V`` as (S, JA, JN)."""
        W = (V @ t.lam).reshape(self.S * self.JO, self.JN)
        return self.matrix.dot(W).reshape(self.S, self.JA, self.JN)

    def _push(self, t, alpha):
        """``Y[s', (o, n)] = sum_{s, a} alpha pi K`` as (S, JO * JN)."""
        U = (alpha[:, None, :] * t.pi[None]).reshape(self.S * self.JA, self.JN)
        return self.matrix.tdot(U).reshape(self.S, self.JO * self.JN)

    def solver(self, t, gamma: float, blocks: bool | None = None, anchor=None, policy=None) -> "ChainSolver":
        """The :class:`ChainSolver` of ``(I - gamma P)`` for tables ``t``.

        ``blocks``: products with the block-sparse chain (:class:`BlockChain`,
        the default where scipy is installed), or ``False`` for the kernel
        steps :meth:`backup` and :meth:`forward` without a preconditioner (the
        numpy-only path).  The block path is preconditioned by the
        :class:`IncompleteLU` of ``anchor`` (a :class:`JointPolicy`; its
        factors are kept until another anchor comes) or, without one, by
        :class:`CoarseStates`.  ``policy``: the policy of ``t``, if known (an
        anchor that is this policy reuses its chain).
        """
        if blocks is None:
            blocks = self.chain is not None
        if not blocks:
            return ChainSolver(gamma, (self.S, self.JN), lambda x: self.backup(t, x),
                               lambda x: self.forward(t, x))
        chain = self.chain if self.chain is not None else BlockChain(self.kernel, self.JA, self.JO, self.JN)
        P, PT = chain.matrices(t)
        shape = (self.S, self.JN)
        if anchor is None:
            preconditioner = CoarseStates(P, gamma)
        else:
            held = self._anchor
            # Identity, not equality: the run holds the anchor object, and a
            # policy read back from a checkpoint is factorised afresh (same bits).
            if held is None or held[0] is not anchor or held[1] != gamma:
                A = P if anchor is policy else chain.matrices(self.tables(anchor))[0]
                held = self._anchor = (anchor, gamma, IncompleteLU(A, gamma))
            preconditioner = held[2]
        return ChainSolver(gamma, shape, lambda x: (P @ x.reshape(-1)).reshape(shape),
                           lambda x: (PT @ x.reshape(-1)).reshape(shape), preconditioner)

    def backup(self, t, V):
        """``(P V)(s, n) = sum P(s', n' | s, n) V(s', n')`` on (S, JN) arrays."""
        return np.einsum("san,an->sn", self._pull(t, V), t.pi)

    def forward(self, t, alpha):
        """``alpha'(s', n') = sum alpha(s, n) P(s', n' | s, n)`` on (S, JN) arrays."""
        return self._push(t, alpha) @ t.lam.T

    # -- expected counts -------------------------------------------------------------
    def _per_agent(self, joint, shape, axes_of):
        """Sum a joint count over the other agents' axes."""
        joint = joint.reshape(shape)
        out = []
        for i in range(self.n_agents):
            keep = axes_of(i)
            drop = tuple(ax for ax in range(joint.ndim) if ax not in keep)
            out.append(joint.sum(axis=drop))
        return out

    def expected_counts(self, t, alpha, beta, reward_hat, gamma):
        """``(nu_counts, pi_counts, lam_counts)`` per agent, shaped like the FSC tables.

        Joint counts (joint table times the derivative of the one-slice
        network) summed over the other agents' indices equal each agent's
        count (see :mod:`decpomdp.inference.counts`).
        """
        N = self.n_agents
        k = gamma / (1 - gamma)
        C = beta.T @ self._push(t, alpha)  # [m, (o, n)]
        lam_joint = k * t.lam * C
        D = np.einsum("sn,san->an", alpha, k * self._pull(t, beta)) + reward_hat.T @ alpha
        pi_joint = t.pi * D
        nu_joint = t.nu * (self.kernel.b0 @ beta)
        sizes, asizes, osizes = self.sizes, self.asizes, self.osizes
        # Kept axes come out in sorted order: (m_i, o_i, n_i) and (a_i, n_i).
        lam = [x.transpose(2, 1, 0) for x in
               self._per_agent(lam_joint, (*sizes, *osizes, *sizes), lambda i: (i, N + i, 2 * N + i))]
        pi = self._per_agent(pi_joint, (*asizes, *sizes), lambda i: (i, N + i))
        nu = self._per_agent(nu_joint, sizes, lambda i: (i,))
        return nu, [p.T for p in pi], lam

def compile_sparse(model, policy, force: bool = False) -> SparseNetwork:
    """The cached :class:`SparseNetwork` for ``model`` and the controllers' sizes."""
    per_model = model.cache("sparse_networks")
    key = (tuple(c.size for c in policy.controllers), force)
    if key not in per_model:
        per_model[key] = SparseNetwork(model, policy, kernel(model, force=force))
    return per_model[key]




def gmres(apply, b, x0=None, tol: float = 1e-12, restart: int = 60, max_restarts: int = 100,
          precondition=None):
    """Solve ``apply(x) = b`` by restarted GMRES (numpy only).

    Arnoldi with classical Gram-Schmidt, repeated when the first pass lost
    more than half the vector's norm (the DGKS criterion, stable and mostly
    one pass); Givens rotations on Python floats for the residual (the
    per-step bookkeeping is scalar, numpy calls would cost more than the
    arithmetic); stops when the residual's 2-norm is below
    ``tol * max(1, |b|_max)``.

    ``precondition`` (a function ``M``) preconditions on the right: GMRES
    runs on ``y -> apply(M(y))`` and returns ``x = M(y)``, so the residual
    it minimises, and the stopping test, are those of the original system.

    Examples
    --------
    >>> import numpy as np
    >>> A = np.array([[2.0, 1.0], [0.5, 3.0]])
    >>> x = gmres(lambda v: A @ v, np.array([1.0, 2.0]))
    >>> bool(np.allclose(A @ x, [1.0, 2.0]))
    True
    """
    shape = b.shape
    b = b.reshape(-1)
    n = b.size
    restart = min(restart, n)
    x = np.zeros_like(b) if x0 is None else x0.reshape(-1).copy()
    threshold = tol * max(1.0, float(np.max(np.abs(b))))
    for _ in range(max_restarts):
        r = b - apply(x.reshape(shape)).reshape(-1)
        beta = math.sqrt(float(r @ r))
        if beta <= threshold:
            return x.reshape(shape)
        Q = np.empty((restart + 1, n))
        Q[0] = r / beta
        cs, sn, g, columns = [], [], [beta], []
        for j in range(restart):
            q = Q[j] if precondition is None else precondition(Q[j].reshape(shape)).reshape(-1)
            v = apply(q.reshape(shape)).reshape(-1)
            basis = Q[: j + 1]
            before = math.sqrt(float(v @ v))
            h = basis @ v
            v = v - h @ basis
            norm = math.sqrt(float(v @ v))
            if norm < 0.5 * before:  # cancellation: orthogonalise again
                h2 = basis @ v
                v = v - h2 @ basis
                h = h + h2
                norm = math.sqrt(float(v @ v))
            col = h.tolist() + [norm]
            for i in range(j):  # earlier rotations
                a, c = col[i], col[i + 1]
                col[i], col[i + 1] = cs[i] * a + sn[i] * c, -sn[i] * a + cs[i] * c
            denom = math.hypot(col[j], col[j + 1])
            c, s = (1.0, 0.0) if denom == 0 else (col[j] / denom, col[j + 1] / denom)
            cs.append(c)
            sn.append(s)
            col[j] = denom
            columns.append(col[: j + 1])
            g.append(-s * g[j])
            g[j] = c * g[j]
            if abs(g[j + 1]) <= threshold or norm == 0 or j + 1 == restart:
                break
            Q[j + 1] = v / norm
        k = len(columns)
        R = np.zeros((k, k))
        for i, col in enumerate(columns):
            R[: len(col), i] = col
        y = np.linalg.solve(R, np.array(g[:k]))
        step = y @ Q[:k]
        x = x + (step if precondition is None else precondition(step.reshape(shape)).reshape(-1))
    raise RuntimeError("GMRES did not converge")


#: GMRES tolerance of the E-step's messages: the residual's 2-norm relative to
#: ``max(1, |b|_max)``.  The counts carry errors of about this size (relative);
#: the likelihood is corrected to second order (see :func:`sparse_messages`).
#: Measured on Mars rovers, 3 nodes, after 2,000 iterations: 1e-12 takes 47
#: GMRES steps per message, 1e-10 takes 40 (``benchmarks/gmres_steps.py --tol``).
MESSAGE_TOL = 1e-10


def sparse_messages(model, policy, scale, tol: float = MESSAGE_TOL, force: bool = False, anchor=None):
    """``(network, tables, alpha^, beta^, likelihood)`` on the sparse path, over (S, JN).

    ``anchor``: a policy whose incomplete LU preconditions the solves (see
    :meth:`SparseNetwork.solver`); it changes the rounding, not the solution.

    With ``A = I - gamma P``, ``A x_b = r`` and ``A^T x_a = s0`` solved to
    ``tol``, the likelihood ``(1 - gamma) s0 . x_b`` is taken as the bilinear
    form ``(1 - gamma) (s0 . x_b + x_a . (r - A x_b))``, whose error is the
    product of the two solves' errors (about ``tol**2``) instead of ``tol``.
    """
    net = compile_sparse(model, policy, force)
    gamma = scale.gamma
    t = net.tables(policy)
    reward = net.reward_table(t, scale.rmin, scale.span)
    start = net.initial_table(t)
    solver = net.solver(t, gamma, anchor=anchor, policy=policy)
    x_b = solver.values(reward, tol)
    x_a = solver.occupancy(start, tol)
    likelihood = (1 - gamma) * (float(np.sum(start * x_b)) + float(np.sum(x_a * (reward - solver.operator(x_b)))))
    # Both solutions are nonnegative ((I - gamma P)^-1 = sum_k gamma^k P^k and
    # the right-hand sides are); GMRES leaves round-off of either sign where
    # they are 0 (unreachable (state, node) pairs, spread there by the coarse
    # correction), which would give negative counts and, once an unreachable
    # row's counts are all round-off, negative probabilities.
    beta = (1 - gamma) * np.maximum(x_b, 0.0)
    alpha = (1 - gamma) * np.maximum(x_a, 0.0)
    return net, t, alpha, beta, likelihood


def sparse_e_step(model, policy, scale, force: bool = False, tol: float = MESSAGE_TOL, anchor=None) -> tuple:
    """Pooled expected counts and the likelihood on the sparse path.

    Returns ``(counts, likelihood)`` with ``counts[(id(controller), name)]``;
    ``tol`` and ``anchor`` as in :func:`sparse_messages`.
    """
    net, t, alpha, beta, likelihood = sparse_messages(model, policy, scale, tol=tol, force=force, anchor=anchor)
    nu, pi, lam = net.expected_counts(t, alpha, beta, net.reward_hat(scale.rmin, scale.span), scale.gamma)
    counts: dict = {}
    for i, c in enumerate(policy.controllers):
        for name, table, grad in (("nu", c.nu, nu[i]), ("pi", c.pi, pi[i]), ("lam", c.lam, lam[i])):
            key = (id(c), name)
            counts[key] = counts[key] + grad if key in counts else grad
    return counts, likelihood


def sparse_value(model, policy, gamma: float, force: bool = False) -> float:
    """Exact ``V(b0)`` on the sparse path (GMRES on ``(I - gamma P) V = R_pi``)."""
    net = compile_sparse(model, policy, force)
    t = net.tables(policy)
    V = net.solver(t, gamma).values(net.reward_table(t), tol=1e-13)
    return float(np.sum(net.initial_table(t) * V))
