"""The result document that ``decpomdp solve --out`` writes and ``decpomdp plot`` reads.

It is a ``decpomdp-fsc/1`` policy file (the best joint policy; any reader of
policies can load it) with the solve's outcome added::

    {"format": "decpomdp-fsc/1", "discount": 0.9, "agents": [...],   # the best policy
     "model": "dectiger",            # the model spec solved (else the model's name)
     "digest": "3f5a...",            # the model's content digest (DecPOMDP.digest())
     "value": -16.51, "likelihood": 0.83,
     "history": [{"iteration": 0, "likelihood": ..., "value": ..., "seconds": ...}, ...],
     "restarts": [{"restart": k, "value": ..., "likelihood": ..., "iterations": ..., "stopped": ..., "sizes": [...],
                   "planner": "improve"}, ...],
     "runs": [{"restart": k, "value": ..., "likelihood": ..., "iterations": ..., "stopped": ...,
               "converged": ..., "history": {"iteration": [...], "likelihood": [...],
                                             "value": [...], "seconds": [...]}}, ...],
     "nodes": 3, "seed": 0, "interrupted": false,
     "sizes": [15, 15],              # the nodes each agent's controller reached
     "tied": [[0, 1]],               # agents sharing one controller (only where some do)
     "values": "exact",              # or "approximate": how "value" and "restarts" were computed
     "engine": {"name": "dense", "exact": true},   # the engine of "value" (clusters for "factored")
     "estimate": {"mean": ..., "stderr": ..., "interval": [lo, hi], "episodes": 20000,
                  "horizon": 88, "seed": 0},      # only where "values" is "approximate"
     "bounds": {"mdp": 200.0, "qmdp": 178.0, "fib": 84.21, "best": 84.21, "gap": 100.72,
                "missing": {}, "notes": {}}}      # upper bounds on the optimum; gap = best - value

The file is strict JSON (no NaN or infinities): from one episode the standard
error is undefined, so ``"stderr"`` and ``"interval"`` are ``null`` and the
estimate's ``"note"`` says why; an estimate the time limit (or an interrupt)
left out is ``"estimate": null`` with ``"estimate_note"``.

``bounds`` holds the solve's upper bounds on the optimum
(``SolveResult.bounds``, :class:`~decpomdp.solver.SolveResult`): a bound not
computed is ``null``, with its reason under ``"missing"`` (``best`` and
``gap`` are ``null`` where none was); ``"notes"`` names the bounds whose
iteration the work limit stopped (looser, and by how much at most).  A solve
with ``Settings.bounds`` False, and every file from before the bounds, has no
``bounds``.

``history`` is the best run's; ``planner`` names the planner of each restart
(:func:`decpomdp.planners.planner_names`); ``runs`` has every restart's history as columns,
each with ``"values"``: whether its history's values are exact or the factored
engine's approximations (the engine the run used).  ``estimate`` is the Monte
Carlo estimate of the best policy's value, with its 95% interval
(``mean +- 1.96 stderr``); ``decpomdp simulate MODEL FILE --episodes E --seed S``
repeats it exactly.
"""

from __future__ import annotations

import math

import numpy as np

from ..files import atomic_write, dumps, read_json
from ..inference.plan import EngineChoice

#: The history's columns (files from before accelerated EM have the first four).
COLUMNS = ("iteration", "likelihood", "value", "seconds", "e_steps", "m_steps", "phase")


def _default(key, row):
    """The value of a column an older file lacks: plain EM's counts, the EM phase."""
    i = int(row["iteration"])
    return {"e_steps": i + 1, "m_steps": i, "phase": "em"}[key]


def history_columns(history) -> dict:
    """A history as columns, from records, dicts or a columnar dict.

    Examples
    --------
    >>> history_columns([{"iteration": 0, "likelihood": 0.5, "value": 1.0, "seconds": 0.1}])["e_steps"]
    [1]
    """
    if isinstance(history, dict):
        n = len(history["iteration"])
        rows = [{k: history[k][j] for k in COLUMNS if k in history} for j in range(n)]
    else:
        rows = [h if isinstance(h, dict) else h.to_dict() for h in history]
    return {k: [r[k] if k in r else _default(k, r) for r in rows] for k in COLUMNS}


def result_document(result, model, spec=None, settings=None) -> dict:
    """The document of a :class:`~decpomdp.solver.SolveResult` (see the module notes).

    Parameters
    ----------
    result : SolveResult
    model : DecPOMDP
        The model solved (its discount is written).
    spec : str, optional
        How the model was named (``"dectiger:3"``, a file path); the model's
        name where not given.  The model's :meth:`~decpomdp.DecPOMDP.digest`
        is written beside it, so that readers can tell whether a model is
        the one the policy was made for.
    settings : Settings, optional
        Its ``nodes`` and ``seed`` are written.

    Examples
    --------
    >>> import decpomdp as dp
    >>> m = dp.models.dectiger()
    >>> doc = result_document(dp.solve(m, nodes=2, restarts=2, max_iter=5), m, "dectiger")
    >>> doc["format"], len(doc["runs"]), sorted(doc["runs"][0]["history"])
    ('decpomdp-fsc/1', 2, ['e_steps', 'iteration', 'likelihood', 'm_steps', 'phase', 'seconds', 'value'])
    """
    runs = [{"restart": r.restart if r.restart is not None else k, "value": r.value, "likelihood": r.likelihood,
             "iterations": r.iterations, "stopped": r.stopped, "sizes": controller_sizes(r.policy),
             "planner": r.planner} for k, r in enumerate(result.runs)]
    extra = {"model": str(spec) if spec is not None else model.name, "digest": model.digest()}
    extra.update(value=result.value, likelihood=result.likelihood, history=[h.to_dict() for h in result.history],
                 restarts=runs,
                 runs=[{**summary, "converged": r.converged, "history": history_columns(r.history)}
                       for summary, r in zip(runs, result.runs)])
    if settings is not None:
        extra.update(nodes=settings.nodes if isinstance(settings.nodes, int) else list(settings.nodes),
                     seed=settings.seed)
        for summary, run in zip(extra["runs"], result.runs):
            used = settings.engines.reported().plan(model, run.policy)  # the engine of its reported value
            summary["values"] = "exact" if used.exact else "approximate"
    extra["interrupted"] = result.interrupted
    extra["sizes"] = controller_sizes(result.policy)  # reached: growth and periodic starts change them
    tied = [list(c) for c in result.policy.ties if len(c) > 1]
    if tied:  # the policy file stores each agent's tables; this says which are one controller
        extra["tied"] = tied
    # The engine of the reported values (decpomdp evaluate's, with the solve's clusters).
    report = (settings.engines.reported() if settings is not None else EngineChoice()).plan(model, result.policy)
    extra["values"] = "exact" if result.exact else "approximate"
    extra["engine"] = engine_document(report)
    if result.estimate is not None:
        extra["estimate"] = estimate_document(result.estimate, settings.seed if settings is not None else None)
    elif result.estimate_note is not None:
        extra["estimate"] = None
        extra["estimate_note"] = result.estimate_note
    if result.bounds is not None:
        extra["bounds"] = bounds_document(result.bounds, result.value)
    return result.policy.to_dict(model.discount, **extra)


#: The bounds of a result file, in order (:mod:`decpomdp.inference.bounds`).
BOUND_NAMES = ("mdp", "qmdp", "fib")


def bounds_document(bounds, value: float) -> dict:
    """What a result file says of a solve's upper bounds: each bound (``null`` where not computed,
    its reason under ``"missing"``), the tightest one and its ``gap`` above ``value`` (strict JSON:
    a bound that is not a finite number is ``null`` too, with that reason).

    Examples
    --------
    >>> from decpomdp.inference import Bounds
    >>> bounds_document(Bounds({"mdp": 3.0, "qmdp": 2.5}, {"fib": "too much work"}, 0.9), 2.0)
    {'mdp': 3.0, 'qmdp': 2.5, 'fib': None, 'best': 2.5, 'gap': 0.5, 'missing': {'fib': 'too much work'}, 'notes': {}}
    """
    values, missing = {}, dict(bounds.missing)
    for name, v in bounds.values.items():
        if math.isfinite(v):
            values[name] = float(v)
        else:
            missing[name] = f"not a finite number ({v})"
    best = min(values.values()) if values else None
    doc = {name: values.get(name) for name in BOUND_NAMES}
    doc.update(best=best, gap=None if best is None else best - value, missing=missing,
               notes={name: note for name, note in bounds.notes.items() if name in values})
    return doc


def estimate_document(e, seed=None) -> dict:
    """What a result file says of a Monte Carlo estimate (strict JSON: from one episode the
    standard error is undefined, ``null``, and ``note`` says why).

    Examples
    --------
    >>> from decpomdp.inference import SimulationResult
    >>> estimate_document(SimulationResult(-20.0, float("nan"), 1, 88))["note"]
    'one episode: no standard error'
    """
    doc = {"mean": e.mean, "stderr": e.stderr, "interval": list(e.interval),
           "episodes": e.episodes, "horizon": e.horizon, "seed": seed}
    if not math.isfinite(e.stderr):
        doc.update(stderr=None, interval=None, note="one episode: no standard error")
    return doc


def controller_sizes(policy) -> list:
    """Per agent, the number of nodes of its controller (a Mealy controller's machine nodes).

    Examples
    --------
    >>> import decpomdp as dp
    >>> controller_sizes(dp.random_policy(dp.models.dectiger(), [2, 3], seed=0))
    [2, 3]
    """
    return [int(c.size) for c in policy.controllers]


def engine_document(p) -> dict:
    """What a result file says of a :class:`~decpomdp.inference.Plan`: the engine, whether its
    values are exact, and the factored engine's clusters."""
    doc = {"name": p.name, "exact": p.exact}
    clusters = getattr(p.engine, "clusters", None)
    if clusters is not None:
        doc["clusters"] = [list(c) for c in clusters]
    return doc


def write_result(path, result, model, spec=None, settings=None) -> None:
    """Write :func:`result_document` to ``path`` atomically."""
    atomic_write(path, dumps(result_document(result, model, spec, settings), indent=1) + "\n", "result file")


def read_result(path) -> dict:
    """A result document back from ``path`` (checked to have something to plot: see
    :func:`check_result`).

    Raises
    ------
    ValueError
        Not JSON, no ``"runs"`` or ``"history"``, or one that is malformed (naming the file,
        the run and the column).
    """
    doc = read_json(path, "result file")
    if not isinstance(doc, dict) or ("runs" not in doc and "history" not in doc):
        raise ValueError(f"{path}: no \"runs\" or \"history\" to plot (write it with decpomdp solve --out)")
    check_result(doc, str(path))
    return doc


_REQUIRED = ("iteration", "likelihood", "value", "seconds")


def check_result(doc: dict, source: str = "result") -> None:
    """A :class:`ValueError` naming ``source``, the run and the column where a result document's
    histories are not plottable: ``"runs"`` a list of objects, each with a ``"history"`` of
    columns (``iteration``, ``likelihood``, ``value``, ``seconds``: lists of numbers of one length,
    at least one record); a top-level ``"history"`` a list of such records.

    Examples
    --------
    >>> check_result({"runs": "x"}, "r.json")
    Traceback (most recent call last):
    ...
    ValueError: r.json: "runs" must be a list of runs, not a str
    >>> check_result({"runs": [{"history": {"iteration": [0, 1], "likelihood": [0.5], "value": [1, 2],
    ...                                     "seconds": [0, 1]}}]}, "r.json")
    Traceback (most recent call last):
    ...
    ValueError: r.json: run 0: history column "likelihood" has 1 entries, "iteration" has 2
    """
    _check_number(doc, "value", source)
    _check_bounds(doc.get("bounds"), source)  # absent from files before the bounds, and where not asked
    runs = doc.get("runs")
    if runs is not None:
        if not isinstance(runs, list):
            raise ValueError(f"{source}: \"runs\" must be a list of runs, not a {type(runs).__name__}")
        for i, run in enumerate(runs):
            if not isinstance(run, dict) or "history" not in run:
                raise ValueError(f"{source}: run {i}: not an object with a \"history\"")
            _check_number(run, "value", f"{source}: run {i}")
            _check_history(run["history"], f"{source}: run {i}")
    if not runs:
        if "history" not in doc:
            raise ValueError(f"{source}: no runs and no \"history\" to plot")
        _check_history(doc["history"], source)


def _check_bounds(bounds, source: str) -> None:
    """A result file's ``"bounds"``: numbers (or ``null``), and ``"missing"`` and ``"notes"`` objects of strings."""
    if bounds is None:
        return
    if not isinstance(bounds, dict):
        raise ValueError(f"{source}: \"bounds\" must be an object, not a {type(bounds).__name__}")
    for key in (*BOUND_NAMES, "best", "gap"):
        _check_number(bounds, key, f"{source}: bounds")
    for key in ("missing", "notes"):
        reasons = bounds.get(key, {})
        if not isinstance(reasons, dict) or not all(isinstance(v, str) for v in reasons.values()):
            raise ValueError(f"{source}: bounds: \"{key}\" must be an object of strings")


def _check_number(doc: dict, key: str, where: str) -> None:
    value = doc.get(key)
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                              or not math.isfinite(value)):
        raise ValueError(f"{where}: \"{key}\" is {value!r}, not a finite number")


def _check_history(history, where: str) -> None:
    if isinstance(history, list):
        if not all(isinstance(r, dict) for r in history):
            raise ValueError(f"{where}: history must be a list of records (objects)")
        columns = {k: [r.get(k) for r in history] for k in _REQUIRED}
    elif isinstance(history, dict):
        columns = {}
        for k in _REQUIRED:
            if not isinstance(history.get(k), list):
                raise ValueError(f"{where}: history column \"{k}\" missing or not a list")
            columns[k] = history[k]
    else:
        raise ValueError(f"{where}: history must be a list of records or an object of columns, not a "
                         f"{type(history).__name__}")
    n = len(columns["iteration"])
    if n == 0:
        raise ValueError(f"{where}: an empty history (no records to plot)")
    for k, column in columns.items():
        if len(column) != n:
            raise ValueError(f"{where}: history column \"{k}\" has {len(column)} entries, \"iteration\" has {n}")
        bad = [x for x in column if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x)]
        if bad:
            raise ValueError(f"{where}: history column \"{k}\" holds {bad[0]!r}, not a finite number")


def result_runs(result) -> list:
    """The runs of a solve result as arrays, one dict per restart.

    Parameters
    ----------
    result : SolveResult, dict or path
        A :class:`~decpomdp.solver.SolveResult`, or a result document
        (its ``"runs"``; a document with only the top-level ``"history"``
        gives the best run alone).

    Returns
    -------
    list of dict
        Keys ``restart``, ``planner`` (its name, None where the file has
        none), ``iteration``, ``likelihood``, ``value``, ``seconds`` (arrays),
        ``phase`` (a list) and ``best`` (bool: the run of the returned policy).

    Examples
    --------
    >>> import decpomdp as dp
    >>> r = dp.solve(dp.models.dectiger(), nodes=2, restarts=2, max_iter=5, algorithm="em")
    >>> runs = result_runs(r)
    >>> len(runs), runs[0]["value"].shape, sum(run["best"] for run in runs)
    (2, (6,), 1)
    """
    def arrays(history):
        columns = history_columns(history)
        out = {k: np.asarray(v, dtype=float) for k, v in columns.items() if k != "phase"}
        out["phase"] = list(columns["phase"])
        return out

    if not isinstance(result, dict) and not hasattr(result, "runs"):
        result = read_result(result)
    if isinstance(result, dict):
        check_result(result)
        entries = result.get("runs")
        if not entries:
            return [{"restart": 0, "planner": None, "best": True, **arrays(result["history"])}]
        out = [{"restart": entry.get("restart", i), "planner": entry.get("planner"), **arrays(entry["history"]),
                "best": False}
               for i, entry in enumerate(entries)]
        best = int(np.argmax([e.get("value", r["value"][-1]) for e, r in zip(entries, out)]))
        best_value = result.get("value")
        if best_value is not None:
            matches = [i for i, e in enumerate(entries) if e.get("value") == best_value]
            best = matches[0] if matches else best
        out[best]["best"] = True
        return out
    best = result.runs.index(result.best) if result.runs else -1
    return [{"restart": r.restart if r.restart is not None else i, "planner": r.planner, "best": i == best,
             **arrays(r.history)}
            for i, r in enumerate(result.runs)]
