"""A planner of your own, run by decpomdp's solver: random search over deterministic controllers.

A planner is a function of a context (the model, the settings, the restart's
random generator, the deadline, ``evaluate``).  This one draws deterministic
controllers and yields each one better than the last; the solver evaluates
and records every yielded policy, stops at the time limit or on Ctrl-C, keeps
the best, and runs the restarts here or on worker processes, with
checkpoints, exactly as it runs EM.

Run:  python examples/random_search.py
"""

import decpomdp as dp

#: Controllers drawn per restart.
DRAWS = 300


def random_search(context):
    """Yield random deterministic controllers of ``Settings.nodes`` nodes, each better than the last."""
    best = float("-inf")
    for _ in range(DRAWS):
        if context.late():  # the solver stops pulling at the deadline; this spares the last draw
            return
        policy = dp.random_policy(context.model, context.settings.nodes, seed=context.rng)
        policy = dp.planners.round_policy(policy)  # every distribution to its likeliest entry
        value = context.evaluate(policy)  # the solve's engine; yielding it again costs nothing
        if value > best:
            best = value
            yield policy


if __name__ == "__main__":  # the guard lets worker processes import this file
    dp.register_planner("random-search", random_search)
    model = dp.models.dectiger()
    result = dp.solve(model, algorithm="random-search", nodes=2, restarts=4, workers=2, seed=0)
    for run in result.runs:
        print(f"restart {run.restart}: {len(run.history)} improvements, best {run.value:.4f}")
    print(f"best {result.value:.4f}; dp.evaluate says {dp.evaluate(model, result.policy):.4f}")
