"""The engines: each computes values and E-steps for the (model, policy) structures it applies to.

``dense`` and ``series`` work on the general policy network (any model, any
controller); ``sparse`` on the reachability-sparse joint chain of flat
models; ``decomposed`` runs one engine per reward group on its sub-network;
``factored`` approximates the messages over clusters of variables for
models too large to enumerate.
:func:`decpomdp.inference.plan` chooses among them.
"""

from .base import (ENGINES, Assessment, Engine, EngineError, EStep, GroupPlan, PlanFacts, ValueFunction, interface_sizes,
                   register)
from .decomposed import DecomposedEngine
from .factored import EXACT_LIMIT, FactoredEngine
from .general import DENSE_LIMIT, DenseEngine, SeriesEngine
from .sparse import MooreView, SparseEngine

__all__ = [
    "DENSE_LIMIT",
    "ENGINES",
    "EXACT_LIMIT",
    "Assessment",
    "DecomposedEngine",
    "DenseEngine",
    "EStep",
    "Engine",
    "EngineError",
    "FactoredEngine",
    "GroupPlan",
    "MooreView",
    "PlanFacts",
    "SeriesEngine",
    "SparseEngine",
    "ValueFunction",
    "interface_sizes",
    "register",
]
