"""
Fire fighting with many agents: the factored engine
===================================================

In fire fighting on a line (``firefighting:N``: N agents, N + 1 houses, fire
levels 0-2) fire spreads between neighbouring houses, so every house's reward
depends, a few steps back, on every house: locality cannot split the model and
the exact engines would work on 3^(N+1) states times the joint controller
nodes.  Past 65,536 such entries the plan takes the ``factored`` engine:
forward messages kept as products of marginals over clusters (one per house,
with the nodes of the agent fighting there), expected counts as the
derivative of that approximate likelihood.  Its values are approximations, so
the solve also simulates the best policy; here it is set beside the
hand-written baseline (fight at a house where you see flames).
"""

import matplotlib.pyplot as plt

import decpomdp as dp
from decpomdp.planners import baseline_policy

model = dp.models.get("firefighting:6")
start = dp.random_policy(model, 2, seed=0)
print(dp.plan(model, start))

# %%
# A short solve: one restart, 35 iterations (the benchmark runs 50 at 5 to 50
# agents, ``benchmarks/factored.py``).  ``episodes`` sets the Monte Carlo
# estimate of the best policy's value.
result = dp.solve(model, nodes=2, restarts=1, max_iter=35, seed=0, episodes=3000, algorithm="em")
e = result.estimate
print(f"approximate value {result.value:.3f} (exact: {result.exact}); "
      f"simulated {e.mean:.3f} +- {e.half_width:.3f} (95% interval)")

# %%
# The same episodes for the baseline and for the random start.
rows = {"random start": start, "baseline": baseline_policy(model), "EM (factored)": result.policy}
estimates = {name: dp.simulate(model, pol, episodes=3000, seed=1) for name, pol in rows.items()}
for name, r in estimates.items():
    print(f"{name:14s} simulated {r.mean:8.3f} +- {r.half_width:.3f}   "
          f"approximate {dp.evaluate(model, rows[name]):8.3f}")

fig, ax = plt.subplots(figsize=(6, 3.2), layout="constrained")
names = list(estimates)
ax.barh(names, [estimates[n].mean for n in names],
        xerr=[estimates[n].half_width for n in names], color=["C7", "C1", "C0"])
ax.set_xlabel("simulated value (3,000 episodes, 95% interval)")
ax.set_title("firefighting:6, 2-node controllers")
