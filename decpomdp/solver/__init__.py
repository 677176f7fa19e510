"""Solves: settings, the schedule of planners over the restarts, running them here, in worker
processes or on Dask, checkpoints and resume, and the result document.

:func:`solve` runs every restart through the planner that
``Settings.algorithm`` names (:mod:`.schedules`), the same way whichever
planner it is: restarts, workers, time limits, Ctrl-C, checkpoints and the
result file know nothing of what a planner does.
"""

from .checkpoint import DEFAULT_CHECKPOINT_EVERY, Checkpoint, CheckpointError, Checkpointer, load_checkpoint
from .document import check_result, read_result, result_document, result_runs, write_result
from .restarts import restart_seed, restart_seeds, run_restart, run_round, start_policy
from .results import SolveResult
from .schedules import SCHEDULES, RestartStart, algorithm_names, describe_restart, schedule_for
from .settings import RESUME_FREE, TIME_LIMIT_RESTARTS, Execution, Settings, SettingsError
from .solve import BOUNDS_SWEEP, BOUNDS_WORK, resume, solve

__all__ = [
    "BOUNDS_SWEEP",
    "BOUNDS_WORK",
    "Checkpoint",
    "CheckpointError",
    "Checkpointer",
    "DEFAULT_CHECKPOINT_EVERY",
    "Execution",
    "RESUME_FREE",
    "RestartStart",
    "SCHEDULES",
    "Settings",
    "SettingsError",
    "SolveResult",
    "TIME_LIMIT_RESTARTS",
    "algorithm_names",
    "check_result",
    "describe_restart",
    "load_checkpoint",
    "read_result",
    "restart_seed",
    "restart_seeds",
    "result_document",
    "result_runs",
    "resume",
    "run_restart",
    "run_round",
    "schedule_for",
    "solve",
    "start_policy",
    "write_result",
]
