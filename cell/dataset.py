"""Many cell cycles into one dataset folder you can trust and train from: deterministic,
resumable, verified, on local processes or a Ray cluster.

:func:`generate_dataset` calls a *sample function* once per sample index and stores what it
makes; :func:`open` reads the set back lazily as a sequence of samples (``dict`` of numpy arrays and
fields); :func:`verify` checks every sample against the index. The sample function is a
picklable top-level function, named in the settings by its dotted path (default
``cell.datasample.cell_sample``)::

    sample_fn(index: int, seed: int, work_dir: Path | None, **params) -> dict

It returns the sample's fields (JSON-serialisable, no NaN: its parameters, metrics, and the frame
its arrays are in) and may return ``"arrays": {name: numpy array}`` (names carry units,
``points_mm``) and ``"timings_s": {stage: seconds}`` (kept in the index only). It must draw only
from ``numpy.random.default_rng(seed)``: then the same dataset seed gives byte-identical sample
files whatever the backend, node or worker count. :func:`sample_function` declares which sample
formats a function makes and how its ``params`` are checked; an undeclared function makes run
folders (the contract before the compact format) and is checked by signature binding only.

Sample formats (``sample_format``; the default is the sample function's first):

- ``"npz"``: one compressed file per sample, ``samples/NNNNNN.npz`` (:mod:`cell.samplefile`):
  the returned arrays and one JSON entry (index, seed, sample function, params, fields).
  ``work_dir`` is ``None``: nothing but the arrays is kept.
- ``"run"``: the figure-rich run folder, ``samples/NNNNNN/``: the files the function wrote into
  ``work_dir`` (an empty private folder), any returned arrays as ``arrays.npz``, and
  ``sample.json`` listing each file's size and sha256.

Per-sample seed: ``sample_seed(seed, index)`` = the first 64-bit word of
``numpy.random.SeedSequence(seed, spawn_key=(index,))`` shifted right by one bit (a 63-bit
integer, exact in JSON and int64 columns), so a sample can be remade alone from its row.

Folder layout (``out_dir``)::

    dataset.json      settings: format, n, seed, sample_fn, sample_kwargs, sample_format (+ the
                      index schema); a re-run with other settings is refused
    samples/          one .npz or folder per complete sample
    index.parquet     one row per sample index (schema below), rewritten atomically at the end of
                      every run (interrupted ones too); rebuilt from samples/ and log.jsonl if missing
    log.jsonl         the write-ahead log: one line per attempt (append-only), with the file's
                      size and sha256, the node, times and the traceback of a failure
    samples/.tmp-*, .work/, .lock    in-progress data and the run lock (removed or ignored)

Safety: only the driver process writes into ``out_dir``; workers (:mod:`cell.backends`: a local
process pool or Ray) return the sample's bytes, so no filesystem needs to be shared with Ray
nodes. The driver writes ``samples/.tmp-NNNNNN*``, reads it back and compares sha256, then renames
it into place: a sample is complete or absent. A re-run of the same settings takes a lock,
deletes temp data, checks every sample found (``.npz``: every member's CRC and its JSON entry;
run folder: every file's size and sha256 against ``sample.json``; both: index, seed and the
sha256 the log recorded), remakes what fails, and makes the rest (failed samples are retried).
At most :data:`MAX_SAMPLES` samples per dataset.

Index columns (``index.parquet``, in this order, then one column per sample field, nested objects
flattened with dots, e.g. ``pose.x_mm``):
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .backends import (
    RUN_KEYS,
    import_ray,
    local_results,
    probe_ray,
    ray_results,
    ray_session,
    resolve_fn,
    utc_now,
)
from .checks import check_choice, check_int
from .errors import CellError, InputError, LimitError
from .io import atomic_path, json_default
from .samplefile import (
    ARRAYS_FILE,
    RUN_RECORD,
    SampleFileError,
    check_run_folder,
    decode_sample,
    digest,
    run_record,
)

__all__ = [
    "BACKENDS",
    "SAMPLE_FORMATS",
    "DEFAULT_SAMPLE_FN",
    "INDEX_SCHEMA",
    "MAX_SAMPLES",
    "Dataset",
    "DatasetResult",
    "VerifyReport",
    "generate_dataset",
    "open",
    "read_index",
    "rebuild_index",
    "sample_function",
    "sample_seed",
    "verify",
]

logger = logging.getLogger(__name__)

BACKENDS = ("local", "ray")
SAMPLE_FORMATS = ("npz", "run")
DEFAULT_SAMPLE_FN = "cell.datasample.cell_sample"
FORMAT = "solecell-dataset/2"
# Above this the driver's index (rows held, then written) outgrows a workstation: measured 4.4 kB
# of peak memory per sample of a cell-like row (`benchmarks/bench_dataset.py --index-rows 100000`),
# so ~4.4 GB at the limit; and samples/ would hold more files than one folder should.
MAX_SAMPLES = 1_000_000
_BYTES_PER_ROW = 4400

INDEX_SCHEMA = {
    "index": "int: sample index, 0 .. n-1",
    "seed": "int: the sample's seed, sample_seed(dataset seed, index); "
            "sample_fn(index, seed, ...) remakes the sample alone",
    "status": "str: 'done' (sample complete), 'failed' (sample_fn raised, its worker died, or its "
              "file is corrupt) or 'pending' (not made yet: the run was interrupted)",
    "error": "str | null: 'ExceptionType: message' of a failed sample",
    "file": "str | null: the sample relative to the dataset folder: samples/000007.npz or the "
            "run folder samples/000007",
    "size_bytes": "int | null: the .npz file's size, or a run folder's files' total [bytes]",
    "sha256": "str | null: of the .npz file, or of the run folder's sample.json (which lists "
              "each file's size and sha256)",
    "wall_s": "float | null: time the worker spent on the sample [s]",
    "cpu_s": "float | null: CPU time of the worker process during the sample, all its threads [s]",
    "host": "str | null: host name of the worker that made the sample",
    "pid": "int | null: process id of that worker",
    "node_id": "str | null: the Ray node that made the sample (hex id; null on the local backend)",
    "node_ip": "str | null: that Ray node's IP address",
    "finished_utc": "str | null: ISO 8601 UTC time the sample finished",
    "timings_s.STAGE": "float | null: per-stage times [s], as returned by sample_fn",
    "...": "the fields sample_fn returned (done samples only), nested objects flattened",
}
if __doc__:  # None under python -OO
    __doc__ += "".join(f"\n    {k:16s} {v}" for k, v in INDEX_SCHEMA.items()) + "\n"

_IDENTITY = ("format", "n", "seed", "sample_fn", "sample_kwargs", "sample_format")

# --- public results ------------------------------------------------------------------------------

@dataclass(frozen=True)
class DatasetResult:
    """What a :func:`generate_dataset` call did.

    Attributes:
        out_dir: the dataset folder.
        index: ``out_dir / "index.parquet"``.
        n: number of samples in the set.
        done: samples made by this call.
        skipped: samples found complete (and verified) from an earlier run.
        failed: samples that failed in this call (re-run to retry them).
        failures: ``(index, error)`` of each failed sample, sorted by index.
        remade: samples found corrupt or incomplete and made again by this call.
        wall_s: wall time of the call [s].
        backend: ``"local"`` or ``"ray"``.
        workers: number of worker processes (Ray: CPUs used).
        sample_format: ``"npz"`` or ``"run"``.
    """

    out_dir: Path
    index: Path
    n: int
    done: int
    skipped: int
    failed: int
    failures: tuple[tuple[int, str], ...]
    remade: int
    wall_s: float
    backend: str
    workers: int
    sample_format: str

    @property
    def complete(self) -> bool:
        """Every sample of the set is in place."""
        return self.done + self.skipped == self.n

    @property
    def samples_per_min(self) -> float:
        """Samples made (done or failed) per minute of this call's wall time."""
        return 60.0 * (self.done + self.failed) / self.wall_s if self.wall_s > 0 else 0.0


@dataclass(frozen=True)
class VerifyReport:
    """What :func:`verify` found.

    Attributes:
        out_dir: the dataset folder.
        n: samples the set should hold.
        checked: samples whose file matches the index (size, sha256, loadable).
        problems: one line per problem found, naming the sample or file.
        rebuilt: the index was missing and was rebuilt from the samples first.
    """

    out_dir: Path
    n: int
    checked: int
    problems: tuple[str, ...]
    rebuilt: bool

    @property
    def ok(self) -> bool:
        """Every sample is there and matches the index."""
        return not self.problems and self.checked == self.n


# --- sample functions ----------------------------------------------------------------------------

def sample_function(*formats: str, validate: Callable[..., None] | None = None,
                    load: Callable[[dict], dict] | None = None):
    """Declare a dataset sample function: the sample formats it makes, its parameters' check and
    what a reader does with a loaded sample.

    Usage::

        @sample_function("npz", validate=check_params)
        def my_sample(index, seed, work_dir, *, n_points=64): ...

    Args:
        formats: ``"npz"`` (the function returns ``"arrays"``; ``work_dir`` is ``None``) and/or
            ``"run"`` (it writes files into ``work_dir``); the first is its default.
        validate: ``validate(**params)`` raises (``InputError``, ``ValueError`` or ``TypeError``)
            for parameters the function cannot use; :func:`generate_dataset` calls it in the driver
            before anything is created.
        load: ``load(sample) -> sample``, applied by :func:`open` to every sample it reads
            (e.g. to decode a compactly stored array); must not modify its argument.

    Returns:
        A decorator that sets ``sample_formats``, ``validate_params`` and ``load_sample`` on the
        function.
    """
    if not formats:
        raise InputError("sample_function needs at least one format: 'npz' and/or 'run'")
    for f in formats:
        check_choice(f, "sample format", SAMPLE_FORMATS)
    for name, hook in (("validate", validate), ("load", load)):
        if hook is not None and not callable(hook):
            raise InputError(f"{name} must be callable, got {hook!r}")

    def mark(fn):
        fn.sample_formats = tuple(formats)
        fn.validate_params = validate
        fn.load_sample = load
        return fn

    return mark


def sample_seed(seed: int, index: int) -> int:
    """The seed of sample ``index`` of a dataset seeded ``seed``: a 63-bit integer.

    Derived with ``numpy.random.SeedSequence(seed, spawn_key=(index,))``, so it depends only on
    ``(seed, index)``: not on ``n``, the backend or the order samples are made.
    """
    state = np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(1, dtype=np.uint64)
    return int(state[0]) >> 1


# --- generation ----------------------------------------------------------------------------------

def generate_dataset(
    n: int,
    out_dir: str | os.PathLike,
    *,
    seed: int,
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    sample_fn: str | Callable | None = None,
    sample_kwargs: Mapping | None = None,
    sample_format: str | None = None,
    progress: bool = True,
) -> DatasetResult:
    """Make (or complete) a dataset of ``n`` samples in ``out_dir``.

    Everything is validated before ``out_dir`` is created: the numbers, the sample function (its
    signature must bind ``(index, seed, work_dir, **sample_kwargs)``, and its own ``validate``
    hook must accept the parameters), the format, Ray and its address.

    Args:
        n: number of samples (indices 0 .. n-1), at most :data:`MAX_SAMPLES`.
        out_dir: dataset folder: new, empty, or one made by an earlier call with the same
            ``n``, ``seed``, ``sample_fn``, ``sample_kwargs`` and format (then it is completed).
        seed: dataset seed, an integer >= 0.
        backend: ``"local"`` (worker processes on this machine, spawned) or ``"ray"``.
        workers: worker processes (default: the CPU count; Ray with ``ray_address``: the
            cluster's CPUs). ``local`` with 1 worker runs in this process.
        ray_address: a running Ray cluster (``backend="ray"`` only): ``HOST:PORT`` of its head
            (GCS port), ``ray://HOST:PORT`` (Ray Client) or ``"auto"``; without it a local Ray
            instance is started and shut down afterwards. An address where no Ray head answers
            is refused within seconds. The nodes need the sample function's module importable;
            ``out_dir`` need not be shared (sample bytes come back to this process).
        sample_fn: the sample function or its dotted path (default :data:`DEFAULT_SAMPLE_FN`);
            a top-level function of an importable module.
        sample_kwargs: keyword arguments for the sample function (JSON-serialisable); part of
            the dataset's settings.
        sample_format: ``"npz"`` or ``"run"`` (default: the sample function's first format).
        progress: show a tqdm progress bar (samples/s, ETA).

    Returns:
        The :class:`DatasetResult`; the index is written even if the call is interrupted.

    Raises:
        InputError: bad argument, unusable sample function or parameters, ``n`` above the limit
            (a :class:`~cell.errors.LimitError`), Ray missing, or ``out_dir`` made with other
            settings or not a dataset folder.
        CellError: another run holds ``out_dir``'s lock, no Ray cluster at ``ray_address``, Ray
            cannot start, or a written sample reads back different.
    """
    n = _check_n(n)
    seed = check_int(seed, "seed", low=0)
    backend = check_choice(backend, "backend", BACKENDS)
    if workers is not None:
        workers = check_int(workers, "workers", low=1)
    if ray_address is not None and backend != "ray":
        raise InputError(f"ray_address={ray_address!r} needs backend='ray', got backend={backend!r}")
    fn_path, fn = resolve_fn(sample_fn if sample_fn is not None else DEFAULT_SAMPLE_FN)
    kwargs = _check_kwargs(sample_kwargs)
    fmt = _sample_format(fn, fn_path, sample_format)
    _check_params(fn, fn_path, kwargs)
    if backend == "ray":
        import_ray()
        if ray_address is not None:
            probe_ray(ray_address)
    settings = {"format": FORMAT, "n": n, "seed": seed, "sample_fn": fn_path, "sample_kwargs": kwargs,
                "sample_format": fmt}

    start = time.perf_counter()
    out = Path(out_dir)
    with _locked(_prepare(out, settings)):
        (out / "samples").mkdir(exist_ok=True)
        _clean(out)
        last = _last_attempts(out)
        done_rows, bad = _found(out, settings, last, repair=True)
        last = {i: r for i, r in last.items() if i not in done_rows}  # the failures the index needs
        todo = [i for i in range(n) if i not in done_rows]
        logger.info("%s: %d of %d samples complete, %d to make (%d remade: corrupt or incomplete; "
                    "%s backend)", out, len(done_rows), n, len(todo), len(bad), backend)
        work_root = out / ".work"
        specs = ((fn_path, kwargs, fmt, i, sample_seed(seed, i), str(work_root.resolve())) for i in todo)
        made, failures = 0, []
        if backend == "local":
            workers = workers or os.cpu_count() or 1
        try:
            with contextlib.ExitStack() as stack:
                if todo:
                    if fmt == "run":
                        work_root.mkdir(exist_ok=True)
                    if backend == "local":
                        results = local_results(specs, workers or 1)
                    else:
                        ray, workers = stack.enter_context(ray_session(workers, ray_address))
                        results = ray_results(ray, specs, workers)
                    stack.enter_context(contextlib.closing(results))
                    log = stack.enter_context(_appender(out / "log.jsonl"))
                    bar = stack.enter_context(_bar(progress, n, len(done_rows)))
                    for res in results:
                        i = res["index"]
                        if res["status"] == "done":
                            done_rows[i] = _store(out, settings, res)
                            made += 1
                        else:
                            failures.append((i, res["error"]))
                            logger.warning("sample %d failed: %s", i, res["error"])
                        entry = _log_entry(res, done_rows.get(i) if res["status"] == "done" else None,
                                           backend)
                        log(entry)
                        if res["status"] != "done":
                            last[i] = entry
                        bar.update(1)
                        bar.set_postfix(failed=len(failures), refresh=False)
        finally:
            shutil.rmtree(work_root, ignore_errors=True)
            index = _write_index(out, settings, done_rows, last)
    return DatasetResult(out, index, n, made, n - len(todo), len(failures), tuple(sorted(failures)),
                         len(bad), time.perf_counter() - start, backend, int(workers or 1), fmt)


def rebuild_index(out_dir: str | os.PathLike) -> Path:
    """Rewrite ``out_dir/index.parquet`` from the samples and ``log.jsonl``.

    Every sample found is checked (as a resume does); the log supplies run information (times,
    node) of the attempt that wrote it and, for a missing sample, a ``failed`` status. A corrupt
    sample is listed ``failed`` with what is wrong; nothing in ``samples/`` is changed.

    Returns:
        The index path.

    Raises:
        InputError: ``out_dir`` has no readable ``dataset.json``.
    """
    out = Path(out_dir)
    settings = _read_settings(out)
    last = _last_attempts(out)
    done_rows, bad = _found(out, settings, last, repair=False)
    for i, reason in bad.items():
        last[i] = {"index": i, "seed": sample_seed(settings["seed"], i), "status": "failed",
                   "error": f"SampleFileError: {reason}"}
    return _write_index(out, settings, done_rows, last)


def read_index(out_dir: str | os.PathLike) -> list[dict]:
    """The rows of a dataset's ``index.parquet`` (rebuilt first if missing), in index order."""
    out = Path(out_dir)
    path = out / "index.parquet"
    if not path.is_file():
        _read_settings(out)
        logger.info("%s has no index.parquet: rebuilding it from the samples", out)
        rebuild_index(out)
    import pyarrow.parquet as pq

    try:
        return pq.read_table(path).to_pylist()
    except Exception as exc:  # pyarrow's errors: ArrowInvalid, OSError...
        raise InputError(f"{path}: not a readable index ({type(exc).__name__}: {exc}); delete it to "
                         "have it rebuilt from the samples") from None


# Before the index, the set had a JSON-lines manifest; these names stay until cell/__init__ moves.
read_manifest = read_index
rebuild_manifest = rebuild_index


# --- reading -------------------------------------------------------------------------------------

@dataclass(frozen=True, repr=False)
class Dataset(Sequence):
    """The complete samples of a dataset folder, a sequence read lazily: ``ds[i]`` loads one file.

    A sample is a ``dict``: ``index``, ``seed``, the sample's fields and its arrays by name (run
    folders add ``dir``, the folder's path). Use :func:`open` to make one.

    Attributes:
        path: the dataset folder.
        settings: its ``dataset.json``.
        rows: the index rows of the samples in this sequence, in order.
    """

    path: Path
    settings: dict
    rows: tuple[dict, ...] = field(default=())

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, key):
        if isinstance(key, slice):
            return Dataset(self.path, self.settings, self.rows[key])
        sample = _load(self.path, self.rows[key])
        hook = _load_hook(self.settings["sample_fn"])
        return hook(sample) if hook is not None else sample

    def __repr__(self) -> str:
        return f"Dataset({str(self.path)!r}, {len(self)} of {self.settings['n']} samples)"

    def filter(self, predicate: Callable[[dict], bool] | None = None, /, **equal) -> Dataset:
        """The samples whose index row passes ``predicate(row)`` and has ``column == value`` for
        each keyword, e.g. ``ds.filter(lambda r: r["coverage"] > 0.95, side="left")``.

        Raises:
            InputError: a keyword names no index column.
        """
        columns = set().union(*(r.keys() for r in self.rows)) if self.rows else set()
        unknown = sorted(set(equal) - columns)
        if unknown and self.rows:
            raise InputError(f"no index column(s) {', '.join(unknown)}; "
                             f"columns: {', '.join(sorted(columns))}")
        keep = tuple(r for r in self.rows if all(r.get(k) == v for k, v in equal.items())
                     and (predicate is None or predicate(r)))
        return Dataset(self.path, self.settings, keep)

    def column(self, name: str) -> np.ndarray:
        """One index column over these samples, as an array (e.g. ``ds.column("coverage")``).

        Raises:
            InputError: no such column.
        """
        if self.rows and not any(name in r for r in self.rows):
            raise InputError(f"no index column {name!r}")
        return np.asarray([r.get(name) for r in self.rows])


def open(path: str | os.PathLike) -> Dataset:
    """Open a dataset folder for reading: its complete samples as a lazy :class:`Dataset`.

    The index is read once (and rebuilt from the samples if missing); a sample's file is read when
    it is indexed; filter on index columns first, then read only what you use::

        ds = cell.dataset.open("data/sets/demo").filter(lambda r: r["radius_mm"] > 50, side="left")
        for sample in ds:          # one file read per step
            x, y = sample["points_mm"], sample["radius_mm"]

    README.md ("Reading a dataset") feeds it to a learning pipeline with a plain generator.

    Raises:
        InputError: not a dataset folder, or an unreadable index.
    """
    out = Path(path)
    settings = _read_settings(out)
    rows = tuple(r for r in read_index(out) if r["status"] == "done")
    return Dataset(out, settings, rows)


@functools.cache
def _load_hook(fn_path: str) -> Callable[[dict], dict] | None:
    """The sample function's ``load`` hook (None without one, or if it cannot be imported here:
    its samples are then read as stored)."""
    try:
        fn = resolve_fn(fn_path)[1]
    except InputError as exc:
        logger.warning("samples are read as stored: %s", exc)
        return None
    return getattr(fn, "load_sample", None)


def _load(out: Path, row: dict) -> dict:
    """One sample as a dict: index, seed, fields, arrays (run folders: and ``dir``)."""
    path = out / row["file"]
    if path.suffix == ".npz":
        arrays, meta = decode_sample(path)
        return {"index": meta["index"], "seed": meta["seed"], **meta["fields"], **arrays}
    try:
        record = json.loads((path / RUN_RECORD).read_text())
    except (OSError, ValueError) as exc:
        raise SampleFileError(path, f"unreadable {RUN_RECORD} ({exc})") from None
    arrays = decode_sample(path / ARRAYS_FILE)[0] if ARRAYS_FILE in record["files"] else {}
    return {"index": record["index"], "seed": record["seed"], **record["fields"], "dir": path, **arrays}


# --- verification --------------------------------------------------------------------------------

def verify(out_dir: str | os.PathLike) -> VerifyReport:
    """Check every sample of a dataset against its index: each row's file is there with the
    size and sha256 the index lists, loads (every array readable, CRC checked), and is the
    sample the row says (index, seed); no sample is missing, failed or pending, and ``samples/``
    holds nothing else. Changes nothing, except writing a missing index (rebuilt from the samples).

    Raises:
        InputError: not a dataset folder, or an unreadable index.
    """
    out = Path(out_dir)
    settings = _read_settings(out)
    n = settings["n"]
    rebuilt = not (out / "index.parquet").is_file()
    rows = read_index(out)
    problems, checked, expected = [], 0, set()
    if [r["index"] for r in rows] != list(range(n)):
        problems.append(f"index.parquet lists samples {_ranges([r['index'] for r in rows])}, "
                        f"expected 0..{n - 1}")
    for row in rows:
        i = row["index"]
        rel = _sample_rel(i, settings)
        expected.add(rel)
        if row["status"] != "done":
            why = f": {row['error']}" if row.get("error") else " (not made yet)"
            problems.append(f"sample {i}: {row['status']}{why}")
            continue
        if row["file"] != rel:
            problems.append(f"sample {i}: the index names {row['file']}, expected {rel}")
            continue
        try:
            size, sha, _ = _check_sample(out, settings, i)
        except SampleFileError as exc:
            problems.append(f"sample {i}: {exc}")
            continue
        if (size, sha) != (row["size_bytes"], row["sha256"]):
            what = "size" if size != row["size_bytes"] else "sha256"
            problems.append(f"sample {i}: {rel} has {size} bytes, sha256 {sha[:12]}..., the index says "
                            f"{row['size_bytes']} bytes, {str(row['sha256'])[:12]}... ({what} differs)")
            continue
        checked += 1
    for entry in sorted((out / "samples").iterdir()) if (out / "samples").is_dir() else []:
        rel = f"samples/{entry.name}"
        if rel not in expected:
            problems.append(f"{rel}: not a sample of the index"
                            + (" (left by an interrupted run)" if entry.name.startswith(".tmp-") else ""))
    return VerifyReport(out, n, checked, tuple(problems), rebuilt)


def _ranges(values: list[int]) -> str:
    return f"{min(values)}..{max(values)} ({len(values)} rows)" if values else "none"


# --- validation and settings ---------------------------------------------------------------------

def _check_n(n) -> int:
    n = check_int(n, "n", low=1)
    if n > MAX_SAMPLES:
        raise LimitError(f"n={n} is above the limit of {MAX_SAMPLES} samples per dataset (MAX_SAMPLES): "
                         f"the driver's index alone would need about {n * _BYTES_PER_ROW / 1e9:.0f} GB of "
                         f"memory and samples/ would hold {n} files; make several datasets of at most "
                         f"{MAX_SAMPLES} samples (another seed each) with a smaller n", "n", n)
    return n


def _sample_format(fn: Callable, fn_path: str, requested: str | None) -> str:
    formats = getattr(fn, "sample_formats", ("run",))
    if requested is None:
        return formats[0]
    check_choice(requested, "sample_format", SAMPLE_FORMATS)
    if requested not in formats:
        raise InputError(f"sample function {fn_path} makes {' and '.join(map(repr, formats))} samples, "
                         f"not {requested!r}")
    return requested


def _check_params(fn: Callable, fn_path: str, kwargs: dict) -> None:
    """Refuse parameters the sample function cannot take, before anything is made."""
    try:
        signature = inspect.signature(fn)
    except (TypeError, ValueError):
        raise InputError(f"{fn_path} is not a sample function: its signature cannot be read") from None
    try:
        signature.bind(0, 0, None, **kwargs)
    except TypeError as exc:
        raise InputError(f"{fn_path} cannot be called as fn(index, seed, work_dir"
                         f"{''.join(f', {k}=...' for k in kwargs)}): {exc}") from None
    hook = getattr(fn, "validate_params", None)
    if hook is None:
        return
    try:
        hook(**kwargs)
    except InputError as exc:
        exc.add_note(f"(parameters of the sample function {fn_path})")
        raise
    except (ValueError, TypeError) as exc:
        raise InputError(f"sample function {fn_path} rejects its parameters: {exc}") from exc


def _check_kwargs(kwargs) -> dict:
    if kwargs is None:
        return {}
    if not isinstance(kwargs, Mapping) or not all(isinstance(k, str) for k in kwargs):
        raise InputError(f"sample_kwargs must be a mapping with str keys, got {kwargs!r}")
    try:  # the JSON round trip is what is stored and compared on resume
        return json.loads(json.dumps(dict(kwargs), allow_nan=False, default=json_default))
    except (TypeError, ValueError) as exc:
        raise InputError(f"sample_kwargs must be JSON-serialisable without NaN: {exc}") from None


def _width(n: int) -> int:
    return max(6, len(str(n - 1)))


def _sample_rel(i: int, settings: dict) -> str:
    """A sample's path relative to the dataset folder."""
    name = f"{i:0{_width(settings['n'])}d}"
    return f"samples/{name}.npz" if settings["sample_format"] == "npz" else f"samples/{name}"


def _read_settings(out: Path) -> dict:
    path = out / "dataset.json"
    try:
        settings = json.loads(path.read_text())
        if settings.get("format") != FORMAT:
            raise ValueError(f"format {settings.get('format')!r}, expected {FORMAT!r}")
        return settings
    except FileNotFoundError:
        raise InputError(f"{out} is not a dataset folder: no dataset.json") from None
    except (OSError, ValueError, AttributeError) as exc:
        raise InputError(f"{path}: not a SoleCell dataset settings file ({exc})") from None


def _prepare(out: Path, settings: dict) -> Path:
    """Create ``out`` with its dataset.json, or check an existing one has the same settings."""
    from . import __version__

    if out.exists() and not out.is_dir():
        raise InputError(f"{out} exists and is not a folder; choose another output folder")
    if (out / "dataset.json").exists():
        old = _read_settings(out)
        diff = [k for k in _IDENTITY if old.get(k) != settings[k]]
        if diff:
            said = ", ".join(f"{k}={old.get(k)!r} (now {settings[k]!r})" for k in diff)
            raise InputError(f"{out} holds a dataset made with other settings: {said}; re-run with "
                             "the same settings to complete it, or choose another output folder")
        if old.get("solecell_version") != __version__:
            logger.warning("%s was started with solecell %s, this is %s", out,
                           old.get("solecell_version"), __version__)
        return out
    if out.is_dir() and any(out.iterdir()):
        raise InputError(f"{out} is not empty and has no dataset.json: not a dataset folder, left "
                         "untouched; choose a new or empty output folder")
    out.mkdir(parents=True, exist_ok=True)
    meta = {**settings, "solecell_version": __version__,
            "created_utc": utc_now(), "index_schema": INDEX_SCHEMA}
    with atomic_path(out / "dataset.json") as tmp:
        tmp.write_text(json.dumps(meta, indent=2) + "\n")
    return out


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out/.lock`` (released by the OS even if the process dies)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with (out / ".lock").open("a+") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise CellError(f"another run is generating into {out} (its .lock is held)") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _clean(out: Path) -> None:
    """Delete what a killed run left half-written: samples/.tmp-* and .work/."""
    stale = sorted((out / "samples").glob(".tmp-*"))
    if (out / ".work").exists():
        stale.append(out / ".work")
    for path in stale:
        _remove(path)
    if stale:
        logger.info("removed %d half-written item(s) of an interrupted run in %s", len(stale), out)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


# --- samples on disk -----------------------------------------------------------------------------

def _found(out: Path, settings: dict, last: dict[int, dict], *, repair: bool
           ) -> tuple[dict[int, dict], dict[int, str]]:
    """Index rows of the samples in ``samples/`` that pass their checks, and ``{index: reason}``
    of those that do not. ``repair``: remove those (they are remade) and refuse foreign entries;
    else leave everything as it is and skip foreign entries."""
    n, width, npz = settings["n"], _width(settings["n"]), settings["sample_format"] == "npz"
    done, bad = {}, {}
    for entry in sorted((out / "samples").iterdir()):
        if entry.name.startswith("."):
            continue
        stem = entry.name.removesuffix(".npz") if npz else entry.name
        kind = entry.is_file() and stem != entry.name if npz else entry.is_dir()
        if not (kind and stem.isdigit() and int(stem) < n and stem == f"{int(stem):0{width}d}"):
            shape = "NNNNNN.npz files" if npz else "NNNNNN folders"
            if repair:
                raise InputError(f"{entry}: not a sample of this dataset (expected {shape} with "
                                 f"NNNNNN < {n}); move it away")
            logger.warning("%s: not a sample of this dataset, skipped", entry)
            continue
        i = int(stem)
        logged = last.get(i, {})
        try:
            size, sha, fields = _check_sample(out, settings, i)
            if logged.get("status") == "done" and logged.get("sha256") not in (None, sha):
                raise SampleFileError(out / _sample_rel(i, settings),
                                      "differs from what the run that made it wrote (sha256 in log.jsonl)")
        except SampleFileError as exc:
            bad[i] = exc.reason
            if repair:
                logger.warning("%s; remaking it", exc)
                _remove(entry)
            continue
        run = logged if logged.get("status") == "done" else {}
        done[i] = _row(i, sample_seed(settings["seed"], i), "done", file=_sample_rel(i, settings),
                       size=size, sha=sha, run=run, fields=fields)
    return done, bad


def _check_sample(out: Path, settings: dict, i: int) -> tuple[int, str, dict]:
    """``(size_bytes, sha256, fields)`` of sample ``i`` after checking it is whole and is sample
    ``i`` of this dataset.

    Raises:
        SampleFileError: what is wrong.
    """
    path = out / _sample_rel(i, settings)
    seed = sample_seed(settings["seed"], i)
    if settings["sample_format"] == "npz":
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise SampleFileError(path, f"cannot be read ({exc.strerror})") from None
        meta = decode_sample(data, path)[1]
        size, sha = len(data), digest(data)
        maker = (meta.get("sample_fn"), meta.get("params"))
        if maker != (settings["sample_fn"], settings["sample_kwargs"]):
            raise SampleFileError(path, f"was made by {maker[0]} with {maker[1]}, not by this dataset's "
                                        f"{settings['sample_fn']} with {settings['sample_kwargs']}")
    else:
        meta = check_run_folder(path)
        record = (path / RUN_RECORD).read_bytes()
        size = len(record) + sum(int(v["size_bytes"]) for v in meta["files"].values())
        sha = digest(record)
    if (meta.get("index"), meta.get("seed")) != (i, seed):
        raise SampleFileError(path, f"is sample {meta.get('index')} (seed {meta.get('seed')}), expected "
                                    f"sample {i} (seed {seed})")
    return size, sha, meta["fields"]


def _store(out: Path, settings: dict, res: dict) -> dict:
    """Write a made sample beside its place, read it back, then rename it into place (the driver
    only); return its index row."""
    i = res["index"]
    rel = _sample_rel(i, settings)
    final = out / rel
    tmp = final.with_name(f".tmp-{final.name}")  # under the run lock: no one else writes here
    try:
        if settings["sample_format"] == "npz":
            data = res["data"]
            tmp.write_bytes(data)
            size, sha = len(data), digest(data)
            if digest(tmp.read_bytes()) != sha:
                raise CellError(f"{tmp}: the file reads back different from what was written "
                                "(disk full or failing?)")
        else:
            tmp.mkdir()
            for name, data in res["files"].items():
                (tmp / name).parent.mkdir(parents=True, exist_ok=True)
                (tmp / name).write_bytes(data)
            record = run_record(i, res["seed"], res["files"], res["fields"])
            (tmp / RUN_RECORD).write_bytes(record)
            try:
                check_run_folder(tmp)
            except SampleFileError as exc:
                raise CellError(f"{tmp}: the folder reads back different from what was written "
                                f"({exc.reason}; disk full or failing?)") from None
            size, sha = len(record) + sum(map(len, res["files"].values())), digest(record)
        os.rename(tmp, final)
    except BaseException:
        if tmp.exists():
            _remove(tmp)
        raise
    return _row(i, res["seed"], "done", file=rel, size=size, sha=sha, run=res, fields=res["fields"])


# --- the index -----------------------------------------------------------------------------------

def _row(i: int, seed: int, status: str, *, error=None, file=None, size=None, sha=None,
         run: Mapping | None = None, fields: Mapping | None = None) -> dict:
    """One index row: base columns, run information, flattened timings and fields."""
    run = run or {}
    row = {"index": i, "seed": seed, "status": status, "error": error, "file": file,
           "size_bytes": size, "sha256": sha, **{k: run.get(k) for k in RUN_KEYS}}
    if run.get("timings_s"):
        row.update(_flat({"timings_s": run["timings_s"]}))
    row.update(_flat(fields or {}))
    return row


def _flat(d: Mapping, prefix: str = "") -> dict:
    """Nested objects as dotted keys (an empty one as null: Parquet has no empty struct)."""
    out: dict[str, object] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}.") if v else {f"{prefix}{k}": None})
        else:
            out[f"{prefix}{k}"] = v
    return out


def _write_index(out: Path, settings: dict, done: dict[int, dict], last: dict[int, dict]) -> Path:
    """Write ``index.parquet``: the done rows, else the last attempt's failure, else pending."""
    import pyarrow.parquet as pq

    rows = []
    for i in range(settings["n"]):
        attempt = last.get(i, {})
        if i in done:
            rows.append(done[i])
        elif attempt.get("status") == "failed":
            rows.append(_row(i, sample_seed(settings["seed"], i), "failed", error=attempt.get("error"),
                             run=attempt))
        else:
            rows.append(_row(i, sample_seed(settings["seed"], i), "pending"))
    table = _table(rows)
    path = out / "index.parquet"
    with atomic_path(path, force=True) as tmp:
        pq.write_table(table, tmp)
        if pq.read_metadata(tmp).num_rows != len(rows):  # a write is done when it is verified
            raise CellError(f"{path}: the index reads back with another row count")
    return path


def _table(rows: list[dict]):
    """A pyarrow table of the rows: fixed types for the engine's columns, inferred for the
    sample's fields (JSON text where rows disagree on a field's type)."""
    import pyarrow as pa

    fixed = {"index": pa.int64(), "seed": pa.int64(), "status": pa.string(), "error": pa.string(),
             "file": pa.string(), "size_bytes": pa.int64(), "sha256": pa.string(),
             "wall_s": pa.float64(), "cpu_s": pa.float64(), "host": pa.string(), "pid": pa.int64(),
             "node_id": pa.string(), "node_ip": pa.string(), "finished_utc": pa.string()}
    names = list(dict.fromkeys(k for r in rows for k in r if k not in fixed))
    timings = sorted(k for k in names if k.startswith("timings_s."))
    columns = {}
    for name in [*fixed, *timings, *(k for k in names if k not in timings)]:
        values = [r.get(name) for r in rows]
        try:
            columns[name] = pa.array(values, fixed.get(name))
        except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError):
            columns[name] = pa.array([None if v is None else json.dumps(v, default=json_default)
                                      for v in values], pa.string())
    return pa.table(columns)


# --- the write-ahead log -------------------------------------------------------------------------

def _log_entry(res: dict, row: dict | None, backend: str) -> dict:
    """The log line of an attempt: the row's file, size and sha256 (done), run information,
    the error and traceback (failed)."""
    entry = {"index": res["index"], "seed": res["seed"], "status": res["status"],
             "error": res.get("error"), "file": None, "size_bytes": None, "sha256": None}
    if row is not None:
        entry.update(file=row["file"], size_bytes=row["size_bytes"], sha256=row["sha256"])
    entry.update({k: res.get(k) for k in RUN_KEYS}, timings_s=res.get("timings_s"),
                 backend=backend)
    if res.get("traceback"):
        entry["traceback"] = res["traceback"]
    return entry


def _last_attempts(out: Path) -> dict[int, dict]:
    """The last log line of each index."""
    last = {}
    path = out / "log.jsonl"
    if path.is_file():
        for line in path.read_text().splitlines():
            with contextlib.suppress(ValueError):  # a line cut by a kill
                row = json.loads(line)
                if isinstance(row, dict) and isinstance(row.get("index"), int):
                    last[row["index"]] = row
    return last


@contextlib.contextmanager
def _appender(path: Path) -> Iterator[Callable[[dict], None]]:
    """Append JSON lines to ``path``, starting on a fresh line if a killed run left half of one."""
    with path.open("a+b") as f:
        if f.tell() > 0:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.write(b"\n")

        def write(row: dict) -> None:
            f.write((json.dumps(row, default=json_default) + "\n").encode())
            f.flush()

        yield write


def _bar(progress: bool, n: int, initial: int):
    from tqdm.auto import tqdm

    return tqdm(total=n, initial=initial, desc="dataset", unit="sample", disable=not progress,
                dynamic_ncols=True, smoothing=0.1)
