"""Files in and out: unit-carrying CSV tables, point clouds, safe (atomic, no-clobber) writes.

Every CSV column carries its unit in its name (``x_mm``, ``v_mm_s``, ``t_s``). Writers never
overwrite an existing file unless ``force=True``, and write through a temporary file in the same
folder followed by a rename, so a reader never sees a half-written file.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import tempfile
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from .errors import InputError, OutputError, OutputExistsError

__all__ = [
    "XYZ_COLUMNS",
    "atomic_path",
    "check_readable",
    "check_writable",
    "os_error",
    "read_csv",
    "read_points_csv",
    "write_csv",
    "write_points_csv",
    "write_json",
    "json_default",
    "read_point_cloud",
    "write_point_cloud",
]

logger = logging.getLogger(__name__)

XYZ_COLUMNS = ("x_mm", "y_mm", "z_mm")


def check_writable(path: str | os.PathLike, force: bool = False) -> Path:
    """Return ``path`` as a Path after checking a file may be written there.

    Only regular files are ever replaced (with ``force``): a folder, a symlink, a FIFO or a device
    is refused, as is an empty path, a path ending in a separator (a folder), a parent that is a
    file, and a folder this process cannot write in.

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
        OutputError: any of the cases above.
    """
    text = os.fspath(path)
    if not text.strip():
        raise OutputError("the output path is empty; give a file name", text)
    path = Path(text)
    if text.endswith(os.sep) or path.is_dir():
        raise OutputError(f"{path} is a folder; give a file name", path)
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise OutputError(f"{path} exists and is not a regular file; refusing to replace it", path)
    if path.exists() and not force:
        raise OutputExistsError(path)
    parent = _existing_parent(path)
    if not parent.is_dir():
        raise OutputError(f"cannot write {path}: {parent} is not a folder", path)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write {path}: folder {parent} is not writable", path)
    return path


def check_readable(path: str | os.PathLike, what: str = "file") -> Path:
    """Return ``path`` as a Path after checking it is a regular file this process can read.

    Args:
        path: the file.
        what: what it is, for the message (``"mesh file"``, ``"settings file"``).

    Raises:
        InputError: empty path, no such file, a folder, a special file (FIFO, device), or no
            permission to read it; the message says which.
    """
    text = os.fspath(path)
    if not text.strip():
        raise InputError(f"the {what} path is empty")
    path = Path(text)
    if path.is_dir():
        raise InputError(f"{path} is a folder, not a {what}")
    if not path.exists():
        raise InputError(f"{path}: no such {what}" if not path.is_symlink()
                         else f"{path}: a broken symbolic link, no such {what}")
    if not path.is_file():
        raise InputError(f"{path} is not a regular file (a FIFO or device?); give a {what}")
    if not os.access(path, os.R_OK):
        raise InputError(f"{path}: permission denied; cannot read this {what}")
    return path


def _existing_parent(path: Path) -> Path:
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    return parent


def os_error(exc: OSError, path) -> OutputError:
    """One line for an OS error while writing ``path`` (disk full, permissions, ...)."""
    why = exc.strerror or str(exc)
    return OutputError(f"cannot write {path}: {why}", path)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, force: bool = False,
                verify=None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    The parent folder is created. On an exception the temporary file is removed and ``path``
    is untouched. The suffix is kept so writers that look at it (open3d) pick the right format.
    Before the rename the written file must exist and be non-empty and pass ``verify(tmp)``
    (which raises :class:`OutputError` for a bad file): some writers report success after a
    failed write (open3d's PLY writer on a full disk). OS errors become :class:`OutputError`.
    """
    path = check_writable(path, force)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise os_error(exc, path) from None
    tmp = Path(name)
    try:
        try:
            yield tmp
        except OSError as exc:
            if isinstance(exc, (OutputError, OutputExistsError)):
                raise
            raise os_error(exc, path) from None
        try:
            if tmp.stat().st_size == 0:
                raise OutputError(f"cannot write {path}: nothing was written", path)
            if verify is not None:
                try:
                    verify(tmp)
                except OutputError as exc:
                    raise OutputError(f"cannot write {path}: {exc}", path) from None
            if not force and path.exists():  # someone else wrote it meanwhile
                raise OutputExistsError(path)
            check_writable(path, True)  # still not a folder or special file
            umask = os.umask(0)  # mkstemp makes 0600 files: give the usual mode instead
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
            os.replace(tmp, path)
        except (OutputError, OutputExistsError):
            raise
        except OSError as exc:
            raise os_error(exc, path) from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def write_csv(
    path: str | os.PathLike,
    columns: Sequence[str],
    data: np.ndarray,
    *,
    force: bool = False,
    fmt: str = "%.9g",
) -> Path:
    """Write a (rows, len(columns)) float array as CSV with a header line.

    Args:
        path: output file.
        columns: column names, each carrying its unit (``x_mm``).
        data: array of shape (rows, len(columns)).
        force: overwrite an existing file.
        fmt: number format.
    """
    data = np.asarray(data, dtype=float)
    if data.ndim != 2 or data.shape[1] != len(columns):
        raise InputError(f"Expected data of shape (rows, {len(columns)}), got {data.shape}")
    with atomic_path(path, force) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=",".join(columns), comments="", fmt=fmt)
    logger.debug("wrote %s (%d rows)", path, len(data))
    return Path(path)


def read_csv(path: str | os.PathLike, required: Sequence[str] = ()) -> dict[str, np.ndarray]:
    """Read a CSV with a header line into ``{column: (rows,) float array}``.

    A UTF-8 byte-order mark before the header (Excel's "CSV UTF-8") is accepted.

    Raises:
        InputError: the file is missing, a folder, empty, not numeric, or lacks a required
            column.
    """
    path = check_readable(path)
    try:
        with path.open(encoding="utf-8-sig") as f:
            header = f.readline().strip()
        names = [c.strip() for c in header.split(",")]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data": ours below
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:  # UnicodeDecodeError too: a binary file
        raise InputError(f"{path}: not a numeric CSV with a header line "
                         f"({' '.join(str(exc).split())})") from None
    missing = [c for c in required if c not in names]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}; header is '{header}'")
    if data.size == 0:
        raise InputError(f"{path}: no data rows")
    if data.shape[1] != len(names):
        raise InputError(f"{path}: {data.shape[1]} values per row but {len(names)} in the header")
    return {name: data[:, i] for i, name in enumerate(names)}


def read_points_csv(path: str | os.PathLike) -> np.ndarray:
    """Read the ``x_mm,y_mm,z_mm`` columns of a CSV as an (N, 3) array in mm."""
    cols = read_csv(path, XYZ_COLUMNS)
    return np.column_stack([cols[c] for c in XYZ_COLUMNS])


def write_points_csv(
    path: str | os.PathLike,
    points: np.ndarray,
    *,
    extra: dict[str, np.ndarray] | None = None,
    force: bool = False,
) -> Path:
    """Write (N, 3) points in mm as ``x_mm,y_mm,z_mm`` plus optional extra (N,) columns."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"Expected points of shape (N, 3), got {points.shape}")
    extra = extra or {}
    cols = list(XYZ_COLUMNS) + list(extra)
    data = np.column_stack([points] + [np.asarray(v, float).reshape(len(points), -1) for v in extra.values()])
    return write_csv(path, cols, data, force=force)


def json_default(o):
    """``json.dumps(default=...)``: numpy arrays and scalars, and paths, as plain JSON values."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json(path: str | os.PathLike, obj, *, force: bool = False) -> Path:
    """Write ``obj`` as indented JSON (numpy scalars and arrays converted), atomically."""
    with atomic_path(path, force) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, default=json_default, sort_keys=False) + "\n")
    return Path(path)


def read_point_cloud(path: str | os.PathLike) -> np.ndarray:
    """Read a point cloud file (PLY, PCD, XYZ; or a CSV with x_mm,y_mm,z_mm) as (N, 3) mm.

    Raises:
        InputError: missing file, a folder, an unknown format, or a file that is not what its
            suffix says or was cut short (a binary PLY is checked against its header: open3d
            fills a truncated one up with zeros and reports success).
    """
    path = check_readable(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return read_points_csv(path)
    known = {".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts"}
    if suffix not in known:
        raise InputError(f"{path}: unknown point cloud format '{path.suffix}' (use PLY, PCD, XYZ or CSV)")
    if suffix == ".ply":
        try:
            _check_ply(path)
        except OutputError as exc:
            raise InputError(f"{path}: {exc}") from None
    import open3d as o3d

    from .quiet import to_log

    with to_log(logger, logging.DEBUG):  # open3d and RPly print their own complaints
        pcd = o3d.io.read_point_cloud(path)
    pts = np.asarray(pcd.points, dtype=float)
    if pts.size == 0 and path.stat().st_size > 0 and suffix == ".ply":
        raise InputError(f"{path}: not a readable PLY point cloud")
    return pts.reshape(-1, 3)


def write_point_cloud(path: str | os.PathLike, points: np.ndarray, *, force: bool = False) -> Path:
    """Write (N, 3) points in mm as a binary PLY (or PCD/XYZ by suffix), atomically; a PLY is
    checked against the size its header promises before it is renamed into place."""
    import open3d as o3d

    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"Expected points of shape (N, 3), got {points.shape}")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    verify = ((lambda tmp: _check_ply(tmp, " (is the disk full?)"))
              if Path(path).suffix.lower() == ".ply" else None)
    from .quiet import to_log

    with atomic_path(path, force, verify=verify) as tmp, to_log(logger, logging.DEBUG):
        if not o3d.io.write_point_cloud(tmp, pcd, write_ascii=False):
            raise InputError(f"{path}: open3d could not write this format")
    return Path(path)


_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
              "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4,
              "float32": 4, "double": 8, "float64": 8}


def _check_ply(tmp: Path, hint: str = "") -> None:
    """A binary PLY of fixed-size vertex properties has exactly the size its header says.

    Raises:
        OutputError: no complete header, or not that size; ``hint`` ends the message.
    """
    with tmp.open("rb") as f:
        head = f.read(4096)
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply") or end < 0:
        raise OutputError(f"not a PLY file: no complete PLY header{hint}", tmp)
    lines = head[:end].decode("ascii", "replace").splitlines()
    if not any(line.startswith("format binary") for line in lines):
        return
    size, count, in_vertex = 0, 0, False
    for line in lines:
        words = line.split()
        if words[:1] == ["element"]:
            in_vertex = words[1] == "vertex"
            count = int(words[2]) if in_vertex else count
            if not in_vertex and int(words[2]) > 0:
                return  # other elements (faces: variable size): no exact size to check
        elif words[:1] == ["property"] and in_vertex:
            if words[1] == "list":
                return
            size += _PLY_SIZES.get(words[1], 0)
    want = end + len(b"end_header\n") + count * size
    have = tmp.stat().st_size
    if have != want:
        raise OutputError(f"the point cloud is truncated: {have} of the {want} bytes its header "
                          f"promises{hint}", tmp)
