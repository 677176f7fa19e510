"""The reachability-sparse joint chain of flat models (the paper's section 4.2.4).

For most benchmarks the combined transition-observation kernel
``P(s' | s, a) P(o | a, s')`` has only a few nonzero ``(s', o)`` per ``(s, a)``
(Mars rovers: 16,128 of 151 million entries).  The kernel is kept as a
sparse ``(s, a) x (s', o)`` matrix (:class:`SparseKernel`).  Per iteration:

* each agent's controller is seen as a Moore controller over its joint node
  (``nu(n)``, ``pi(a | n)``, ``lam(n' | n, o)``), and the joint tables, products of
  the agents' tables, are contracted by planned expressions (:class:`JointTables`);
* the joint chain ``P[(s, n), (s', m)]`` is assembled as a block-sparse
  matrix with one dense node-by-node block per reachable state pair
  (:class:`BlockChain`);
* the messages, ``(I - gamma P) beta = r`` and ``(I - gamma P^T) alpha = b0``,
  are solved by the linear-solve layer (:mod:`decpomdp.inference.linear`:
  preconditioned Krylov, falling back to a sparse LU), with the chain
  averaged over nodes (:class:`CoarseStates`) or the incomplete LU of a
  recent policy (:class:`IncompleteLU`) as preconditioner;
* the expected counts take one kernel product each way
  (:meth:`SparseNetwork.expected_counts`).

The kernel's three-step backup and forward steps (:meth:`SparseNetwork.backup`,
:meth:`SparseNetwork.forward`) are the reference the block chain is tested
against.  ``python benchmarks/preconditioners.py`` measures the preconditioners.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..dbn import Contraction, Slot
from ..files import check_memory
from ..models import joint_tables
from ..models.cache import per_model
from ..lazy import lazy_module

sp = lazy_module("scipy.sparse")
spla = lazy_module("scipy.sparse.linalg")
lapack = lazy_module("scipy.linalg.lapack")

#: Largest dense joint table flattened to find the kernel's entries.
MAX_JOINT_ENTRIES = 2e7
#: Bytes per kernel entry as built (indices, weights, two CSR matrices, temporaries).
KERNEL_BYTES_PER_ENTRY = 80
#: The block chain sums over observations through a dense (pair, observation)
#: table when it has at most this many times the combinations that occur ...
DENSE_OBS_FILL = 4
#: ... and over actions too, through a dense (action, pair, observation)
#: table, when that has at most this many times the kernel's entries (fire
#: fighting with 3 agents: 4.7): a dense product costs far less per entry
#: than a sparse product and a scatter.
DENSE_KERNEL_FILL = 8


@per_model
def joint(model) -> tuple:
    """``joint_tables(model)`` (built once): ``b0 (S,)``, ``T (S, JA, S)``, ``O (JA, S, JO)``, ``R (S, JA)``."""
    return joint_tables(model)


@dataclass(frozen=True)
class KernelStats:
    """What the sparse kernel and block chain of a model would hold, before building them.

    ``entries``: nonzeros of ``T(s'|s,a) O(o|a,s')``; ``pairs``: reachable
    state pairs ``(s, s')``; ``density``: ``entries / (S JA S JO)``.
    """

    entries: int
    pairs: int
    density: float


@per_model
def kernel_stats(model) -> KernelStats:
    """The kernel's sizes from the joint tables (nothing of the kernel's size is allocated).

    Examples
    --------
    >>> import decpomdp as dp
    >>> kernel_stats(dp.models.dectiger())
    KernelStats(entries=136, pairs=4, density=0.9444444444444444)
    """
    _, T, O, _ = joint(model)
    S, JA, _ = T.shape
    observed = (O > 0).sum(axis=2)  # [ja, s']: joint observations possible
    entries = int(np.einsum("sat,at->", (T > 0).astype(np.int64), observed))
    pairs = int(np.count_nonzero(T.sum(axis=1)))
    return KernelStats(entries, pairs, entries / float(S * JA * S * O.shape[2]))


class SparseKernel:
    """Nonzero entries of ``T(s'|s,a) O(o|a,s')`` of a model, its state flattened.

    Attributes
    ----------
    s, s_next : (E,) int      state and next state of each entry
    actions, observations : (N, E) int   per-agent action and observation
    weight : (E,) float       ``T * O``
    density : float           E / (S * JA * S * JO)
    matrix, matrix_t : scipy.sparse.csr_matrix
        ``K[(s, ja), (s', jo)]`` and its transpose
    """

    def __init__(self, model):
        stats = kernel_stats(model)
        check_memory(stats.entries * KERNEL_BYTES_PER_ENTRY,
                     f"the sparse kernel of model {model.name} ({stats.entries:,} entries)",
                     "use another engine (method='series' or 'decomposed')")
        b0, T, O, R = joint(model)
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
        rows = self.s * JA + np.ravel_multi_index(tuple(self.actions), asizes)
        cols = self.s_next * JO + np.ravel_multi_index(tuple(self.observations), osizes)
        #: ``K[(s, ja), (s', jo)]`` and its transpose, for products both ways.
        self.matrix = sp.csr_matrix((self.weight, (rows, cols)), shape=(S * JA, S * JO))
        self.matrix_t = self.matrix.T.tocsr()


@per_model
def kernel(model) -> SparseKernel:
    """The model's :class:`SparseKernel` (built once; a factored state is flattened).

    Examples
    --------
    >>> import decpomdp as dp
    >>> k = kernel(dp.models.dectiger())
    >>> k.size, round(k.density, 3)
    (136, 0.944)
    """
    return SparseKernel(model)


def joint_model_sizes(model) -> tuple:
    """``(S, JA, JO)``: joint states, actions and observations, as Python ints."""
    S = math.prod(v.size for v in model.states)
    JA = math.prod(a.action.size for a in model.agents)
    JO = math.prod(a.observation.size for a in model.agents)
    return S, JA, JO


class BlockChain:
    """The joint chain ``P[(s, n), (s', m)]`` as block-sparse matrices, rebuilt per iteration.

    Only reachable state pairs ``(s, s')`` carry a block (Mars rovers: 3,040
    of 65,536), each a dense ``JN x JN`` table over (node, next node)::

        P[(s, n), (s', m)] = sum_{a, o} pi(a | n) K[(s, a), (s', o)] lam(m | n, o)

    Everything that depends only on the kernel's pattern (the pairs, which
    ``(pair, o)`` combinations occur) is worked out once.  An iteration sums
    over actions, then over observations, by the cheapest of three layouts
    (:attr:`layout`), chosen from the pattern:

    * ``"dense"``: the kernel as a dense ``[a, (pair, o)]`` table when that has
      at most :data:`DENSE_KERNEL_FILL` times the kernel's entries (fire
      fighting): both sums are dense matrix products;
    * ``"observations"``: a sparse product over actions into a dense
      ``(pair, o)`` table when that has at most :data:`DENSE_OBS_FILL` times
      the combinations that occur, then a batched matrix product;
    * ``"segments"``: the sparse product, then a segment sum over each pair's
      observations (Mars rovers; no sum with one observation per pair).

    A matrix product with the block matrix is then cheaper than the kernel's
    three-step backup (:meth:`SparseNetwork.backup`, kept as the reference).
    ``python benchmarks/factored.py --exact`` times the assembly.
    """

    def __init__(self, k: SparseKernel, JA: int, JO: int, JN: int):
        S = k.n_states
        self.S, self.JA, self.JN, self.JO = S, JA, JN, JO
        ja = np.ravel_multi_index(tuple(k.actions), k.action_sizes)
        jo = np.ravel_multi_index(tuple(k.observations), k.observation_sizes)
        pair_key = k.s * S + k.s_next  # sorted by s, then s' (block-row order)
        pairs, pair_of_entry = np.unique(pair_key, return_inverse=True)
        combos, combo_of_entry = np.unique(pair_of_entry * JO + jo, return_inverse=True)
        self.n_blocks = pairs.size
        rows, cols = pairs // S, pairs % S
        self.indices = cols.astype(np.int32)
        self.indptr = np.searchsorted(rows, np.arange(S + 1)).astype(np.int32)
        if pairs.size * JO * JA <= DENSE_KERNEL_FILL * k.size:
            self.layout = "dense"
            # (ja, pair, jo) is unique per kernel entry.
            kernel_table = np.zeros((JA, pairs.size * JO))
            kernel_table[ja, pair_of_entry * JO + jo] = k.weight
            self._kernel_table = kernel_table
            return
        self.combo_obs = combos % JO
        combo_pair = combos // JO
        self._weights = sp.csr_matrix((k.weight, (combo_of_entry, ja)), shape=(combos.size, JA))
        if combos.size > pairs.size and pairs.size * JO <= DENSE_OBS_FILL * combos.size:
            self.layout = "observations"
            self._combos = combos  # positions in the flattened (pair, o) table
        else:
            self.layout = "segments"
            # Combinations are sorted by pair: the first of each pair starts its segment.
            self._combo_starts = np.flatnonzero(np.r_[True, combo_pair[1:] != combo_pair[:-1]])
            self._single = combos.size == pairs.size

    def workspace(self) -> dict:
        """Buffers for :meth:`blocks` and :meth:`matrices` to reuse across iterations.

        A fresh megabyte-sized array costs its page faults on every
        iteration, a large part of the assembly; reused buffers do not.
        What is computed into a workspace is valid until its next use.
        """
        out = {"blocks": np.empty((self.n_blocks, self.JN, self.JN))}
        if self.layout != "segments":
            # Zero where no combination occurs: only the others are written.
            out["table"] = np.zeros((self.JN, self.n_blocks * self.JO))
        return out

    def blocks(self, t: "JointTables", workspace: dict | None = None):
        """``(n_blocks, JN, JN)``: each reachable pair's table ``[n, m]``, into
        ``workspace`` (from :meth:`workspace`) if given."""
        lam_nom = t.lam.reshape(self.JN, self.JO, self.JN).transpose(2, 1, 0)  # [n, o, m]
        if self.layout == "segments":
            c = self._weights @ t.pi  # [(pair, o), n] = sum_a K pi
            # Contiguous [o, n, m] (small), so that the products below are
            # C-ordered: scipy copies strided block data at every product.
            lam_onm = np.ascontiguousarray(lam_nom.transpose(1, 0, 2))
            out = None if workspace is None else workspace["blocks"]
            if self._single:
                return np.multiply(c[:, :, None], lam_onm[self.combo_obs], out=out)
            g = c[:, :, None] * lam_onm[self.combo_obs]
            return np.add.reduceat(g, self._combo_starts, axis=0, out=out)
        ws = workspace if workspace is not None else self.workspace()
        out, table = ws["blocks"], ws["table"]  # table: [n, (pair, o)] = sum_a pi K
        if self.layout == "dense":
            np.matmul(t.pi.T, self._kernel_table, out=table)
        else:
            table[:, self._combos] = (self._weights @ t.pi).T
        # sum_o table[n, pair, o] lam[n, o, m], written as [pair, n, m].
        np.matmul(table.reshape(self.JN, self.n_blocks, self.JO), lam_nom, out=out.transpose(1, 0, 2))
        return out

    def matrices(self, t: "JointTables", workspace: dict | None = None):
        """``(P, P.T)`` as ``scipy.sparse.bsr_matrix`` over the flattened (S, JN) interface.

        With ``workspace``, ``P`` holds its buffer: valid until its next use.
        """
        data = self.blocks(t, workspace)
        forward = sp.bsr_matrix((data, self.indices, self.indptr), shape=(self.S * self.JN,) * 2)
        return forward, forward.T  # scipy transposes the blocks in C


class CoarseStates:
    """The chain averaged over joint nodes: ``(I - gamma Pc)`` with
    ``Pc[s, s'] = (1/JN) sum_{n, m} P[(s, n), (s', m)]``, factorised once.

    For a random policy the slow modes of the joint chain lie almost wholly in
    the vectors that are constant over nodes, so solving that subspace
    exactly cuts the Krylov steps (``python benchmarks/preconditioners.py --eig``
    measures both).  The two-level right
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
            # LAPACK directly: the solve runs once per Krylov step, and the
            # scipy.linalg wrappers' checks cost more than its arithmetic.
            coarse = np.eye(S, order="F")
            coarse[rows, matrix.indices] -= sums  # (s, s') pairs are unique
            lu, piv, info = lapack.dgetrf(coarse, overwrite_a=1)
            if info != 0:  # cannot happen for gamma < 1 (diagonally dominant)
                raise np.linalg.LinAlgError(f"coarse chain matrix is singular (LAPACK info {info})")
            self._solve = lambda c, trans: lapack.dgetrs(lu, piv, c, trans=trans)[0]
        else:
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
    coarse-state preconditioner stops helping, while an ILU keeps the Krylov solver to a
    few steps, and the factors of a policy some iterations old still do
    nearly as well, so an EM run refactorises only now and then (see
    :class:`decpomdp.inference.engines.sparse.SparseEngine`).
    ``scipy.sparse.linalg.spilu`` with ``drop_tol=1e-3``, ``fill_factor=5``:
    the balance of Krylov steps against fill, which
    ``python benchmarks/preconditioners.py [--drop-tol D --fill-factor F]``
    measures (a coarser drop tolerance roughly doubles the steps per message
    on a sparse chain).  A chain with more than :attr:`DENSE_CHAIN` of its
    entries stored (fire fighting's) takes ``drop_tol=1e-2``,
    ``fill_factor=2``: there the finer factors of a random policy hold more
    entries than the chain itself and cost two matrix products an
    application, and the coarser ones take one more Krylov step but less
    time (``python benchmarks/factored.py --exact`` times EM iterations).
    """

    DROP_TOL = 1e-3
    FILL_FACTOR = 5
    DENSE_CHAIN = 0.2
    DENSE_DROP_TOL = 1e-2
    DENSE_FILL_FACTOR = 2

    @classmethod
    def settings(cls, matrix) -> tuple:
        """``(drop_tol, fill_factor)`` for the chain ``matrix``, by its density."""
        n = matrix.shape[0]
        if matrix.nnz > cls.DENSE_CHAIN * n * n:
            return cls.DENSE_DROP_TOL, cls.DENSE_FILL_FACTOR
        return cls.DROP_TOL, cls.FILL_FACTOR

    def __init__(self, matrix, gamma: float):
        n = matrix.shape[0]
        system = (sp.identity(n, format="csc") - gamma * matrix.tocsc()).tocsc()
        self.drop_tol, self.fill_factor = self.settings(matrix)
        # No pivoting: I - gamma P is diagonally dominant by rows, which
        # elimination preserves, so the diagonal is always a safe pivot.
        self._ilu = spla.spilu(system, drop_tol=self.drop_tol, fill_factor=self.fill_factor, diag_pivot_thresh=0.0)

    def apply(self, y, transpose: bool = False):
        """``(LU)^-1 y`` (``(LU)^-T y`` for the transposed system), ``y`` of shape (S, JN)."""
        return self._ilu.solve(y.reshape(-1), trans="T" if transpose else "N").reshape(y.shape)


class JointTables:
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

    Parameters
    ----------
    model : DecPOMDP
        A model with one state variable.
    sizes : sequence of int
        Each agent's number of (joint) controller nodes.

    The interface is ``(s, joint node)`` flattened to (S, JN).  A backup is
    ``V @ lam`` (dense product into ``W[(s', o), n]``), the sparse kernel
    product into ``U[(s, a), n]``, and a weighted sum with the joint action
    table; a forward step runs the pieces in reverse.  The joint tables are
    products of the agents' Moore tables, contracted once per iteration by
    planned expressions.

    Examples
    --------
    >>> import numpy as np, decpomdp as dp
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> net = SparseNetwork(m, (2, 2))
    >>> t = net.tables([(c.nu, c.pi, c.lam) for c in pol.controllers])
    >>> P, PT = net.chain.matrices(t)
    >>> from decpomdp.inference.linear import DiscountedSystem
    >>> V = DiscountedSystem(0.9, (net.S, net.JN), lambda x: net.backup(t, x), lambda x: net.forward(t, x),
    ...                      matrix=lambda: P).values(net.reward_table(t))
    >>> bool(abs(np.sum(net.initial_table(t) * V) - dp.evaluate(m, pol)) < 1e-9)
    True
    """

    def __init__(self, model, sizes):
        k = kernel(model)
        self.model, self.kernel = model, k
        N = model.n_agents
        self.sizes = tuple(int(n) for n in sizes)
        self.n_agents = N
        self.asizes, self.osizes = tuple(k.action_sizes), tuple(k.observation_sizes)
        self.JA, self.JO, self.JN = (int(np.prod(x)) for x in (self.asizes, self.osizes, self.sizes))
        self.S = k.n_states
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
        self.chain = BlockChain(k, self.JA, self.JO, self.JN)

    # -- tables -------------------------------------------------------------------
    def tables(self, moore) -> JointTables:
        """The joint tables from each agent's ``(nu, pi, lam)`` Moore tables
        (``nu[n]``, ``pi[n, a]``, ``lam[n, o, n']``)."""
        return JointTables(
            self._joint_pi(*[pi for _, pi, _ in moore]).reshape(self.JA, self.JN),
            self._joint_lam(*[lam for _, _, lam in moore]).reshape(self.JN, self.JO * self.JN),
            self._joint_nu(*[nu for nu, _, _ in moore]).reshape(self.JN),
        )

    def reward_hat(self, rmin: float = 0.0, span: float = 1.0):
        """``(R(s, ja) - rmin) / span`` as (S, JA)."""
        return (self.kernel.R.reshape(self.S, self.JA) - rmin) / span

    def reward_table(self, t: JointTables, rmin: float = 0.0, span: float = 1.0):
        return self.reward_hat(rmin, span) @ t.pi

    def initial_table(self, t: JointTables):
        return np.outer(self.kernel.b0, t.nu)

    # -- message steps ------------------------------------------------------------------
    def _pull(self, t, V):
        """``U[(s, a), n] = sum_{s', o, m} K lam V`` as (S, JA, JN)."""
        W = (V @ t.lam).reshape(self.S * self.JO, self.JN)
        return (self.kernel.matrix @ W).reshape(self.S, self.JA, self.JN)

    def _push(self, t, alpha):
        """``Y[s', (o, n)] = sum_{s, a} alpha pi K`` as (S, JO * JN)."""
        U = (alpha[:, None, :] * t.pi[None]).reshape(self.S * self.JA, self.JN)
        return (self.kernel.matrix_t @ U).reshape(self.S, self.JO * self.JN)

    def backup(self, t, V):
        """``(P V)(s, n) = sum P(s', n' | s, n) V(s', n')`` on (S, JN) arrays, by kernel steps."""
        return np.einsum("san,an->sn", self._pull(t, V), t.pi)

    def forward(self, t, alpha):
        """``alpha'(s', n') = sum alpha(s, n) P(s', n' | s, n)`` on (S, JN) arrays, by kernel steps."""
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
        """``(nu_counts, pi_counts, lam_counts)`` per agent, shaped like the Moore tables.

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


@per_model
def sparse_network(model, sizes) -> SparseNetwork:
    """The :class:`SparseNetwork` of ``model`` for per-agent node counts ``sizes`` (built once)."""
    return SparseNetwork(model, sizes)
