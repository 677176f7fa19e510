"""
A 50-agent sensor network with the decomposed E-step
====================================================

Sensor-network target tracking (Nair et al. 2005) on a chain of 50 sensors:
targets move among the cells between neighbouring sensors, and a target is
caught when both sensors beside its cell scan it.  The joint model is far too
large to write down (about 1e25 interface entries), but every reward factor
involves two neighbouring sensors, so the plan picks the ``decomposed``
engine: each reward group's messages and counts run on its own small
sub-network, and the work grows linearly with the number of hyperedges.
"""

import time

import decpomdp as dp
from decpomdp.plot import plot_result

model = dp.models.get("sensors-chain:50")
print(model)
print(dp.plan(model, dp.random_policy(model, nodes=2, seed=0)))

# %%
# EM on all 50 agents at once: two short restarts.
t0 = time.perf_counter()
result = dp.solve(model, nodes=2, restarts=2, seed=0, max_iter=25, algorithm="em")
print(f"value {result.value:.2f} in {time.perf_counter() - t0:.1f} s "
      f"({sum(len(run.history) for run in result.runs)} iterations in all)")

# %%
# The anytime history: value and likelihood against iterations and seconds,
# one line per restart (:func:`decpomdp.plot.plot_result`).
history = plot_result(result, size=(900, 560))
