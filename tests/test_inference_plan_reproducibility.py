"""Random-greedy contraction plans above ten operands: the same within a process and in every
process (whatever the hash seed), and so the same solve."""

import json
import subprocess
import sys

import pytest

from builders import env_with_repo
from decpomdp.dbn import contraction


# -- contraction plans reproducible across processes -----------------------------------------------
#: The planned contraction of one E-step term of Dec-Tiger with 4 agents: 15 operands.
PLAN_SCRIPT = """
import json
import decpomdp as dp
from decpomdp.dbn import Slot, contraction
from decpomdp.inference.policy_network import compile_network
m = dp.models.dectiger(4)
net = compile_network(m, dp.random_policy(m, nodes=2, seed=0))
operands = ([Slot(net.state_inds, net.shape, "alpha")] + list(m.transitions) + list(m.observations)
            + net.step_slots + [Slot(net.next_inds, net.shape, "beta")])
"""
PRINT_PLAN = """
tree = contraction.ContractionTree(operands, (), contraction.choose_optimizer(len(operands)))
print(json.dumps({"n": len(operands), "cost": tree.cost, "steps": [[list(ins), out] for ins, out, _ in tree.steps]}))
"""
PRINT_SOLVE = """
r = dp.solve(m, nodes=2, restarts=1, seed=0, max_iter=20, tol=-1)
print(json.dumps({"solve": [[c.nu.tolist(), c.pi.tolist(), c.lam.tolist()] for c in r.policy.controllers]
                           + [r.value]}))
"""


def in_a_process(script, hash_seed):
    """Run ``script`` in a fresh interpreter whose string hashing (hence set order) is ``hash_seed``."""
    done = subprocess.run([sys.executable, "-c", PLAN_SCRIPT + script], capture_output=True, text=True,
                          env=dict(env_with_repo(), PYTHONHASHSEED=hash_seed), timeout=120)
    assert done.returncode == 0, done.stderr
    out = {}
    for line in done.stdout.splitlines():
        out.update(json.loads(line))
    return out


def test_random_greedy_plans_above_ten_operands_are_reproducible_within_a_process():
    space = {}
    exec(PLAN_SCRIPT, space)
    operands = space["operands"]
    assert len(operands) > contraction.DP_MAX_OPERANDS
    assert isinstance(contraction.choose_optimizer(len(operands)), contraction.RepeatableGreedy)
    plans = [[(list(ins), out) for ins, out, _ in contraction.ContractionTree(
        operands, (), contraction.choose_optimizer(len(operands))).steps] for _ in range(2)]
    assert plans[0] == plans[1]
    # Not trivially so: on 5 agents the greedy path alone costs more than the best randomised trial.
    space5 = {}
    exec(PLAN_SCRIPT.replace("dectiger(4)", "dectiger(5)"), space5)
    five = space5["operands"]
    greedy = contraction.ContractionTree(five, (), contraction.RepeatableGreedy(trials=1))
    best = contraction.ContractionTree(five, (), contraction.RepeatableGreedy())
    assert best.cost < greedy.cost


@pytest.mark.slow
def test_random_greedy_plans_and_solves_above_ten_operands_are_the_same_in_every_process():
    # README: "--workers K ... the result does not depend on K"; workers are spawned processes.
    first, second = (in_a_process(PRINT_PLAN + PRINT_SOLVE, seed) for seed in ("1", "2024"))
    assert first["n"] > contraction.DP_MAX_OPERANDS
    assert first["cost"] == second["cost"]
    assert first["steps"] == second["steps"]
    assert first["solve"] == second["solve"]  # bit for bit (floats at repr precision)


# -- the greedy trials against their plain reference -----------------------------------------------
def reference_trial(live, out, log_size, rng, noise):
    """One randomised greedy trial as its definition reads: every pair, in order, one draw each."""
    import math
    path, total = [], 0.0
    while len(live) > 1:
        seen = twice = thrice = 0
        for m in live:
            thrice |= twice & m
            twice |= seen & m
            seen |= m
        choice, choice_cost = None, math.inf
        for i in range(len(live)):
            for j in range(i + 1, len(live)):
                a, b = live[i], live[j]
                if not a & b and choice is not None:
                    continue
                keep = (a & b & thrice) | ((a ^ b) & twice) | ((a | b) & out)
                cost = math.exp(log_size(keep)) - math.exp(log_size(a)) - math.exp(log_size(b))
                if rng is not None:
                    cost += abs(cost) * noise * rng.standard_normal()
                if cost < choice_cost:
                    choice, choice_cost = (i, j, keep), cost
        i, j, keep = choice
        total += math.exp(log_size(live[i] | live[j]))
        path.append((i, j))
        live = [m for k, m in enumerate(live) if k not in (i, j)] + [keep]
    return path, total


def reference_greedy(inputs, output, size_dict, trials=32, noise=0.3):
    import numpy as np
    from decpomdp.dbn.contraction.paths import _masks
    terms, out, log_size = _masks(inputs, output, size_dict)
    best, best_cost = None, float("inf")
    for trial in range(trials):
        rng = None if trial == 0 else np.random.default_rng(trial)
        path, cost = reference_trial(list(terms), out, log_size, rng, noise)
        if cost < best_cost:
            best, best_cost = path, cost
    return best


@pytest.mark.parametrize("seed", range(12))
def test_greedy_paths_equal_the_plain_reference_on_random_contractions(seed):
    import numpy as np
    rng = np.random.default_rng(seed)
    names = [f"i{k}" for k in range(int(rng.integers(8, 30)))]
    sizes = {n: int(rng.integers(1, 6)) for n in names}
    inputs = [list(rng.choice(names, size=int(rng.integers(1, 5)), replace=False))
              for _ in range(int(rng.integers(11, 30)))]
    if seed % 3 == 0:  # some operands share nothing with the first two
        inputs = [["z0"], ["z1"]] + inputs
        sizes.update(z0=2, z1=3)
    used = sorted({i for t in inputs for i in t})
    output = list(rng.choice(used, size=int(rng.integers(0, 4)), replace=False))
    fast = contraction.RepeatableGreedy()(inputs, output, sizes)
    assert fast == reference_greedy(inputs, output, sizes)


def test_greedy_paths_equal_the_plain_reference_on_a_model_network():
    space = {}
    exec(PLAN_SCRIPT.replace("dectiger(4)", "dectiger(5)"), space)
    operands = space["operands"]
    inputs = [list(op.inds) for op in operands]
    sizes = {i: n for op in operands for i, n in zip(op.inds, op.shape)}
    assert contraction.RepeatableGreedy()(inputs, [], sizes) == reference_greedy(inputs, [], sizes)
