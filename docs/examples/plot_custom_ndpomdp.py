"""
A custom ND-POMDP from named factors
====================================

Three agents on a line, 0 - 1 - 2 (Nair et al.'s networked DEC-POMDPs): each
watches its own site, quiet or busy, that only its own action influences, and
hears only its own site.  Each link pays 10 when both of its agents act while
both their sites are busy, and acting costs 1.  The reward is one factor per
link, so the solver sees the locality: the plan computes each link on its own
sub-network (the ``decomposed`` engine).
"""

import numpy as np

import decpomdp as dp
from decpomdp.dbn import Factor, Variable
from decpomdp.draw import draw_dbn

# P(s' | s, a), axes (s, a, s'): a busy site calms down w.p. 0.6 when acted on
# (0.1 otherwise); a quiet site gets busy w.p. 0.3 whatever the agent does.
T = np.array([[[0.7, 0.3], [0.7, 0.3]], [[0.1, 0.9], [0.6, 0.4]]])
Z = np.array([[0.8, 0.2], [0.2, 0.8]])  # P(o' | s'): noise is likelier at a busy site

agents, states, initial, transitions, observations = [], [], [], [], []
for i in range(3):
    s = Variable(f"s{i}", ["quiet", "busy"])
    agent = dp.Agent(str(i), Variable(f"a{i}", ["wait", "act"]), Variable(f"o{i}", ["calm", "noise"]))
    agents.append(agent)
    states.append(s)
    initial.append(Factor([0.5, 0.5], [s.name], children=[s.name]))
    transitions.append(Factor(T, [s.name, agent.action.name, s.next], children=[s.next]))
    observations.append(Factor(Z, [s.next, agent.observation.next], children=[agent.observation.next]))


def link(i, j):
    """R_ij(s_i, s_j, a_i, a_j): +10 for a joint act on two busy sites, -1 per act."""
    R = np.zeros((2, 2, 2, 2))
    R[1, 1, 1, 1] = 10.0
    R -= np.array([0.0, 1.0])[None, None, :, None] + np.array([0.0, 1.0])[None, None, None, :]
    return Factor(R, [f"s{i}", f"s{j}", f"a{i}", f"a{j}"], name=f"r{i}-{j}")


model = dp.DecPOMDP(agents, states, initial, transitions, observations, [link(0, 1), link(1, 2)],
                    discount=0.9, name="custom-ndpomdp")
print(model)

# %%
# Validation: a row that does not sum to one is refused, with the factor named
# (nothing is renormalised silently; ``normalize=True`` is the explicit opt-in).
try:
    Factor([[0.9, 0.2], [0.2, 0.8]], ["s0", "s0'"], children=["s0'"], name="bad")
except dp.FactorError as error:
    print("FactorError:", error)

# %%
# The plan: which engine, why, and the sizes.
policy = dp.random_policy(model, nodes=2, seed=0)
print(dp.plan(model, policy))

# %%
# EM, and the network the model declares.
result = dp.solve(model, nodes=2, restarts=2, seed=0, max_iter=150, algorithm="em")
print(f"random 2-node policy {dp.evaluate(model, policy):.3f}; EM {result.value:.3f}")
dbn = draw_dbn(model)
