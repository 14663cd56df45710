"""The SoleCell exception family.

Every error the library raises on purpose is a :class:`CellError`. Errors about what the
caller passed in are also :class:`ValueError` (so ``except ValueError`` keeps working), and
carry the offending item as attributes, so a caller can react without parsing the message.
Errors from pybullet, open3d or yourdfpy are wrapped in one of these before they leave the
library.
"""

from __future__ import annotations

__all__ = [
    "CellError",
    "InputError",
    "KnotError",
    "LimitError",
    "JointLimitError",
    "MeshError",
    "ScanError",
    "RimError",
    "ReachError",
    "CollisionError",
    "RobotModelError",
    "OutputExistsError",
    "OutputError",
    "SimulationError",
    "CellWarning",
]


class CellError(Exception):
    """Base class of every error SoleCell raises on purpose."""


class InputError(CellError, ValueError):
    """An argument, file or setting given by the caller is invalid."""


class KnotError(InputError):
    """A knot set is invalid; ``index`` is the offending knot (0-based) when there is one."""

    def __init__(self, message: str, index: int | None = None):
        super().__init__(message)
        self.index = index


class LimitError(InputError):
    """A limit or rate is invalid (zero, negative, not finite) or cannot be met.

    Attributes:
        name: which limit, e.g. ``"v_max"``.
        value: the value given.
    """

    def __init__(self, message: str, name: str | None = None, value: float | None = None):
        super().__init__(message)
        self.name = name
        self.value = value


class JointLimitError(LimitError):
    """A joint trajectory would break a joint limit (and re-timing was not asked for).

    Attributes:
        joint: the joint's URDF name (also ``name``).
        sample: the controller sample (0-based) at or just after which the peak is.
        kind: ``"velocity"`` or ``"acceleration"``.
        value: the peak |q'| [rad/s] or |q''| [rad/s^2]; limit: the joint's limit.
    """

    def __init__(self, message: str, joint: str, sample: int, kind: str, value: float,
                 limit: float):
        super().__init__(message, name=joint, value=value)
        self.joint, self.sample, self.kind, self.limit = joint, sample, kind, limit


class MeshError(InputError):
    """A mesh is unusable as a sole (empty, not watertight, wrong units, too large)."""

    def __init__(self, message: str, path: str | None = None):
        super().__init__(message)
        self.path = path


class ScanError(CellError):
    """A scan or a point cloud cannot give what was asked (empty, no sole, two soles...)."""


class RimError(CellError):
    """The rim cannot be extracted as one closed loop; ``gap_at`` locates the gap (mm) if known."""

    def __init__(self, message: str, gap_at=None):
        super().__init__(message)
        self.gap_at = gap_at


class ReachError(CellError):
    """The robot cannot reach a target; ``index`` names the knot or sample, ``reason`` why."""

    def __init__(self, message: str, index: int | None = None, reason: str | None = None):
        super().__init__(message)
        self.index = index
        self.reason = reason


class CollisionError(CellError):
    """The arm's path runs a link into something (checked before execution).

    Attributes:
        index: the sample of the joint path.
        link: the arm's link (``"a / b"`` for two links of the arm).
        body: what it runs into (``"stand"``, ``"belt"``, ``"sole"``, or ``"self"``).
        distance_mm: the signed distance, mm (negative: how deep).
    """

    def __init__(self, message: str, index: int | None = None, link: str | None = None,
                 body: str | None = None, distance_mm: float | None = None):
        super().__init__(message)
        self.index = index
        self.link = link
        self.body = body
        self.distance_mm = distance_mm


class RobotModelError(InputError):
    """A URDF cannot be used as the cell's arm (missing file, missing tool link, bad joints)."""


class OutputExistsError(CellError, FileExistsError):
    """An output file or folder exists already and overwriting was not asked for."""

    def __init__(self, path):
        super().__init__(f"{path} exists already; choose another path or pass --force")
        self.path = path


class OutputError(CellError, OSError):
    """An output cannot be written where it was asked for: not a regular file, a folder, a
    read-only folder, a full disk, a write that did not complete. ``path`` names it; nothing is
    left under that name."""

    def __init__(self, message: str, path=None):
        super().__init__(message)
        self.path = path


class SimulationError(CellError):
    """A simulation cannot run as set up (e.g. too many glue particles for the set maximum)."""


class CellWarning(UserWarning):
    """Something a user must know about a result that is still produced (a plan that takes
    absurdly long, a part that does not look like a sole). The CLI prints each as one line; a
    cell run lists them in ``CellResult.warnings`` and its report."""
