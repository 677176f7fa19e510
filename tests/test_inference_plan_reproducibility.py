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
