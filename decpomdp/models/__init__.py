"""DEC-POMDP models: the model type, built-in benchmarks, model specs and file formats."""

from .builtins import (broadcast_channel, dectiger, firefighting, layout, meeting_grid, random_coupled,
                       random_ndpomdp, recycling_robots, recycling_team, sensor_network)
from .dpomdp import DpomdpParseError
from .flat import from_joint_tables, joint_tables, make_agents
from .io import load, save
from .model import Agent, DecPOMDP, ModelError
from .ndpomdp import NdpomdpParseError, NdpomdpWarning
from .registry import BUILTINS, Builtin, get, names

__all__ = [
    "Agent",
    "BUILTINS",
    "Builtin",
    "DecPOMDP",
    "DpomdpParseError",
    "ModelError",
    "NdpomdpParseError",
    "NdpomdpWarning",
    "broadcast_channel",
    "dectiger",
    "firefighting",
    "from_joint_tables",
    "get",
    "joint_tables",
    "layout",
    "load",
    "make_agents",
    "meeting_grid",
    "names",
    "random_coupled",
    "random_ndpomdp",
    "recycling_robots",
    "recycling_team",
    "save",
    "sensor_network",
]
