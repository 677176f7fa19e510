"""Checkpoints of a solve: finished restarts, runs in progress, the clock.

A checkpoint is a JSON document (``"format": "decpomdp-checkpoint/1"``)::

    {"format": "decpomdp-checkpoint/1",
     "settings": {"nodes": 3, "restarts": 10, "seed": 0, "max_iter": 5000,
                  "tol": 1e-08, "floor": 0.0, "method": "auto", "discount": 0.9,
                  "accelerate": "none"},
     "model": {"name": ..., "agents": 2, "states": 2, "actions": [3, 3], "observations": [2, 2],
               "digest": "..."},          # the model's content (DecPOMDP.digest())
     "meta": {...},            # free-form, e.g. the command line's model argument
     "every": 100,             # iterations between checkpoints
     "elapsed": 12.5,          # seconds of solving so far (the resumed clock starts here)
     "time_limit": 60.0,       # the solve's time limit, over all its seconds (null: none); a resume keeps it
     "finished": [{"restart": k, "seed": [seed, k], "value": ..., "likelihood": ...,
                   "converged": ..., "stopped": ..., "planner": ..., "policy": {decpomdp-fsc/1},
                   "records": [[iteration, likelihood, value, seconds, e_steps, m_steps], ...]}, ...],
     "partial": [{"restart": k, "iteration": i, "stopped": null,
                  "policy": {decpomdp-fsc/1}, "best_policy": {...}, "best_index": j,
                  "engine_state": {...} or null, "accel_state": {...} or null,
                  "e_steps": e, "m_steps": m, "records": [...]}, ...]}

Record rows are ``[iteration, likelihood, value, seconds, e_steps, m_steps]``,
with a seventh entry, the phase, for records of the deterministic improvements
(rows of four, from before accelerated EM, are plain EM's).

``best_policy`` is null when it is ``policy`` (``"best_is_policy": true``).
``engine_state`` is what the run's engine keeps between E-steps, as the
engine wrote it (opaque here; see :class:`decpomdp.inference.Engine`);
a checkpoint without it resumes with a fresh engine state (the same
solution, rounded differently).

Floats are written with ``repr`` precision, so a loaded policy has bitwise
the tables that were saved, and EM continued from it follows exactly the
uninterrupted trajectory.  Files are replaced atomically (a temporary file in
the same directory, then :func:`os.replace`), so a checkpoint on disk is
always complete, even if the process is killed while writing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..controllers import JointPolicy
from ..em import RunState
from ..files import atomic_write, dumps, read_json
from ..runs import Record, RunResult, StopReason
from .settings import RESUME_FREE, Execution, Settings, SettingsError

DEFAULT_CHECKPOINT_EVERY = Execution.checkpoint_every

FORMAT = "decpomdp-checkpoint/1"


class CheckpointError(ValueError):
    """A checkpoint is malformed or belongs to another model or settings."""


class CheckpointWarning(UserWarning):
    """A checkpoint could not be written (a full disk, say); the solve goes on without it."""


def model_signature(model) -> dict:
    """What identifies a model well enough to refuse resuming on another one.

    Examples
    --------
    >>> import decpomdp as dp
    >>> model_signature(dp.models.dectiger())["actions"]
    [3, 3]
    """
    return {"name": model.name, "agents": model.n_agents, "states": model.n_states,
            "actions": [a.action.size for a in model.agents],
            "observations": [a.observation.size for a in model.agents], "digest": model.digest()}


def _row(r: Record) -> str:
    row = [r.iteration, r.likelihood, r.value, r.seconds, r.e_steps, r.m_steps]
    return dumps(row if r.phase == "em" else row + [r.phase])


def _records(rows) -> list:
    """Records from rows ``[iteration, likelihood, value, seconds, e_steps, m_steps(, phase)]``
    (older checkpoints have the first four: plain EM's counts)."""
    out = []
    for row in rows:
        if len(row) not in (4, 6, 7):
            raise CheckpointError(f"a record row has {len(row)} entries, not 4, 6 or 7: {row!r}")
        i, l, v, s = row[:4]
        counts = [int(c) for c in row[4:6]] or [-1, -1]
        phase = str(row[6]) if len(row) == 7 else "em"
        out.append(Record(int(i), float(l), float(v), float(s), *counts, phase))
    return out


def _policy(doc, where: str) -> JointPolicy:
    return JointPolicy.from_dict(doc, source=where)


def run_to_json(k: int, run: RunResult) -> str:
    """One finished restart as a JSON object (see the module docstring)."""
    head = {"restart": k, "seed": list(run.seed) if isinstance(run.seed, tuple) else run.seed,
            "value": run.value, "likelihood": run.likelihood, "converged": run.converged,
            "stopped": run.stopped, "planner": run.planner, "policy": run.policy.to_dict()}
    body = dumps(head)
    return body[:-1] + ', "records": [' + ", ".join(_row(r) for r in run.history) + "]}"


def run_from_dict(doc) -> RunResult:
    """A finished restart read back (see :func:`run_to_json`); its ``state`` is not kept."""
    seed = tuple(doc["seed"]) if isinstance(doc.get("seed"), list) else doc.get("seed")
    k = int(doc["restart"])
    return RunResult(policy=_policy(doc["policy"], f"checkpoint restart {k}"), value=float(doc["value"]),
                     likelihood=float(doc["likelihood"]), history=_records(doc["records"]),
                     converged=bool(doc["converged"]), stopped=StopReason.read(doc["stopped"]), seed=seed, restart=k,
                     planner=doc.get("planner"))


def state_from_dict(doc) -> RunState:
    """A run in progress read back: the policy entering its next iteration, its records, its best."""
    k = doc["restart"]
    policy = None if doc["policy"] is None else _policy(doc["policy"], f"checkpoint restart {k}")
    records = _records(doc["records"])
    if int(doc["iteration"]) != len(records):
        raise CheckpointError(f"checkpoint restart {k}: {len(records)} records for {doc['iteration']} iterations")
    best_index = int(doc["best_index"])
    best = policy if doc.get("best_is_policy") else _policy(doc["best_policy"], f"checkpoint restart {k} best")
    engine_state, accel_state = doc.get("engine_state"), doc.get("accel_state")
    for name, value in (("engine_state", engine_state), ("accel_state", accel_state)):
        if value is not None and not isinstance(value, dict):
            raise CheckpointError(f"checkpoint restart {k}: {name} must be an object or null")
    last = records[-1] if records else None
    e_steps = int(doc.get("e_steps", last.e_steps if last else 0))
    m_steps = int(doc.get("m_steps", (last.m_steps + (policy is not None)) if last else 0))
    stopped = None if doc.get("stopped") is None else StopReason.read(doc["stopped"])
    return RunState(int(doc["iteration"]), policy, records, best, best_index, stopped, engine_state,
                    accel_state, e_steps, m_steps, 0)


@dataclass
class Checkpoint:
    """A loaded checkpoint.

    Attributes
    ----------
    settings : Settings
    model : dict            :func:`model_signature` of the solved model
    finished : dict         restart index -> RunResult
    partial : dict          restart index -> RunState (runs in progress)
    elapsed : float         seconds of solving before the checkpoint
    every : int             iterations between checkpoints
    meta : dict
    time_limit : float or None  the solve's time limit (seconds over the whole solve)
    """

    settings: Settings
    model: dict
    finished: dict = field(default_factory=dict)
    partial: dict = field(default_factory=dict)
    elapsed: float = 0.0
    every: int = DEFAULT_CHECKPOINT_EVERY
    meta: dict = field(default_factory=dict)
    time_limit: float | None = None

    @property
    def complete(self) -> bool:
        """All restarts finished."""
        return len(self.finished) == self.settings.restarts

    def check(self, model, settings: Settings) -> None:
        """Raise :class:`CheckpointError` unless ``model`` and ``settings`` are the checkpoint's.

        The model is compared by content (:meth:`DecPOMDP.digest`, whatever its
        name: a renamed file is the same model; checkpoints from before digests
        by name and sizes), and every stored restart index must be one of the
        settings' restarts.  The settings of :data:`RESUME_FREE` may differ.
        """
        mine = model_signature(model)
        keys = [k for k in mine if k in self.model]  # older checkpoints have no digest
        if "digest" in keys:
            keys.remove("name")
        if any(mine[k] != self.model[k] for k in keys):
            diff = ", ".join(f"{k} {self.model[k]!r} (now {mine[k]!r})" for k in keys if mine[k] != self.model[k])
            if "digest" in keys and mine["digest"] != self.model["digest"] and len(diff.split(", ")) == 1:
                diff += " (the model's tables changed since the checkpoint was written)"
            raise CheckpointError(f"checkpoint is of another model: {diff}")
        diff = self.settings.differences(settings, ignore=RESUME_FREE)
        if diff:
            raise CheckpointError("checkpoint was made with other settings: "
                                  + ", ".join(f"{k} {a!r} (now {b!r})" for k, a, b in diff))
        restarts = self.settings.restarts
        bad = sorted(k for k in list(self.finished) + list(self.partial) if not 0 <= k < restarts)
        if bad:
            raise CheckpointError(f"checkpoint holds restart(s) {bad}, outside 0..{restarts - 1}")
        both = sorted(set(self.finished) & set(self.partial))
        if both:
            raise CheckpointError(f"checkpoint holds restart(s) {both} both finished and in progress")

    def verify(self, model, rtol: float = 1e-9) -> None:
        """Raise :class:`CheckpointError` unless every finished restart's stored
        value is its policy's value as a solve reports it (a checkpoint's numbers
        are re-checked, never trusted)."""
        reported = self.settings.engines.reported()
        for k, run in sorted(self.finished.items()):
            exact = reported.value(model, run.policy)
            if not abs(exact - run.value) <= rtol * max(1.0, abs(exact)):
                raise CheckpointError(f"checkpoint restart {k}: stored value {run.value!r} is not its policy's "
                                      f"exact value {exact!r}")


def _by_restart(entries, read, what: str) -> dict:
    """Restart index -> ``read(entry)``; a :class:`CheckpointError` for an index listed twice."""
    out = {}
    for d in entries:
        k = int(d["restart"])
        if k in out:
            raise CheckpointError(f"restart {k} is listed twice among the restarts {what}")
        out[k] = read(d)
    return out


def load_checkpoint(path) -> Checkpoint:
    """Read a checkpoint written by :class:`Checkpointer`.

    Examples
    --------
    >>> import decpomdp as dp, tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "ck.json")
    >>> r = dp.solve(dp.models.dectiger(), nodes=2, restarts=2, max_iter=5, checkpoint=p)
    >>> ck = load_checkpoint(p)
    >>> ck.complete, ck.finished[1].value == r.runs[1].value
    (True, True)
    """
    try:
        doc = read_json(path, "checkpoint")
    except ValueError as exc:
        raise CheckpointError(str(exc)) from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise CheckpointError(f"{path}: expected \"format\": \"{FORMAT}\", found {found!r}")
    if not isinstance(doc.get("model"), dict):
        raise CheckpointError(f"{path}: malformed checkpoint (\"model\" is {type(doc.get('model')).__name__}, "
                              "not an object)")
    meta = doc.get("meta", {})
    if not isinstance(meta, dict):
        raise CheckpointError(f"{path}: malformed checkpoint (\"meta\" is {type(meta).__name__}, not an object)")
    try:
        finished = _by_restart(doc["finished"], run_from_dict, "finished")
        partial = _by_restart(doc["partial"], state_from_dict, "in progress")
        limit = doc.get("time_limit")
        if limit is not None:
            limit = Execution(time_limit=limit).time_limit
        return Checkpoint(Settings.from_dict(doc["settings"]), doc["model"], finished, partial,
                          float(doc["elapsed"]), int(doc.get("every", DEFAULT_CHECKPOINT_EVERY)), meta, limit)
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, (CheckpointError, SettingsError)):
            raise CheckpointError(f"{path}: {exc}") from None
        raise CheckpointError(f"{path}: malformed checkpoint ({type(exc).__name__}: {exc})") from None


class Checkpointer:
    """Writes a solve's checkpoints to one file.

    Serialised finished restarts and history rows are cached, so a write
    costs the new records and the current policies, not the whole history.

    Parameters
    ----------
    path : str or Path
    every : int
        :meth:`due` is true every ``every`` iterations of a run (>= 1).
    meta : dict, optional
        Stored as ``"meta"`` (the command line keeps its model argument there).

    Examples
    --------
    >>> import decpomdp as dp, tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "ck.json")
    >>> r = dp.solve(dp.models.dectiger(), nodes=2, restarts=1, max_iter=5,
    ...              checkpoint=Checkpointer(p, every=2, meta={"note": "demo"}))
    >>> load_checkpoint(p).meta
    {'note': 'demo'}
    """

    def __init__(self, path, every: int = DEFAULT_CHECKPOINT_EVERY, meta: dict | None = None):
        self.path = Path(path)
        self.every = Execution(checkpoint_every=every).checkpoint_every
        self.meta = dict(meta or {})
        self.writes = 0
        self._finished: dict = {}
        self._rows: dict = {}

    def due(self, state: RunState) -> bool:
        """Whether a checkpoint is due after ``state``'s iteration."""
        # An accelerated step may add several records: due when it crossed a multiple.
        return state.iteration // self.every != (state.iteration - state.added) // self.every

    def _finished_json(self, k, run) -> str:
        cached = self._finished.get(k)
        if cached is None or cached[0] is not run:
            cached = (run, run_to_json(k, run))
            self._finished[k] = cached
        return cached[1]

    def _partial_json(self, k, state: RunState) -> str:
        rows = self._rows.setdefault(k, [])
        records = state.history
        del rows[state.iteration:]
        rows.extend(_row(records[i]) for i in range(len(rows), state.iteration))
        best_is_policy = state.best_policy is state.policy
        engine_state = state.engine_state
        if engine_state is not None and not isinstance(engine_state, dict):
            engine_state = engine_state.to_dict()
        head = {"restart": k, "iteration": state.iteration, "stopped": state.stopped,
                "policy": None if state.policy is None else state.policy.to_dict(),
                "best_policy": None if best_is_policy else state.best_policy.to_dict(),
                "best_is_policy": best_is_policy, "best_index": state.best_index,
                "engine_state": engine_state, "accel_state": state.accel_state,
                "e_steps": state.e_steps, "m_steps": state.m_steps}
        return dumps(head)[:-1] + ', "records": [' + ", ".join(rows) + "]}"

    def write(self, model, settings: Settings, finished: dict, partial: dict, elapsed: float,
              time_limit: float | None = None) -> None:
        """Replace the checkpoint file with this state of the solve (``time_limit``: the solve's,
        in seconds over all its time, which a resume keeps)."""
        head = {"format": FORMAT, "settings": settings.to_dict(), "model": model_signature(model),
                "meta": self.meta, "every": self.every, "elapsed": elapsed, "time_limit": time_limit}
        parts = [dumps(head)[:-1],
                 ', "finished": [' + ",\n".join(self._finished_json(k, finished[k]) for k in sorted(finished)) + "]",
                 ', "partial": [' + ",\n".join(self._partial_json(k, partial[k]) for k in sorted(partial)) + "]}\n"]
        for k in list(self._rows):
            if k not in partial:
                del self._rows[k]
        atomic_write(self.path, "".join(parts), "checkpoint")
        self.writes += 1
