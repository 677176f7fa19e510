"""The paper's two-agent EM written out by hand: the slow reference.

Kumar & Zilberstein (2010), equations (1) and (4)-(6), on explicit flattened
tables: the joint Markov chain over (p, q, s) is built as a dense matrix with
``numpy.einsum`` every iteration, the messages are matrix-vector products (or
exact linear solves), and each parameter update is one einsum.  Used by the
tests to check the generic M-step and by ``benchmarks/em_speed.py`` as the
naive baseline.
"""

from __future__ import annotations

import numpy as np

from ..controllers import FSC, JointPolicy
from ..models.flat import joint_tables


def paper_tables(model):
    """Flat tables shaped for the paper's equations (two agents)."""
    if model.n_agents != 2:
        raise ValueError("the paper's equations are written for two agents")
    b0, T, O, R = joint_tables(model)
    A, B = (a.action.size for a in model.agents)
    Y, Z = (a.observation.size for a in model.agents)
    S = b0.size
    T = T.reshape(S, A, B, S)  # P_{s'sab} as T[s, a, b, s']
    O = O.reshape(A, B, S, Y, Z)  # P_{yzs'ab} as O[a, b, s', y, z]
    R = R.reshape(S, A, B)
    return b0, T, O, R


def paper_em_iteration(model, policy: JointPolicy, steps: int | None = None, tables=None):
    """One EM iteration by equations (1), (4), (5), (6).

    Parameters
    ----------
    steps : int, optional
        Propagate alpha and beta for this many steps each way by matrix-vector
        products; ``None`` solves the geometric sums exactly.
    tables : optional
        ``paper_tables(model)``, to flatten once outside a loop.

    Returns ``(new_policy, likelihood)``.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger(); pol = dp.random_policy(m, 2, seed=0)
    >>> new, L = paper_em_iteration(m, pol)
    >>> 0 < L < 1
    True
    """
    gamma = model.discount
    b0, T, O, R = paper_tables(model) if tables is None else tables
    Rh = (R - R.min()) / (R.max() - R.min())
    c1, c2 = policy.controllers
    nu1, pi1, lam1 = c1.nu, c1.pi, c1.lam  # pi[p, a], lam[p, y, p']
    nu2, pi2, lam2 = c2.nu, c2.pi, c2.lam
    P, Q, S = nu1.size, nu2.size, b0.size
    # Equation (1): P(p', q', s' | p, q, s) as a dense matrix.
    M = np.einsum("pyP,qzQ,abtyz,pa,qb,sabt->pqsPQt", lam1, lam2, O, pi1, pi2, T, optimize=True)
    M = M.reshape(P * Q * S, P * Q * S)
    alpha_t = np.einsum("p,q,s->pqs", nu1, nu2, b0).reshape(-1)
    beta_t = np.einsum("sab,pa,qb->pqs", Rh, pi1, pi2).reshape(-1)
    if steps is None:
        I = np.eye(P * Q * S)
        alpha = (1 - gamma) * np.linalg.solve(I - gamma * M.T, alpha_t)
        beta = (1 - gamma) * np.linalg.solve(I - gamma * M, beta_t)
    else:
        alpha = np.zeros_like(alpha_t)
        beta = np.zeros_like(beta_t)
        weight = 1 - gamma
        for _ in range(steps):
            alpha += weight * alpha_t
            beta += weight * beta_t
            alpha_t = M.T @ alpha_t
            beta_t = M @ beta_t
            weight *= gamma
    likelihood = float(np.einsum("p,q,s,pqs->", nu1, nu2, b0, beta.reshape(P, Q, S)))
    alpha = alpha.reshape(P, Q, S)
    beta = beta.reshape(P, Q, S)
    k = gamma / (1 - gamma)
    # Equation (4).
    inner = np.einsum("PQt,pyP,qzQ,abtyz,qb,sabt->pqsa", beta, lam1, lam2, O, pi2, T, optimize=True)
    immediate = np.einsum("sab,qb->qsa", Rh, pi2)[None]
    pi_new = pi1 * np.einsum("pqs,pqsa->pa", alpha, immediate + k * inner)
    # Equation (5), in our layout lam[p_bar, y, p].
    lam_new = lam1 * np.einsum("PQx,pqt,Qzq,abtyz,xabt,Pa,Qb->Pyp", alpha, beta, lam2, O, T, pi1, pi2,
                               optimize=True)
    # Equation (6).
    nu_new = nu1 * np.einsum("pqs,q,s->p", beta, nu2, b0)
    # Agent 2 by the analogous equations.
    inner2 = np.einsum("PQt,pyP,qzQ,abtyz,pa,sabt->pqsb", beta, lam1, lam2, O, pi1, T, optimize=True)
    immediate2 = np.einsum("sab,pa->psb", Rh, pi1)[:, None]
    pi2_new = pi2 * np.einsum("pqs,pqsb->qb", alpha, immediate2 + k * inner2)
    lam2_new = lam2 * np.einsum("PQx,pqt,Pyp,abtyz,xabt,Pa,Qb->Qzq", alpha, beta, lam1, O, T, pi1, pi2,
                                optimize=True)
    nu2_new = nu2 * np.einsum("pqs,p,s->q", beta, nu1, b0)

    def fsc(nu, pi, lam):
        return FSC(nu / nu.sum(), pi / pi.sum(1, keepdims=True), lam / lam.sum(2, keepdims=True))

    return JointPolicy([fsc(nu_new, pi_new, lam_new), fsc(nu2_new, pi2_new, lam2_new)]), likelihood
