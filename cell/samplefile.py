"""One dataset sample on disk: a compressed ``.npz`` of named arrays with one JSON entry, or a
run folder whose ``sample.json`` lists every file's size and sha256.

**The compact sample** (format ``solecell-sample/1``, the file ``samples/NNNNNN.npz``) is what
:func:`numpy.savez_compressed` writes (at zlib level 1): a zip archive of ``.npy`` members, one
per array, plus the member ``__meta__``, a 0-d ``str`` array holding one JSON object::

    {"format": "solecell-sample/1", "index": 7, "seed": 1234..., "sample_fn": "pkg.module.fn",
     "params": {...}, "fields": {...}, "arrays": {"points_mm": {"dtype": "float32", "shape": [64, 3]}}}

``fields`` are the sample's own JSON values (its parameters, metrics, and the frame its arrays are
in); array names carry their unit (``points_mm``, ``t_s``). Arrays are numeric or bool, finite,
stored with the dtype the sample function gave them (float32 where precision allows: 0.06 um at
1 m, 1 us at 10 s); nothing is cast behind the caller's back. Members are written in name order and
zip entries carry no clock time, so equal content gives equal bytes on every machine. Plain numpy
reads it: ``np.load(path)["points_mm"]``, ``json.loads(str(np.load(path)["__meta__"]))``.

Why ``.npz`` and not Parquet/Arrow for a sample: a sample is a handful of arrays of unrelated
shapes ((N, 3) points, (M,) times, an image), which are ``.npy`` members one to one, read with
numpy alone; Arrow is a table of equal-length columns (n-d arrays become nested lists that lose
their shape). Parquet serves the dataset's *index*, one row per sample.

**The run folder** (``samples/NNNNNN/``, ``sample_format="run"``) holds the sample function's files
and ``sample.json``: ``{"index", "seed", "files": {relative path: {"size_bytes", "sha256"}},
"fields": {...}}``; arrays the function returned are stored beside them as ``arrays.npz`` in the
compact format.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError

__all__ = ["SAMPLE_FORMAT", "META", "RUN_RECORD", "ARRAYS_FILE", "SampleFileError", "check_arrays",
           "encode_sample", "decode_sample", "digest", "run_record", "check_run_folder"]

SAMPLE_FORMAT = "solecell-sample/1"
META = "__meta__"
RUN_RECORD = "sample.json"
ARRAYS_FILE = "arrays.npz"
_KINDS = "biuf"  # bool, signed, unsigned, float: what a learning pipeline can take as is


class SampleFileError(InputError):
    """A sample's file is unreadable, truncated, corrupt or not what its record says.

    Attributes:
        path: the file or folder (None for bytes not yet written).
        reason: what is wrong, without the path.
    """

    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}" if path is not None else reason)
        self.path = path
        self.reason = reason


def digest(data: bytes) -> str:
    """The sha256 of ``data``, as 64 hex digits."""
    return hashlib.sha256(data).hexdigest()


def check_arrays(arrays) -> dict[str, np.ndarray]:
    """The sample function's arrays, checked: ``{name: array}``, names Python identifiers not
    starting with ``__``, numeric or bool dtypes, finite values.

    Raises:
        InputError: naming the offending array.
    """
    if not isinstance(arrays, Mapping) or not arrays:
        raise InputError(f"a sample's arrays must be a non-empty dict {{name: array}}, got {arrays!r:.80}")
    out = {}
    for name in sorted(arrays):
        if not isinstance(name, str) or not name.isidentifier() or name.startswith("__"):
            raise InputError(f"array name {name!r} must be a Python identifier not starting with '__'")
        a = np.asarray(arrays[name])
        if a.dtype.kind not in _KINDS:
            raise InputError(f"array {name} has dtype {a.dtype}; a sample stores numbers or bools only")
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise InputError(f"array {name} has {int(a.size - np.isfinite(a).sum())} non-finite value(s)")
        out[name] = np.asarray(a, order="C")  # one byte layout per content (ascontiguousarray makes 0-d 1-d)
    return out


def encode_sample(arrays: Mapping[str, np.ndarray], meta: Mapping) -> bytes:
    """The compact sample's bytes: ``arrays`` (checked) and ``meta`` as the JSON entry.

    Args:
        arrays: ``{name: array}``; see :func:`check_arrays`.
        meta: JSON-serialisable ``{"index", "seed", "sample_fn", "params", "fields"}``; the
            format and the arrays' dtypes and shapes are added.

    Raises:
        InputError: bad arrays, or a field named like an array (a loaded sample is one dict).
    """
    arrays = check_arrays(arrays)
    clash = sorted(set(arrays) & set(meta.get("fields", {})))
    if clash:
        raise InputError(f"name(s) {', '.join(clash)} used by both an array and a field")
    record = {"format": SAMPLE_FORMAT, **meta,
              "arrays": {k: {"dtype": a.dtype.str, "shape": list(a.shape)} for k, a in arrays.items()}}
    members: dict[str, Any] = {META: np.array(json.dumps(record, allow_nan=False)), **arrays}
    buf = io.BytesIO()
    # What numpy.savez_compressed writes, at zlib level 1 instead of its 6: on a cell sample
    # 3 % larger and 3x faster (0.07 against 0.19 s of a 2 s sample; zlib's higher levels search
    # harder for repeats that noisy numbers do not have).
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        for name, a in members.items():
            with zf.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, a, allow_pickle=False)
    return buf.getvalue()


def decode_sample(data: bytes | os.PathLike | str, path=None) -> tuple[dict[str, np.ndarray], dict]:
    """Read a compact sample: ``(arrays, meta)``, every member read in full (so its CRC checked).

    Args:
        data: the file's bytes, or its path.
        path: the name to put in errors (default: ``data`` when it is a path).

    Raises:
        SampleFileError: not a zip / truncated, a bad CRC, no or bad ``__meta__``, another format,
            or arrays that differ from the dtypes and shapes ``__meta__`` lists.
    """
    if not isinstance(data, bytes):
        path = data if path is None else path
        try:
            data = Path(data).read_bytes()
        except OSError as exc:
            raise SampleFileError(path, f"cannot be read ({exc.strerror})") from None
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            members = {name: npz[name] for name in npz.files}
    except Exception as exc:  # corrupt bytes fail anywhere: zipfile, zlib, numpy's header parser...
        raise SampleFileError(path, f"not a readable .npz sample ({type(exc).__name__}: {exc})") from None
    try:
        meta = json.loads(str(members.pop(META)[()]))
        if meta.get("format") != SAMPLE_FORMAT:
            raise ValueError(f"format {meta.get('format')!r}, expected {SAMPLE_FORMAT!r}")
        listed = meta["arrays"]
    except (KeyError, ValueError, TypeError, AttributeError) as exc:
        raise SampleFileError(path, f"no valid {META} entry ({exc})") from None
    if sorted(listed) != sorted(members):
        raise SampleFileError(path, f"holds arrays {sorted(members)}, its {META} lists {sorted(listed)}")
    for name, a in members.items():
        said = [listed[name].get("dtype"), listed[name].get("shape")]
        if not isinstance(a, np.ndarray):  # a member that is no .npy
            raise SampleFileError(path, f"member {name} is not an array")
        if [a.dtype.str, list(a.shape)] != said:
            raise SampleFileError(path, f"array {name} is {a.dtype.str} {list(a.shape)}, its {META} "
                                        f"says {said[0]} {said[1]}")
    return members, meta


def run_record(index: int, seed: int, files: Mapping[str, bytes], fields: Mapping) -> bytes:
    """The ``sample.json`` of a run folder holding ``files`` ({relative path: bytes})."""
    listed = {rel: {"size_bytes": len(b), "sha256": digest(b)} for rel, b in sorted(files.items())}
    record = {"index": index, "seed": seed, "files": listed, "fields": dict(fields)}
    return (json.dumps(record, indent=2, allow_nan=False) + "\n").encode()


def check_run_folder(folder: Path) -> dict:
    """A run folder's ``sample.json``, after checking every file it lists has that size and sha256
    and that the folder holds nothing else (``arrays.npz``, if listed, is decoded too).

    Raises:
        SampleFileError: naming the first problem.
    """
    try:
        record = json.loads((folder / RUN_RECORD).read_text())
        files, fields = record["files"], record["fields"]
        if not isinstance(files, dict) or not isinstance(fields, dict):
            raise TypeError("files and fields must be objects")
        wanted = {rel: (int(v["size_bytes"]), str(v["sha256"])) for rel, v in files.items()}
        int(record["index"]), int(record["seed"])
    except FileNotFoundError:
        raise SampleFileError(folder, f"no {RUN_RECORD}") from None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise SampleFileError(folder, f"unreadable {RUN_RECORD} ({type(exc).__name__}: {exc})") from None
    present = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if not p.is_dir()}
    extra = sorted(present - set(wanted) - {RUN_RECORD})
    if extra:
        raise SampleFileError(folder, f"file(s) not listed in {RUN_RECORD}: {', '.join(extra[:5])}")
    for rel, (size, sha) in sorted(wanted.items()):
        path = folder / rel
        if rel not in present or path.is_symlink():
            raise SampleFileError(folder, f"{rel} is missing")
        data = path.read_bytes()
        if len(data) != size:
            raise SampleFileError(folder, f"{rel} has {len(data)} bytes, {RUN_RECORD} says {size}")
        if digest(data) != sha:
            raise SampleFileError(folder, f"{rel} has another sha256 than {RUN_RECORD} lists")
        if rel == ARRAYS_FILE:
            decode_sample(data, folder / rel)
    return record
