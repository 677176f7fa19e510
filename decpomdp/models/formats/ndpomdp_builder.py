"""Building the factored model of a parsed ``.ndpomdp`` file.

:func:`load_ndpomdp` reads a file with
:func:`~decpomdp.models.formats.ndpomdp_parser.read_ndpomdp` and declares
its tables as a :class:`~decpomdp.models.DecPOMDP` whose factors keep the
file's locality (FORMAT.md is ``shared/problems/ndpomdp/FORMAT.md``):

* **State.**  When the file's transition matrix is a Kronecker product of
  independent chains, ``s = x·|Y| + y`` (first chain most significant;
  FORMAT.md sections 7-8), each chain becomes its own state variable ``t0``,
  ``t1``, ... with its own transition factor ``P(t_k' | t_k)``; otherwise one
  variable ``s``.  The split is detected from the numbers (never assumed): see
  :func:`split_chains`.
* **Observations.**  One factor per agent, ``P(o_i' | <target variables>', a_i)``,
  over only the target variables its table actually depends on.
* **Reward.**  FORMAT.md's ``edges`` rule with unmatched value 0:
  ``R(s, a) = sum_i u_i(s, a_i) + sum_{links {i,j}} r_ij(s, a_i, a_j)``; one
  utility factor per link of the ``Network`` (over ``a_i, a_j`` and the target
  variables it depends on), plus one per agent only where its unary entries
  are non-zero (they are 0 in every shipped file).
* **Discount.**  The file has none (SDM'Studio uses 1.0 with the finite
  horizon ``TimeHorizon``).  This library's criterion is infinite-horizon
  discounted, so the caller gives the discount; when it is ``None`` the
  documented default :data:`DEFAULT_DISCOUNT` = 0.9 is used (the value of
  FORMAT.md's reference numbers).

Joint tables are never built: the 11- and 15-agent files would need about
1e9 joint observation entries.
"""

from __future__ import annotations

import numpy as np

from ...dbn import Factor, Variable
from ..model import Agent, DecPOMDP
from .ndpomdp_parser import read_ndpomdp, warn_defect

#: Discount used when the caller gives none (the file has no discount).
DEFAULT_DISCOUNT = 0.9

#: Transition tables that equal a product of chains to within this are split
#: silently: it lies above the rounding of the files, which print products in
#: single precision.  Larger deviations up to ``split_tol`` warn.
PRINT_TOL = 1e-7


def _divisors(n: int) -> list:
    return [m for m in range(2, n) if n % m == 0]


def split_chains(T: np.ndarray, tol: float = 1e-6) -> tuple:
    """Factor ``P(s'|s)`` into independent chains, ``s = x·|Y| + y``, recursively.

    Tries the most significant digit sizes ``m`` in increasing order; a split
    ``S = m·k`` is accepted when ``P(x'|x, y)`` does not depend on ``y``,
    ``P(y'|x, y)`` does not depend on ``x`` and the table equals the product of
    the two to within ``tol`` per entry.  Each part is split again.

    Returns
    -------
    chains : list of ndarray
        The chains' matrices, most significant first (one element when the
        table does not split).
    deviation : float
        Largest absolute difference between ``T`` and the product of ``chains``.

    Examples
    --------
    >>> import numpy as np
    >>> A, B = np.array([[0.5, 0.5], [0.2, 0.8]]), np.array([[0.3, 0.7], [0.6, 0.4]])
    >>> chains, dev = split_chains(np.kron(A, B))
    >>> [c.shape for c in chains], dev < 1e-15
    ([(2, 2), (2, 2)], True)
    """
    T = np.asarray(T, dtype=float)
    chains = _split(T, tol)
    product = chains[0]
    for c in chains[1:]:
        product = np.kron(product, c)
    return chains, float(np.max(np.abs(product - T)))


def _split(T: np.ndarray, tol: float) -> list:
    S = T.shape[0]
    for m in _divisors(S):
        k = S // m
        T4 = T.reshape(m, k, m, k)
        A = T4.sum(axis=3)  # P(x' | x, y), axes (x, y, x')
        B = T4.sum(axis=2)  # P(y' | x, y), axes (x, y, y')
        PA, PB = A.mean(axis=1), B.mean(axis=0)
        if np.max(np.abs(A - PA[:, None, :])) > tol or np.max(np.abs(B - PB[None])) > tol:
            continue
        if np.max(np.abs(T4 - np.einsum("ac,bd->abcd", PA, PB))) > tol:
            continue
        PA, PB = PA / PA.sum(axis=1, keepdims=True), PB / PB.sum(axis=1, keepdims=True)
        return _split(PA, tol) + _split(PB, tol)
    return [T]


def load_ndpomdp(path, discount=None, split_states: bool = True, split_tol: float = 1e-6,
                 memory_limit=None) -> DecPOMDP:
    """Read an expanded ``.ndpomdp`` file as a factored :class:`DecPOMDP`.

    Parameters
    ----------
    path : str or Path
    discount : float, optional
        The file has none; ``None`` uses :data:`DEFAULT_DISCOUNT` (0.9).
    split_states : bool
        Split the flat state into independent target chains where the
        transition table factors (see :func:`split_chains`); ``False`` keeps
        one state variable ``s`` and the file's exact table.
    split_tol : float
        Largest per-entry difference between the file's transition table and
        the product of chains that still counts as a split.  Differences above
        :data:`PRINT_TOL` (beyond the files' single-precision printing) are
        reported with an
        :class:`~decpomdp.models.formats.ndpomdp_parser.NdpomdpWarning`, as
        for example5_star, whose values are printed with 6 decimals.
    memory_limit : int or str, optional
        See :func:`~decpomdp.models.formats.ndpomdp_parser.read_ndpomdp`.

    Returns
    -------
    DecPOMDP
        Agents ``"0" .. "n-1"`` (the file's numbering) with variables ``a<i>``,
        ``o<i>``; state variables ``t0, t1, ...`` (or ``s``); one observation
        factor per agent; one reward factor per link (plus per-agent factors
        for non-zero unary entries).

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.load("example4_3-1.ndpomdp")  # doctest: +SKIP
    >>> [v.size for v in m.states], len(m.rewards), m.discount  # doctest: +SKIP
    ([2, 3], 3, 0.9)
    """
    data = read_ndpomdp(path, memory_limit)
    n, S, A, O = data.n_agents, data.n_states, data.n_actions, data.n_observations

    chains = [data.transitions]
    if split_states:
        chains, deviation = split_chains(data.transitions, split_tol)
        if len(chains) > 1 and deviation > PRINT_TOL:
            warn_defect(
                data.path,
                f"Transitions: the table is a product of {len(chains)} independent chains "
                f"({' x '.join(str(c.shape[0]) for c in chains)}) only to within {deviation:.2g} per entry "
                "(rounded values); the model uses the product of the chains (split_states=False keeps the "
                "file's exact table)"
            )
    if len(chains) > 1:
        states = [Variable(f"t{k}", c.shape[0]) for k, c in enumerate(chains)]
    else:
        states = [Variable("s", S)]
    shape = tuple(v.size for v in states)
    names = [v.name for v in states]
    nexts = [v.next for v in states]
    agents = [Agent(str(i), Variable(f"a{i}", A[i]), Variable(f"o{i}", O)) for i in range(n)]
    domains = {v.name: v for v in states}
    for ag in agents:
        domains[ag.action.name] = ag.action
        domains[ag.observation.name] = ag.observation

    # Initial distribution: per chain when b0 is a product, otherwise joint.
    b0 = data.b0.reshape(shape)
    marginals = [b0.sum(axis=tuple(a for a in range(len(shape)) if a != k)) for k in range(len(shape))]
    product = marginals[0]
    for mg in marginals[1:]:
        product = np.multiply.outer(product, mg)
    if len(states) > 1 and np.max(np.abs(product - b0)) <= 1e-12:
        initial = [
            Factor(mg, [v.name], children=[v.name], name=f"b0({v.name})", domains=domains)
            for v, mg in zip(states, marginals)
        ]
    else:
        initial = [Factor(b0, names, children=names, name="b0", domains=domains)]

    transitions = [
        Factor(c, [v.name, v.next], children=[v.next], name=f"P({v.next}|{v.name})", domains=domains)
        for v, c in zip(states, chains)
    ]

    observations = []
    for i, ag in enumerate(agents):
        z = data.observations[i].reshape(shape + (A[i], O))  # (s'..., a_i, o_i)
        full = Factor(z, nexts + [ag.action.name, ag.observation.next], children=[ag.observation.next],
                      name=f"Z{i}", domains=domains)
        observations.append(full.drop_constant(nexts))

    rewards = []
    for i in range(n):
        if np.any(data.unary[i] != 0):
            full = Factor(data.unary[i].reshape(shape + (A[i],)), names + [f"a{i}"], name=f"u{i}", domains=domains)
            rewards.append(full.drop_constant(names))
    for i, j in data.links:
        r = data.pairs[(i, j)].reshape(shape + (A[i], A[j]))
        full = Factor(r, names + [f"a{i}", f"a{j}"], name=f"r{i}-{j}", domains=domains)
        rewards.append(full.drop_constant(names))

    return DecPOMDP(
        agents,
        states,
        initial=initial,
        transitions=transitions,
        observations=observations,
        rewards=rewards,
        discount=DEFAULT_DISCOUNT if discount is None else discount,
        name=data.path.stem,
    )
