"""Policies: stochastic controllers as factors, and joint policies of N agents.

:class:`Controller` holds any conditional tables over node, action and
observation roles; :class:`FSC` is the paper's Moore controller,
:class:`Mealy` a controller whose action depends on its node and last observation;
:class:`JointPolicy` holds one controller per agent (ties by shared objects)
and reads and writes the ``decpomdp-fsc/1`` policy file; :mod:`.periodic`
builds periodic FSCs (layers of nodes, each moving to the next layer).
"""

from .controller import ACTION, OBSERVATION, Controller, PolicyError, node_variable_name
from .fsc import FSC
from .mealy import Mealy
from .joint import FORMAT, BoundPolicy, JointPolicy, check_policy, check_sizes, generator, random_policy
from .periodic import check_periodic, layer_of, periodic_from_choices, periodic_fsc, periodic_mask

__all__ = [
    "ACTION",
    "BoundPolicy",
    "Controller",
    "FORMAT",
    "FSC",
    "JointPolicy",
    "Mealy",
    "OBSERVATION",
    "PolicyError",
    "check_periodic",
    "layer_of",
    "node_variable_name",
    "periodic_from_choices",
    "periodic_fsc",
    "periodic_mask",
    "random_policy",
]
