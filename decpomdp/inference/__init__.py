"""Inference on the policy-augmented DBN: the plan choosing an engine, the
engines, exact evaluation, references and Monte Carlo simulation."""

from .bounds import Bounds, BoundsWarning, upper_bounds
from .engines import DENSE_LIMIT, ENGINES, Engine, EngineError, EStep, GroupPlan
from .evaluation import ValueFunction, evaluate, value_function
from .policy_network import PolicyNetwork, compile_network
from .plan import EXACT_VALUE_LIMIT, EXACT_VALUE_WORK, METHODS, CostWarning, EngineChoice, Plan, check_method, plan, value_plan
from .reference import flat_tables, reference_e_step, reference_local_e_step, reference_value
from .scale import EvaluationError, RewardScale, reward_scale
from .simulation import SimulationResult, simulate

__all__ = [
    "Bounds",
    "BoundsWarning",
    "CostWarning",
    "DENSE_LIMIT",
    "ENGINES",
    "EStep",
    "Engine",
    "EngineChoice",
    "EngineError",
    "EvaluationError",
    "GroupPlan",
    "METHODS",
    "Plan",
    "PolicyNetwork",
    "RewardScale",
    "SimulationResult",
    "ValueFunction",
    "check_method",
    "compile_network",
    "evaluate",
    "flat_tables",
    "plan",
    "value_plan",
    "EXACT_VALUE_LIMIT",
    "EXACT_VALUE_WORK",
    "reference_e_step",
    "reference_local_e_step",
    "reference_value",
    "reward_scale",
    "simulate",
    "upper_bounds",
    "value_function",
]
