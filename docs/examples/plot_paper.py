"""
The paper's table and plots, at a small size
============================================

Kumar & Zilberstein (UAI 2010), section 5: EM on the benchmarks with
discount 0.9, best and mean value over random restarts, for several
controller sizes.  Here on the built-in broadcast channel, recycling robots,
meeting on a 2 x 2 grid and Dec-Tiger, with 3 restarts of at most 150
iterations each (the paper: 10 restarts to convergence; the full experiment
is ``python benchmarks/paper.py`` in a checkout of the repository).
"""

import time

import matplotlib.pyplot as plt
import numpy as np

import decpomdp as dp

problems = {"broadcast channel": "broadcast", "recycling robots": "recycling",
            "meeting 2 x 2": "meeting", "Dec-Tiger": "dectiger"}
sizes = [1, 2, 3]
rows = {}
for title, spec in problems.items():
    model = dp.models.get(spec, discount=0.9)
    for nodes in sizes:
        t0 = time.perf_counter()
        result = dp.solve(model, nodes=nodes, restarts=3, seed=0, max_iter=150, algorithm="em")
        values = [run.value for run in result.runs]
        rows[title, nodes] = (max(values), float(np.mean(values)), time.perf_counter() - t0)

print(f"{'problem':20} {'nodes':>5} {'best':>9} {'mean':>9} {'seconds':>8}")
for (title, nodes), (best, mean, secs) in rows.items():
    print(f"{title:20} {nodes:5d} {best:9.3f} {mean:9.3f} {secs:8.2f}")

# %%
# Value against controller size, and against time, as in the paper's figures.
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), layout="constrained")
for title in problems:
    best = [rows[title, n][0] for n in sizes]
    secs = [rows[title, n][2] for n in sizes]
    axes[0].plot(sizes, best, "o-", label=title)
    axes[1].plot(secs, best, "o-", label=title)
axes[0].set_xlabel("controller nodes")
axes[0].set_xticks(sizes)
axes[1].set_xscale("log")
axes[1].set_xlabel("seconds (3 restarts)")
for ax in axes:
    ax.set_ylabel("best value")
axes[0].legend(fontsize=8)
fig.suptitle("EM on the paper's small benchmarks (gamma = 0.9)")
