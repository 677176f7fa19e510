"""DEC-POMDP models: the model type, built-in benchmarks, model specs and file formats.

The package is laid out by concept:

* :mod:`~decpomdp.models.model` (the :class:`DecPOMDP` type and its agents),
  :mod:`~decpomdp.models.flat` (joint tables, flat models from them),
  :mod:`~decpomdp.models.cache` (objects derived from a model, kept on it);
* :mod:`~decpomdp.models.registry` (model specs such as ``"dectiger:3"``:
  :func:`get`, :func:`names`, :data:`BUILTINS`) and
  :mod:`~decpomdp.models.io` (:func:`load` and :func:`save` by file type);
* :mod:`decpomdp.models.builtins`, one module per built-in family;
* :mod:`decpomdp.models.formats`, the file formats, each reader apart from
  its writer.

The builders, the model type, the registry, :func:`load` / :func:`save` and
the formats' loaders and errors are exported here.
"""

from .builtins import (broadcast_channel, dectiger, firefighting, layout, meeting_grid, random_coupled,
                       random_ndpomdp, recycling_robots, recycling_team, sensor_network)
from .flat import from_joint_tables, joint_tables, make_agents
from .formats import DpomdpParseError, NdpomdpParseError, NdpomdpWarning, load_dpomdp, load_ndpomdp, save_dpomdp
from .io import FlatteningWarning, load, save
from .model import Agent, DecPOMDP, ModelError, check_model
from .symmetry import interchangeable_agents, is_symmetric, swap_is_symmetry
from .registry import BUILTINS, Builtin, family_member, family_of, get, names

__all__ = [
    "Agent",
    "BUILTINS",
    "Builtin",
    "DecPOMDP",
    "DpomdpParseError",
    "FlatteningWarning",
    "ModelError",
    "NdpomdpParseError",
    "NdpomdpWarning",
    "broadcast_channel",
    "dectiger",
    "family_member",
    "family_of",
    "firefighting",
    "from_joint_tables",
    "get",
    "interchangeable_agents",
    "is_symmetric",
    "joint_tables",
    "layout",
    "load",
    "load_dpomdp",
    "load_ndpomdp",
    "make_agents",
    "meeting_grid",
    "names",
    "random_coupled",
    "random_ndpomdp",
    "recycling_robots",
    "recycling_team",
    "save",
    "save_dpomdp",
    "sensor_network",
    "swap_is_symmetry",
]
