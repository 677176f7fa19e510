"""
A planner of your own, in the solver's harness
==============================================

A new algorithm is compared with EM fairly only if it runs under the same
conditions: the same restarts and seeds, the same time limit, the same
exact evaluation of what it returns.  In decpomdp a planner is a function of
a context, and :func:`decpomdp.solve` runs it exactly as it runs EM: on
worker processes, with checkpoints, Ctrl-C and ``--time-limit``, writing the
same result file.  Here, random search over deterministic controllers
(``examples/random_search.py`` is the same planner as a script) against EM
on the recycling robots.
"""

# %%
# The planner
# -----------
# ``context.rng`` is drawn from the restart's own seed, so restart ``k`` draws
# the same controllers wherever it runs; ``context.evaluate`` is the value by
# the solve's engine.  Every yielded policy is evaluated and recorded; the
# solver keeps the best and stops pulling at the deadline.
import decpomdp as dp
from decpomdp.plot import plot_result


def random_search(context):
    best = float("-inf")
    for _ in range(300):
        if context.late():
            return
        policy = dp.planners.round_policy(dp.random_policy(context.model, context.settings.nodes, seed=context.rng))
        value = context.evaluate(policy)
        if value > best:
            best = value
            yield policy


dp.register_planner("random-search", random_search, replace=True)

# %%
# Four restarts on two workers
# ----------------------------
# The planner goes to the worker processes by value (cloudpickle), as a
# function defined in a notebook would; one defined in a module goes by
# reference.  The result is the sequential solve's, bit for bit.
model = dp.models.recycling_robots()
search = dp.solve(model, algorithm="random-search", nodes=2, restarts=4, seed=0, workers=2)
em = dp.solve(model, algorithm="em", nodes=2, restarts=4, seed=0)
for name, result in (("random search", search), ("EM", em)):
    print(f"{name:14s} best {result.value:.3f}; restarts {[round(r.value, 3) for r in result.runs]}")
print("the values are evaluate's:", all(r.value == dp.evaluate(model, r.policy) for r in search.runs))

# %%
# The anytime curves
# ------------------
# Each yielded improvement is a record of the run's history, as each EM
# iteration is for EM: the same plot reads both.
figures = [plot_result(search, size=(800, 420), title="random search, 4 restarts"),
           plot_result(em, size=(800, 420), title="EM, 4 restarts")]
