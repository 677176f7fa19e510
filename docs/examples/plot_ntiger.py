"""
N-agent Dec-Tiger: value and time against N
===========================================

``dectiger:N`` generalises Dec-Tiger to N agents.  The joint model grows
exponentially with N (2 states, 3^N joint actions, 2^N joint observations, and
2^N joint controller nodes for 2-node controllers), so the time per EM run
grows too.  A few restarts of short runs per N keep this page fast; the
values are those of the best restart.
"""

import time

import matplotlib.pyplot as plt

import decpomdp as dp

sizes = [2, 3, 4, 5]
values, seconds = [], []
for n in sizes:
    model = dp.models.get(f"dectiger:{n}")
    t0 = time.perf_counter()
    result = dp.solve(model, nodes=2, restarts=2, seed=0, max_iter=40, algorithm="em")
    seconds.append(time.perf_counter() - t0)
    values.append(result.value)
    print(f"N = {n}: value {result.value:8.3f}, {seconds[-1]:.2f} s, engine {dp.plan(model, result.policy).name}")

# %%
fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.6), layout="constrained")
left.plot(sizes, values, "o-")
left.set_xlabel("agents N")
left.set_ylabel("value of the best restart")
left.set_xticks(sizes)
right.semilogy(sizes, seconds, "s-", color="C1")
right.set_xlabel("agents N")
right.set_ylabel("seconds (2 restarts x 40 iterations)")
right.set_xticks(sizes)
fig.suptitle("Dec-Tiger with N agents, 2-node controllers")
