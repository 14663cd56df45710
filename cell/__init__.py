"""SoleCell: a robot-cell digital twin for robotic glue dispensing on shoe soles.

Units are millimetres and seconds throughout; metres exist only in the PyBullet layer
(:mod:`cell.world` and the IK solver inside :mod:`cell.ik`). Quaternions are (x, y, z, w).

The names below are the few a user needs; each is imported from its module on first use
(PEP 562), so ``import cell`` loads no pybullet, open3d, scipy or matplotlib. Everything else
lives in its stage's module (``cell.arm``, ``cell.quality``, ...), imported as usual.
"""

import importlib
import importlib.util
import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

# public name -> the module of this package that defines it
_LAZY = {
    **dict.fromkeys(["CellError", "InputError", "KnotError", "LimitError", "MeshError",
                     "OutputExistsError", "OutputError", "ReachError", "CollisionError",
                     "RimError", "RobotModelError", "ScanError", "SimulationError"], "errors"),
    "World": "world",
    **dict.fromkeys(["SoleSpec", "Sole", "make_sole", "load_sole"], "sole"),
    **dict.fromkeys(["ConveyorConfig", "SolePose"], "conveyor"),
    **dict.fromkeys(["ScannerConfig", "Scan", "scan"], "scanner"),
    **dict.fromkeys(["Rim", "RimSettings", "extract_rim", "inset_rim"], "rim"),
    **dict.fromkeys(["Knots", "resample_knots", "knots_from_cloud", "read_knots_csv"], "knots"),
    **dict.fromkeys(["plan", "Trajectory", "TIMING_LAWS"], "planner"),
    "GlueConfig": "dispenser",
    "BeadReport": "quality",
    **dict.fromkeys(["CellLayout", "load_station"], "station"),
    "RobotProfile": "profile",
    **dict.fromkeys(["RunSettings", "CellResult", "run_cell", "simulate", "write_run"], "cellrun"),
    **dict.fromkeys(["generate_dataset", "DatasetResult"], "dataset"),
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is not None:
        value = getattr(importlib.import_module(f".{module}", __name__), name)
        globals()[name] = value  # resolved once
        return value
    if not name.startswith("_") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f".{name}", __name__)  # a submodule: cell.cli, cell.arm
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
