"""
Solve Dec-Tiger and draw the controllers
========================================

The two-agent tiger problem (Nair et al. 2003): a tiger behind one of two
doors, treasure behind the other; each agent hears the tiger, noisily, and
both must open the same door.  EM plans four-node stochastic controllers from
ten random starts; the best restart's policy is drawn, one panel per agent.
"""

# %%
# The model and its two-slice DBN
# -------------------------------
# ``dp.models.dectiger()`` is the built-in (``dectiger:K`` for K agents);
# :func:`decpomdp.draw.draw_dbn` draws its network in columns by slice and
# kind: the state and the actions at time t, the state and the observations
# at t + 1, and the reward as a utility node below.
import decpomdp as dp
from decpomdp.draw import draw_dbn, draw_policy

model = dp.models.dectiger()
print(model)
dbn = draw_dbn(model)

# %%
# EM with random restarts
# -----------------------
# At most 1000 iterations per restart so the page builds in seconds (the
# paper's experiment runs to convergence).  Most starts end in the "always
# listen" optimum at -20; one of these ten escapes it: restarts matter here.
em = dp.solve(model, nodes=4, restarts=10, seed=0, max_iter=1000, algorithm="em")
print(f"plain EM: best value {em.value:.3f} after {len(em.history)} iterations of the best restart")
print("values of the restarts:", [round(run.value, 3) for run in em.runs])

# %%
# The default algorithm, the pipeline
# ------------------------------------
# Restarts take turns among starts EM cannot reach from random policies.
# Restart 0 is EM's own restart 0 (3 nodes) polished by greedy sweeps: here it
# ends at -150, both agents opening the same door blindly, where no single
# agent's change helps.  Restart 1 is a periodic controller from a point-based
# finite-horizon search (MBDP) improved by EM and the sweeps: 13.449, the best
# known value (Peri: 13.45).  Then come a one-node Mealy controller, the best
# open-loop policy, other periodic shapes, ...
result = dp.solve(model, nodes=3, restarts=2, seed=0, max_iter=300)
print(f"pipeline: best value {result.value:.3f}; restarts {[round(run.value, 3) for run in result.runs]}; "
      f"controller sizes {[c.size for c in result.policy.controllers]}")

# %%
# Exact evaluation and a Monte Carlo check agree:
sim = dp.simulate(model, result.policy, episodes=3000, seed=1)
print(f"exact {dp.evaluate(model, result.policy):.3f}, simulated {sim.describe()}")

# %%
# The controllers
# ---------------
# The best restart's controllers are periodic (3 layers of 3 nodes): one
# column per layer.  Each box is a node with its action (``start`` marks where
# the controller begins); each arrow ``n -> n'`` lists the observations on
# which the controller moves there (``any``: both).  A probability is printed
# only where it is below 1; here the controllers are deterministic.
controllers = draw_policy(result.policy, model=model)
# sphinx_gallery_thumbnail_number = 2
