"""The solver's behaviour as a fingerprint: values, trajectories and checkpoints of fixed solves.

A refactoring of the solver must not change what a solve computes.  This
script runs a fixed set of solves (``em``, ``improve`` and ``pipeline`` on a
few models and seeds, every pipeline start kind among them, a factored plan
with custom clusters) sequentially and without a time limit, and writes for
each the value and policy of every restart, every record of every history
(all columns but the seconds) and the checkpoint the solve leaves (its clock
removed).  ``--compare FILE`` reruns them and reports every difference from
a fingerprint recorded earlier, with the first record that differs; keys
added since are listed, not counted, and the stop labels of earlier versions
are read as :meth:`decpomdp.runs.StopReason.read` reads them.

The fingerprint file is a results document of the harness
(:func:`harness.document`: command, commit, date, machine, versions) with the
fingerprints as its figures; ``--compare`` also reads fingerprints recorded
before the harness (the bare figures).  ``--quick`` limits the solves to
:data:`QUICK` unless ``--only`` names others.

Usage::

    python benchmarks/behaviour.py --record benchmarks/results/behaviour.json
    python benchmarks/behaviour.py --compare benchmarks/results/behaviour.json [--only NAME ...] [--quick]
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import decpomdp as dp  # noqa: E402

#: name -> (model spec, dp.solve keywords)
CASES = {
    "tiger-em": ("dectiger", dict(algorithm="em", nodes=2, restarts=3, max_iter=200, seed=0)),
    "tiger-em-plain": ("dectiger", dict(algorithm="em", nodes=2, restarts=2, max_iter=60, seed=3,
                                        accelerate="none")),
    "tiger-improve": ("dectiger", dict(algorithm="improve", nodes=2, restarts=3, max_iter=200, seed=1)),
    "tiger-pipeline": ("dectiger", dict(algorithm="pipeline", nodes=3, restarts=8, max_iter=300, seed=0)),
    "recycling-pipeline": ("recycling", dict(algorithm="pipeline", nodes=2, restarts=6, max_iter=300, seed=2)),
    "broadcast-improve": ("broadcast", dict(algorithm="improve", nodes=2, restarts=2, max_iter=100, seed=0,
                                            floor=0.01)),
    "tiger3-pipeline": ("dectiger:3", dict(algorithm="pipeline", nodes=2, restarts=8, max_iter=100, seed=0)),
    "meeting-pipeline": ("meeting", dict(algorithm="pipeline", nodes=2, restarts=3, max_iter=100, seed=4)),
    "ndpomdp-pipeline": ("random-ndpomdp:4", dict(algorithm="pipeline", nodes=2, restarts=4, max_iter=50, seed=0)),
    "tiger-pipeline-seed5": ("dectiger", dict(algorithm="pipeline", nodes=2, restarts=4, max_iter=100, seed=5)),
    "tiger-em-seed7": ("dectiger", dict(algorithm="em", nodes=2, restarts=3, max_iter=50, seed=7, accelerate="none")),
    "fire-factored": ("firefighting:3", dict(algorithm="em", nodes=2, restarts=2, max_iter=15, seed=0,
                                             method="factored", clusters=[["h1", "h2", "n_1", "n_2"], ["h3", "h4", "n_3"]], episodes=200)),
}


#: The cheap solves ``--quick`` runs.
QUICK = ["tiger-em-plain", "tiger-em-seed7"]


def _rows(history) -> list:
    return [[r.iteration, r.likelihood, r.value, r.e_steps, r.m_steps, r.phase] for r in history]


def _checkpoint(path: Path) -> dict:
    doc = json.loads(path.read_text())
    doc.pop("elapsed", None)
    for part in ("finished", "partial"):
        for entry in doc.get(part, []):
            entry["records"] = [row[:3] + row[4:] for row in entry.get("records", [])]
    return doc


def fingerprint(name: str) -> dict:
    spec, fields = CASES[name]
    model = dp.models.get(spec)
    with tempfile.TemporaryDirectory() as tmp:
        ck = Path(tmp) / "ck.json"
        solved = harness.timed(dp.solve, model, checkpoint=ck, **fields)
        result, seconds = solved.value, solved.wall
        out = {"value": result.value, "likelihood": result.likelihood, "exact": result.exact,
               "estimate": None if result.estimate is None else [result.estimate.mean, result.estimate.stderr],
               "runs": [{"restart": r.restart, "value": r.value, "likelihood": r.likelihood, "stopped": r.stopped,
                         "converged": r.converged, "policy": r.policy.to_dict(), "history": _rows(r.history)}
                        for r in result.runs],
               "checkpoint": _checkpoint(ck)}
    print(f"{name:22s} {result.value:.10g}  {seconds:.1f} s", flush=True)
    return out


#: Stop labels of fingerprints recorded before decpomdp.runs.StopReason, as they read now.
LEGACY_STOPS = {"mbdp": "finished", "grown": "finished", "open-loop": "finished"}


def differences(old, new, where: str = "", added=None) -> list:
    """Paths where two JSON-like values differ (floats compared exactly).  Keys only in ``new``
    (what a later version adds) are collected in ``added``, not counted as differences."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(old) | set(new), key=str):
            if k not in old and added is not None:
                added.add(k)
            elif k not in old or k not in new:
                out.append(f"{where}.{k}: only in {'new' if k in new else 'old'}")
            elif k == "stopped" and isinstance(old[k], str):
                if LEGACY_STOPS.get(old[k], old[k]) != new[k]:
                    out.append(f"{where}.{k}: {old[k]!r} before, {new[k]!r} now")
            else:
                out += differences(old[k], new[k], f"{where}.{k}", added)
        return out
    if isinstance(old, list) and isinstance(new, list):
        if len(old) != len(new):
            return [f"{where}: {len(old)} entries before, {len(new)} now"]
        out = []
        for i, (a, b) in enumerate(zip(old, new)):
            out += differences(a, b, f"{where}[{i}]", added)
            if out:
                break  # the first differing entry is enough
        return out
    return [] if old == new else [f"{where}: {old!r} before, {new!r} now"]


def main(argv=None) -> int:
    parser = harness.parser(__doc__, out=False, quick=f"only the solves {', '.join(QUICK)} (unless --only)")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--record", metavar="FILE", help="write the fingerprints (a results document) to FILE")
    group.add_argument("--compare", metavar="FILE", help="rerun the solves and compare with the fingerprints in FILE")
    parser.add_argument("--only", nargs="*", choices=sorted(CASES))
    args = harness.parse_args(parser, argv)
    names = args.only or (QUICK if args.quick else list(CASES))
    if args.record:
        doc = {name: fingerprint(name) for name in names}
        name = Path(args.record).name.removesuffix(".json")
        Path(args.record).write_text(json.dumps(harness.document(name, doc, args.argv)) + "\n")
        return 0
    before = harness.figures(Path(args.compare))
    failed = 0
    added: set = set()
    for name in names:
        diff = differences(json.loads(json.dumps(before[name])), json.loads(json.dumps(fingerprint(name))), "",
                           added)
        if diff:
            failed += 1
            print(f"  {name}: {len(diff)} difference(s), first: {diff[0]}")
    print(f"{len(names) - failed} of {len(names)} solves unchanged"
          + (f" (keys added since: {', '.join(sorted(added))})" if added else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
