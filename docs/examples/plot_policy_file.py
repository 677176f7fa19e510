"""
Evaluating and simulating a policy file
=======================================

A solve's policy is written as a ``decpomdp-fsc/1`` JSON document (the same
file ``decpomdp solve --out`` writes); it can be read back, evaluated exactly
(:func:`decpomdp.evaluate`) and simulated (:func:`decpomdp.simulate`), here
and on the command line (``decpomdp evaluate MODEL policy.json``,
``decpomdp simulate MODEL policy.json --episodes N``).
"""

import json
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

import decpomdp as dp

model = dp.models.get("recycling")
result = dp.solve(model, nodes=2, restarts=2, seed=0, max_iter=200, algorithm="em")

folder = Path(tempfile.mkdtemp())
path = folder / "policy.json"
result.policy.save(path, discount=model.discount)
doc = json.loads(path.read_text())
print(doc["format"], "with", len(doc["agents"]), "agents; agent 1's nu =", doc["agents"][0]["nu"])

# %%
# Read it back: the exact value, and Monte Carlo estimates of it as the
# number of episodes grows (the interval shrinks as 1/sqrt(episodes)).
policy = dp.JointPolicy.load(path, model=model)
exact = dp.evaluate(model, policy)
print(f"exact value {exact:.4f}")
episodes = [100, 300, 1000, 3000]
sims = [dp.simulate(model, policy, episodes=n, seed=1) for n in episodes]
for n, s in zip(episodes, sims):
    print(f"{n:5d} episodes: {s.mean:.3f} +- {s.half_width:.3f} (95% interval)")

# %%
fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
ax.errorbar(episodes, [s.mean for s in sims], yerr=[s.half_width for s in sims], fmt="o", capsize=4,
            label="simulated, 95% interval")
ax.axhline(exact, color="k", lw=1, label="exact")
ax.set_xscale("log")
ax.set_xlabel("episodes")
ax.set_ylabel("value")
ax.set_title(f"{model.name}: the policy file's value")
ax.legend()
print(f"largest deviation: {max(abs(s.mean - exact) / s.stderr for s in sims):.2f} standard errors")
