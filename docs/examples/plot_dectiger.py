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
# :func:`decpomdp.draw.draw_dbn` draws its network: state, actions and
# observations in two slices, and the reward as a utility node.
import decpomdp as dp
from decpomdp.draw import draw_dbn, draw_policy

model = dp.models.dectiger()
print(model)
dbn = draw_dbn(model, size=(700, 420))

# %%
# EM with random restarts
# -----------------------
# At most 1000 iterations per restart so the page builds in seconds (the
# paper's experiment runs to convergence).  Most starts end in the "always
# listen" optimum at -20; one of these ten escapes it: restarts matter here.
result = dp.solve(model, nodes=4, restarts=10, seed=0, max_iter=1000)
print(f"best value {result.value:.3f} after {len(result.history)} iterations of the best restart")
print("values of the restarts:", [round(run.value, 3) for run in result.runs])

# %%
# Exact evaluation and a Monte Carlo check agree:
sim = dp.simulate(model, result.policy, episodes=3000, seed=1)
print(f"exact {dp.evaluate(model, result.policy):.3f}, simulated {sim.mean:.3f} +- {sim.stderr:.3f}")

# %%
# The controllers
# ---------------
# Each node shows its start probability and action distribution; each arrow
# ``n -> n'`` an observation and ``P(n' | n, o)``, wider the likelier.
controllers = draw_policy(result.policy, model=model, size=(1000, 500))
# sphinx_gallery_thumbnail_number = 2
