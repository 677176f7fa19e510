"""The built-in model families, one module per family.

Each module states its problem, the sources of its numbers and where it
follows a reference file rather than the published description, and builds
the :class:`~decpomdp.models.DecPOMDP`.  The families depend only on the model
type and its flat helpers; :mod:`decpomdp.models.registry` names them for
model specs such as ``"dectiger:3"``, and :mod:`decpomdp.models` exports
their builders.
"""

from .broadcast import broadcast_channel
from .dectiger import dectiger
from .firefighting import firefighting
from .meeting import meeting_grid
from .random_nd import random_coupled, random_ndpomdp
from .recycling import recycling_robots
from .recycling_team import recycling_team
from .sensors import LAYOUTS, chain, grid, layout, random_layout, sensor_network

__all__ = [
    "LAYOUTS",
    "broadcast_channel",
    "chain",
    "dectiger",
    "firefighting",
    "grid",
    "layout",
    "meeting_grid",
    "random_coupled",
    "random_layout",
    "random_ndpomdp",
    "recycling_robots",
    "recycling_team",
    "sensor_network",
]
