"""Time the .dpomdp reader on every benchmark file in ../shared/problems.

Run from anywhere: ``python benchmarks/parse_speed.py [--repeat K] [--dir DIR] [--out DIR] [--quick]``.
The files are found beside the repository (``<repo>/../shared/problems``),
never copied into it.  Each file is parsed ``K`` times (default 3) by
:func:`decpomdp.models.load_dpomdp` and the best wall time is reported (with
the CPU time of that parse), with the model's sizes; files the reader refuses
(MADP's ``example.dpomdp`` is a syntax demonstration, not a valid model) are
listed with the line it blames.  ``--quick``: the files under 100 kB, parsed once.
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import decpomdp as dp  # noqa: E402


def best_time(path: Path, repeat: int):
    """``(timing, model)``: the fastest of ``repeat`` parses (:class:`harness.Timing`) and the model."""
    runs = [harness.timed(dp.models.load_dpomdp, path) for _ in range(repeat)]
    best = min(runs, key=lambda t: t.wall)
    return best, best.value


def main(argv=None) -> int:
    parser = harness.parser(__doc__, quick="the files under 100 kB, parsed once")
    parser.add_argument("--repeat", type=int, default=3, help="parses per file; the best time is shown")
    parser.add_argument("--dir", type=Path, default=harness.PROBLEMS, help="directory of .dpomdp files")
    args = harness.parse_args(parser, argv)
    if not args.dir.is_dir():
        print(f"no benchmark files: {args.dir} is not a directory", file=sys.stderr)
        return 1
    files = sorted(p for p in args.dir.iterdir() if p.name.endswith((".dpomdp", ".dpomdp.gz")))
    if args.quick:
        files, args.repeat = [p for p in files if p.stat().st_size < 100_000], 1
    table = harness.Table(["file", "size", "seconds (wall)", "CPU s", "|S|", "|A_i|", "|O_i|"],
                          title=f"The .dpomdp reader: best of {args.repeat} parses per file")
    rows = []
    for path in files:
        size = path.stat().st_size
        try:
            best, m = best_time(path, args.repeat)
        except dp.DpomdpParseError as exc:
            table.add(path.name, f"{size / 1000:.0f} kB", "refused", "", f"line {exc.line}: {exc.reason}", "", "")
            rows.append({"file": path.name, "bytes": size, "refused": {"line": exc.line, "reason": exc.reason}})
            continue
        actions = [a.action.size for a in m.agents]
        observations = [a.observation.size for a in m.agents]
        rows.append({"file": path.name, "bytes": size, "wall": best.wall, "cpu": best.cpu, "states": m.n_states,
                     "actions": actions, "observations": observations})
        table.add(path.name, f"{size / 1000:.0f} kB", f"{best.wall:.3f}", f"{best.cpu:.3f}", m.n_states,
                  ",".join(map(str, actions)), ",".join(map(str, observations)))
    if args.out:
        for path in harness.write_results("parse_speed", rows, table.markdown(), args.out, args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
