"""decpomdp: multi-agent planning as probabilistic inference.

Models are two-slice DBNs of named factors; policies are stochastic
finite-state controllers; EM (Kumar & Zilberstein, UAI 2010) and the other
planners plan them; the solver runs any planner's restarts.

Examples
--------
>>> import decpomdp as dp
>>> m = dp.models.dectiger()
>>> pol = dp.random_policy(m, nodes=2, seed=0)
>>> isinstance(dp.evaluate(m, pol), float)
True
"""

from . import dbn, em, inference, models, planners, runs, solver
# modelling
from .dbn import Factor, Variable
from .models import Agent, DecPOMDP
# files
from .models import load, save
# policies
from .controllers import FSC, Controller, JointPolicy, Mealy, random_policy
# computing
from .em import e_step
from .inference import Plan, evaluate, plan, simulate, value_function
from .planners import planner_names, register_planner
from .solver import Settings, solve
# errors
from .controllers import PolicyError
from .controllers.joint import PolicyWarning
from .dbn import FactorError, NetworkError
from .planners import PlannerError
from .solver import CheckpointError, SettingsError
from .files import ResourceError
from .inference import EngineError, EvaluationError
from .models import DpomdpParseError, FlatteningWarning, ModelError, NdpomdpParseError, NdpomdpWarning

__version__ = "0.1.0"

__all__ = [
    # modelling
    "Agent",
    "DecPOMDP",
    "Factor",
    "Variable",
    # files
    "load",
    "save",
    # policies
    "Controller",
    "FSC",
    "JointPolicy",
    "Mealy",
    "random_policy",
    # computing
    "Plan",
    "Settings",
    "e_step",
    "evaluate",
    "plan",
    "planner_names",
    "register_planner",
    "simulate",
    "solve",
    "value_function",
    # errors
    "CheckpointError",
    "DpomdpParseError",
    "EngineError",
    "EvaluationError",
    "FactorError",
    "ModelError",
    "NdpomdpParseError",
    "FlatteningWarning",
    "NdpomdpWarning",
    "NetworkError",
    "PlannerError",
    "PolicyError",
    "PolicyWarning",
    "ResourceError",
    "SettingsError",
    # subpackages
    "dbn",
    "em",
    "inference",
    "models",
    "planners",
    "runs",
    "solver",
]
