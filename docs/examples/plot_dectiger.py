"""
Solve Dec-Tiger and draw the controllers
========================================

The two-agent tiger problem: EM from random starts, the best restart's value,
and each agent's finite-state controller as a picture.
"""

import decpomdp as dp
from decpomdp.draw import draw_policy

model = dp.models.dectiger()
result = dp.solve(model, nodes=2, restarts=3, seed=0, max_iter=200)
print(f"best value {result.value:.3f}")
fig = draw_policy(result.policy, model=model, size=(900, 450))
