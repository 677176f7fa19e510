"""Expectation maximisation for finite-state controllers (Kumar & Zilberstein 2010), generalised:
E-steps by the plan's engine, the generic M-step, accelerated runs and their resumable state.

Search that is not EM lives in :mod:`decpomdp.planners`; solves (restarts,
workers, checkpoints, result files) in :mod:`decpomdp.solver`.
"""

from .accelerate import ACCELERATORS
from .estep import e_step
from .mstep import m_step, normalize_counts, pool
from .options import EMOptions, SettingsError
from .run import em_iteration, result_from_state, run_em
from .state import RunState

#: The defaults, from :class:`EMOptions`.
DEFAULT_MAX_ITER = EMOptions.max_iter
DEFAULT_TOL = EMOptions.tol

__all__ = [
    "ACCELERATORS",
    "DEFAULT_MAX_ITER",
    "DEFAULT_TOL",
    "EMOptions",
    "RunState",
    "SettingsError",
    "e_step",
    "em_iteration",
    "m_step",
    "normalize_counts",
    "pool",
    "result_from_state",
    "run_em",
]
