"""Time the .dpomdp reader on every benchmark file in ../shared/problems.

Run from anywhere: ``python benchmarks/parse_speed.py [--repeat K]``.  The
files are found beside the repository (``<repo>/../shared/problems``), never
copied into it.  Each file is parsed ``K`` times (default 3) and the best time
is reported, with the model's sizes; files the reader refuses (MADP's
``example.dpomdp`` is a syntax demonstration, not a valid model) are listed
with the line it blames.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PROBLEMS = REPO.parent / "shared" / "problems"

sys.path.insert(0, str(REPO))  # run from a checkout without installing

from decpomdp.models.formats import DpomdpParseError, load_dpomdp  # noqa: E402


def best_time(path: Path, repeat: int):
    """``(seconds, model)`` of the fastest of ``repeat`` parses."""
    best, model = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        model = load_dpomdp(path)
        best = min(best, time.perf_counter() - start)
    return best, model


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="parses per file; the best time is shown")
    parser.add_argument("--dir", type=Path, default=PROBLEMS, help="directory of .dpomdp files")
    args = parser.parse_args(argv)
    if not args.dir.is_dir():
        print(f"no benchmark files: {args.dir} is not a directory", file=sys.stderr)
        return 1
    files = sorted(p for p in args.dir.iterdir() if p.name.endswith((".dpomdp", ".dpomdp.gz")))
    print(f"{'file':28s} {'size':>9s} {'seconds':>8s} {'|S|':>5s} {'|A_i|':>8s} {'|O_i|':>8s}")
    for path in files:
        size = f"{path.stat().st_size / 1000:.0f} kB"
        try:
            seconds, m = best_time(path, args.repeat)
        except DpomdpParseError as exc:
            print(f"{path.name:28s} {size:>9s} {'refused':>8s}  line {exc.line}: {exc.reason}")
            continue
        actions = ",".join(str(a.action.size) for a in m.agents)
        observations = ",".join(str(a.observation.size) for a in m.agents)
        print(f"{path.name:28s} {size:>9s} {seconds:8.3f} {m.n_states:5d} {actions:>8s} {observations:>8s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
