"""SoleCell: a robot-cell digital twin for robotic glue dispensing on shoe soles.

Units are millimetres and seconds throughout; metres exist only inside :mod:`cell.world`.
Quaternions are PyBullet's order (x, y, z, w).
"""

import logging

from .errors import (
    CellError,
    InputError,
    KnotError,
    LimitError,
    MeshError,
    OutputExistsError,
    ReachError,
    RimError,
    RobotModelError,
    ScanError,
    SimulationError,
)
from .world import World

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = [
    "__version__",
    # errors
    "CellError",
    "InputError",
    "KnotError",
    "LimitError",
    "MeshError",
    "OutputExistsError",
    "ReachError",
    "RimError",
    "RobotModelError",
    "ScanError",
    "SimulationError",
    # world
    "World",
]
