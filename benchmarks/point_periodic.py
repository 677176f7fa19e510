"""The point-based periodic search (one agent's backups) against the MBDP periodic start.

For each problem, 3 layers, seed 0: the MBDP search at the width it affords (``width ** agents``
at most ``MAX_JOINT_TREES``, as the pipeline's periodic starts use it, with their
``PERIODIC_ROUNDS``), then ``point_periodic_search`` at that width and one node wider.  Values are
the searches' own exact periodic evaluations; seconds are wall-clock, one process, side by side
in one run.

    python benchmarks/point_periodic.py                # every problem (minutes)
    python benchmarks/point_periodic.py --quick        # Dec-Tiger only: checks the script
    python benchmarks/point_periodic.py --out benchmarks/results

``--out DIR`` writes ``point_periodic.json`` and ``.md`` there (:func:`harness.write_results`).
"""

from __future__ import annotations

import harness  # first: one BLAS thread unless set, before numpy is imported

import time  # noqa: E402
import warnings  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.planners import mbdp_search, point_periodic_search  # noqa: E402
from decpomdp.planners.periodic import MAX_JOINT_TREES, PERIODIC_ROUNDS  # noqa: E402

PROBLEMS = harness.PROBLEMS
#: (label, source): two agents first, then more.
PROBLEM_SET = [
    ("Dec-Tiger", "dectiger"),
    ("recycling", PROBLEMS / "recycling.dpomdp"),
    ("broadcast", PROBLEMS / "broadcastChannel.dpomdp"),
    ("meeting 2x2", "meeting"),
    ("dectiger:3", "dectiger:3"),
    ("firefighting:3", "firefighting:3"),
    ("recycling-team:3", "recycling-team:3"),
    ("recycling-team:4", "recycling-team:4"),
    ("firefighting:4", "firefighting:4"),
]
NODES = 3


def load(source):
    """The model, at discount 0.9 where its file says 1 (no infinite-horizon value), as quality.py."""
    warnings.simplefilter("ignore")
    model = dp.models.load(source) if not isinstance(source, str) else dp.models.get(source)
    return model.with_discount(0.9) if model.discount >= 1.0 else model


def capped(width: int, agents: int) -> int:
    while width > 1 and width ** agents > MAX_JOINT_TREES:
        width -= 1
    return width


def main(argv=None) -> int:
    parser = harness.parser(__doc__, quick="Dec-Tiger only")
    args = harness.parse_args(parser, argv)
    problems = PROBLEM_SET[:1] if args.quick else PROBLEM_SET
    table = harness.Table(["problem", "agents", "MBDP width", "MBDP value", "MBDP s", "point width",
                           "point value", "point s", "point >= MBDP", "point (+1) width", "point (+1) value",
                           "point (+1) s"],
                          title="Point-based periodic search against the MBDP start (3 layers, seed 0)")
    rows = []
    for label, source in problems:
        model = load(source)
        n = model.n_agents
        w = capped(NODES, n)
        t = time.perf_counter()
        search = mbdp_search(model, 3, w, seed=0, rounds=PERIODIC_ROUNDS)
        mbdp_s = time.perf_counter() - t
        row = {"problem": label, "agents": n, "mbdp_width": w, "mbdp_value": search.value, "mbdp_seconds": mbdp_s}
        cells = []
        for width in (w, w + 1):
            t = time.perf_counter()
            r = point_periodic_search(model, 3, width, seed=0)
            cells.append((width, r.value, time.perf_counter() - t, r.start_width))
        (pw, pv, ps, _), (qw, qv, qs, q0) = cells
        row.update(point_width=pw, point_value=pv, point_seconds=ps, wider_width=qw, wider_value=qv,
                   wider_seconds=qs, wider_start_width=q0)
        rows.append(row)
        table.add(label, n, w, f"{search.value:.4f}", f"{mbdp_s:.1f}", pw, f"{pv:.4f}", f"{ps:.1f}",
                  "yes" if pv >= search.value - 1e-9 else "no", qw, f"{qv:.4f}", f"{qs:.1f}")
    if args.out:
        for path in harness.write_results("point_periodic", rows, table.markdown(), args.out, args.argv):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
