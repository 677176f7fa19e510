"""The measurements behind EM's documented defaults (README, "Defaults, measured").

1. Random starts: final Dec-Tiger values from uniform-then-normalised starts
   (``FSC.random``, the default) against Dirichlet(1) starts, same seeds.
2. Plateaus: the relative likelihood change per iteration along long runs
   (``tol=-1``, never stopped), at selected iterations, with the value there;
   it shows why a loose tolerance stops early.

    python benchmarks/em_defaults.py                 # Dec-Tiger parts (about a minute)
    python benchmarks/em_defaults.py --mars          # also Mars rovers, 2 nodes (about 10 minutes)
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices; threads only contend

import numpy as np  # noqa: E402

import decpomdp as dp  # noqa: E402
from decpomdp.controllers import FSC, JointPolicy  # noqa: E402
from decpomdp.solver import restart_seeds  # noqa: E402
from decpomdp.em import run_em  # noqa: E402

PROBLEMS = Path(__file__).resolve().parent.parent.parent / "shared" / "problems"
CHECKPOINTS = [100, 300, 1000, 2000, 3000, 4000, 5000, 6000]


def dirichlet_start(model, nodes, rng):
    return JointPolicy([
        FSC(rng.dirichlet(np.ones(nodes)), rng.dirichlet(np.ones(a.action.size), size=nodes),
            rng.dirichlet(np.ones(nodes), size=(nodes, a.observation.size)))
        for a in model.agents
    ])


def starts_study(seeds: int, iterations: int):
    m = dp.models.dectiger()
    print(f"1. Dec-Tiger final values, {seeds} seeds, {iterations} iterations, tol 1e-13")
    print(f"{'start':>10} {'nodes':>5}  values (sorted)                                   beats -19")
    for nodes in (3, 5):
        for name, make in (("uniform", lambda rng: dp.random_policy(m, nodes, seed=rng)),
                           ("dirichlet", lambda rng: dirichlet_start(m, nodes, rng))):
            values = sorted(run_em(m, make(np.random.default_rng(s)), max_iter=iterations, tol=1e-13,
                                   accelerate="none").value
                            for s in range(seeds))
            shown = " ".join(f"{v:.1f}" for v in values)
            print(f"{name:>10} {nodes:>5}  {shown:50s} {sum(v > -19 for v in values)}/{seeds}", flush=True)


def plateau_study(model, nodes: int, restarts: int, iterations: int, label: str):
    print(f"\n2. {label}, {nodes} nodes: value and relative likelihood change at iterations {CHECKPOINTS}")
    for k, child in enumerate(restart_seeds(0, restarts)):
        r = run_em(model, dp.random_policy(model, nodes, seed=np.random.default_rng(child)),
                   max_iter=iterations, tol=-1, accelerate="none")
        L = np.array([h.likelihood for h in r.history])
        rel = np.abs(np.diff(L)) / L[:-1]
        cells = [f"{i}: {r.history[i].value:.3f} ({rel[i - 1]:.1e})" for i in CHECKPOINTS if i < len(L)]
        print(f"  restart {k}: " + ", ".join(cells), flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--mars", action="store_true", help="also the Mars rovers plateau study (slow)")
    args = parser.parse_args(argv)
    starts_study(args.seeds, 4000)
    plateau_study(dp.models.dectiger(), 4, 4, 4000, "Dec-Tiger")
    if args.mars:
        if not (PROBLEMS / "Mars.dpomdp").exists():
            print(f"Mars.dpomdp not found in {PROBLEMS}", file=sys.stderr)
            return 2
        plateau_study(dp.load(PROBLEMS / "Mars.dpomdp", discount=0.9), 2, 2, 6000, "Mars rovers")
    return 0


if __name__ == "__main__":
    sys.exit(main())
