"""Many cell cycles into one dataset folder: deterministic, resumable, on local processes or Ray.

:func:`generate_dataset` calls a *sample function* once per sample index and stores what it
writes. The sample function is a picklable top-level function, named in the settings by its
dotted path (default ``cell.cellrun.dataset_sample``)::

    sample_fn(index: int, seed: int, work_dir: Path, **sample_kwargs) -> dict

It writes the sample's files into ``work_dir`` (an empty private folder) and returns the
sample's manifest fields (JSON-serialisable, no NaN). An optional ``"timings_s"`` entry
(``{stage: seconds}``) is taken out of the fields and kept in the manifest only. It must draw
only from ``numpy.random.default_rng(seed)``: then the same dataset seed gives byte-identical
sample files whatever the backend or worker count.

Per-sample seed: ``sample_seed(seed, index)`` = the first 64-bit word of
``numpy.random.SeedSequence(seed, spawn_key=(index,))`` shifted right by one bit (a 63-bit
integer, exact in JSON and int64 columns), so a sample can be remade alone from its row.

Folder layout (``out_dir``)::

    dataset.json          settings: format, n, seed, sample_fn, sample_kwargs (+ this schema);
                          a re-run with other settings is refused
    samples/000000/       one folder per complete sample: the sample's files and sample.json
                          (index, seed, files, the sample's fields: deterministic, no timings)
    manifest.jsonl        one row per sample index, sorted; rewritten atomically at the end of a
                          run; :func:`rebuild_manifest` remakes it from samples/ and log.jsonl
    log.jsonl             one line per attempt (append-only): the manifest row plus traceback
                          and backend; timings, host names and dates live here and in the
                          manifest only
    samples/.tmp-*, .work/, .lock    in-progress data and the run lock (removed or ignored)

Safety: only the driver process writes into ``out_dir``. Workers run the sample function in a
private work folder and return the files' bytes; the driver writes them into
``samples/.tmp-NNNNNN`` and renames that folder into place, so a sample folder is either
complete or absent. A re-run of the same settings takes a lock, deletes temp folders, skips
complete samples and makes the others (failed ones are retried).

Manifest row (``manifest.jsonl``, keys in this order, then the sample's own fields):
"""

from __future__ import annotations

import collections
import contextlib
import datetime
import importlib
import json
import logging
import math
import multiprocessing
import numbers
import operator
import os
import shutil
import socket
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import CellError, InputError
from .io import atomic_path, json_default

__all__ = [
    "BACKENDS",
    "DEFAULT_SAMPLE_FN",
    "MANIFEST_SCHEMA",
    "DatasetResult",
    "generate_dataset",
    "read_manifest",
    "rebuild_manifest",
    "sample_seed",
]

logger = logging.getLogger(__name__)

BACKENDS = ("local", "ray")
DEFAULT_SAMPLE_FN = "cell.cellrun.dataset_sample"
FORMAT = "solecell-dataset/1"

MANIFEST_SCHEMA = {
    "index": "int: sample index, 0 .. n-1",
    "seed": "int: the sample's seed, sample_seed(dataset seed, index); "
            "sample_fn(index, seed, dir) remakes the sample alone",
    "status": "str: 'done' (folder complete), 'failed' (sample_fn raised or its worker died) "
              "or 'pending' (not made yet: the run was interrupted)",
    "error": "str | null: 'ExceptionType: message' of a failed sample",
    "dir": "str | null: the sample's folder relative to the dataset folder, e.g. samples/000007",
    "files": "list[str]: the sample's files relative to dir, sorted (sample.json not listed)",
    "wall_s": "float | null: time the worker spent on the sample [s]",
    "timings_s": "object | null: per-stage times [s], as returned by sample_fn",
    "host": "str | null: host name of the worker that made the sample",
    "pid": "int | null: process id of that worker",
    "finished_utc": "str | null: ISO 8601 UTC time the sample finished",
    "...": "the fields sample_fn returned (done samples only)",
}
if __doc__:  # None under python -OO
    __doc__ += "".join(f"\n    {k:13s} {v}" for k, v in MANIFEST_SCHEMA.items()) + "\n"

_RUN_KEYS = ("wall_s", "timings_s", "host", "pid", "finished_utc")
_RESERVED = {"index", "seed", "status", "error", "dir", "files", *_RUN_KEYS}
_IDENTITY = ("format", "n", "seed", "sample_fn", "sample_kwargs")
_SAMPLE_JSON = "sample.json"
_DIED = ("worker process died (crashed or killed) while this sample or one running beside it "
         "was made; re-run to retry")


@dataclass(frozen=True)
class DatasetResult:
    """What a :func:`generate_dataset` call did.

    Attributes:
        out_dir: the dataset folder.
        manifest: ``out_dir / "manifest.jsonl"``.
        n: number of samples in the set.
        done: samples made by this call.
        skipped: samples found complete from an earlier run.
        failed: samples that failed in this call (re-run to retry them).
        failures: ``(index, error)`` of each failed sample, sorted by index.
        wall_s: wall time of the call [s].
        backend: ``"local"`` or ``"ray"``.
        workers: number of worker processes (Ray: CPUs used).
    """

    out_dir: Path
    manifest: Path
    n: int
    done: int
    skipped: int
    failed: int
    failures: tuple[tuple[int, str], ...]
    wall_s: float
    backend: str
    workers: int

    @property
    def complete(self) -> bool:
        """Every sample of the set is in its folder."""
        return self.done + self.skipped == self.n

    @property
    def samples_per_min(self) -> float:
        """Samples made (done or failed) per minute of this call's wall time."""
        return 60.0 * (self.done + self.failed) / self.wall_s if self.wall_s > 0 else 0.0


def sample_seed(seed: int, index: int) -> int:
    """The seed of sample ``index`` of a dataset seeded ``seed``: a 63-bit integer.

    Derived with ``numpy.random.SeedSequence(seed, spawn_key=(index,))``, so it depends only on
    ``(seed, index)``: not on ``n``, the backend or the order samples are made.
    """
    state = np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(1, dtype=np.uint64)
    return int(state[0]) >> 1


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
    progress: bool = True,
) -> DatasetResult:
    """Make (or complete) a dataset of ``n`` samples in ``out_dir``.

    Args:
        n: number of samples (indices 0 .. n-1).
        out_dir: dataset folder: new, empty, or one made by an earlier call with the same
            ``n``, ``seed``, ``sample_fn`` and ``sample_kwargs`` (then it is completed).
        seed: dataset seed, an integer >= 0.
        backend: ``"local"`` (worker processes on this machine, spawned) or ``"ray"``.
        workers: worker processes (default: the CPU count; Ray with ``ray_address``: the
            cluster's CPUs). ``local`` with 1 worker runs in this process.
        ray_address: address of a running Ray cluster (``backend="ray"`` only); without it
            a local Ray instance is started and shut down afterwards. With a remote cluster the
            sample function's module must be importable on its nodes; ``out_dir`` need not be
            shared (files come back to this process).
        sample_fn: the sample function or its dotted path (default
            :data:`DEFAULT_SAMPLE_FN`); a top-level function of an importable module.
        sample_kwargs: keyword arguments for the sample function (JSON-serialisable); part of
            the dataset's settings.
        progress: show a tqdm progress bar (samples/s, ETA).

    Returns:
        The :class:`DatasetResult`; the manifest is written even if the call is interrupted.

    Raises:
        InputError: bad argument, unusable sample function, Ray missing, or ``out_dir`` made
            with other settings or not a dataset folder.
        CellError: another run holds ``out_dir``'s lock, or Ray cannot start or connect.
    """
    n = _check_int("n", n, 1)
    seed = _check_int("seed", seed, 0)
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")
    if workers is not None:
        workers = _check_int("workers", workers, 1)
    if ray_address is not None and backend != "ray":
        raise InputError(f"ray_address={ray_address!r} needs backend='ray', got backend={backend!r}")
    fn_path = _resolve_fn(sample_fn if sample_fn is not None else DEFAULT_SAMPLE_FN)[0]
    kwargs = _check_kwargs(sample_kwargs)
    settings = {"format": FORMAT, "n": n, "seed": seed, "sample_fn": fn_path, "sample_kwargs": kwargs}

    start = time.perf_counter()
    out = Path(out_dir)
    with _locked(_prepare(out, settings)):
        width = _width(n)
        samples = out / "samples"
        samples.mkdir(exist_ok=True)
        _clean(out)
        complete = _complete(out, n)
        todo = [i for i in range(n) if i not in complete]
        logger.info("%s: %d of %d samples complete, %d to make (%s backend)",
                    out, len(complete), n, len(todo), backend)
        work_root = out / ".work"
        specs = [(fn_path, kwargs, i, sample_seed(seed, i), str(work_root.resolve())) for i in todo]
        done, failures = 0, []
        if backend == "local":
            workers = workers or os.cpu_count() or 1
        try:
            with contextlib.ExitStack() as stack:
                if todo:
                    work_root.mkdir(exist_ok=True)
                    if backend == "local":
                        results = _local_results(specs, workers)
                    else:
                        ray, workers = stack.enter_context(_ray_session(workers, ray_address))
                        results = _ray_results(ray, specs, workers)
                    stack.enter_context(contextlib.closing(results))
                    log = stack.enter_context(_appender(out / "log.jsonl"))
                    bar = stack.enter_context(_bar(progress, n, len(complete)))
                    for res in results:
                        if res["status"] == "done":
                            _store(samples, width, res)
                            done += 1
                        else:
                            failures.append((res["index"], res["error"]))
                            logger.warning("sample %d failed: %s", res["index"], res["error"])
                        log({**{k: v for k, v in res.items() if k != "file_data"}, "backend": backend})
                        bar.update(1)
                        bar.set_postfix(failed=len(failures), refresh=False)
            shutil.rmtree(work_root, ignore_errors=True)
        finally:
            manifest = rebuild_manifest(out)
    return DatasetResult(out, manifest, n, done, len(complete), len(failures),
                         tuple(sorted(failures)), time.perf_counter() - start, backend,
                         int(workers or 1))


def rebuild_manifest(out_dir: str | os.PathLike) -> Path:
    """Rewrite ``out_dir/manifest.jsonl`` from the sample folders and ``log.jsonl``.

    A sample folder is the truth for ``done``; the latest log line of an index supplies its
    run information (times, host) and, with no folder, a ``failed`` status. Written atomically.

    Returns:
        The manifest path.

    Raises:
        InputError: ``out_dir`` has no readable ``dataset.json``.
    """
    out = Path(out_dir)
    settings = _read_settings(out)
    n, width = settings["n"], _width(settings["n"])
    last = {}
    for row in _read_log(out / "log.jsonl"):
        last[row.get("index")] = row
    lines = []
    for i in range(n):
        folder = out / "samples" / f"{i:0{width}d}"
        seen = last.get(i, {})
        if (folder / _SAMPLE_JSON).is_file():
            record = json.loads((folder / _SAMPLE_JSON).read_text())
            fields = {k: v for k, v in record.items() if k not in _RESERVED}
            run = seen if seen.get("status") == "done" else {}
            row = {"index": i, "seed": record["seed"], "status": "done", "error": None,
                   "dir": f"samples/{folder.name}", "files": record["files"],
                   **{k: run.get(k) for k in _RUN_KEYS}, **fields}
        elif seen.get("status") == "failed":
            row = {"index": i, "seed": seen["seed"], "status": "failed", "error": seen["error"],
                   "dir": None, "files": [], **{k: seen.get(k) for k in _RUN_KEYS}}
        else:
            row = {"index": i, "seed": sample_seed(settings["seed"], i), "status": "pending",
                   "error": None, "dir": None, "files": [], **dict.fromkeys(_RUN_KEYS)}
        lines.append(json.dumps(row) + "\n")
    path = out / "manifest.jsonl"
    with atomic_path(path, force=True) as tmp:
        tmp.write_text("".join(lines))
    return path


# --- validation and settings -------------------------------------------------------------------

def _check_int(name: str, value, minimum: int) -> int:
    try:
        if isinstance(value, bool):
            raise TypeError
        value = operator.index(value)
    except TypeError:
        raise InputError(f"{name} must be an integer >= {minimum}, got {value!r}") from None
    if value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}, got {value}")
    return value


def _resolve_fn(spec) -> tuple[str, Callable]:
    """(dotted path, function) of a sample function given as a function or a dotted path."""
    if callable(spec):
        path = f"{spec.__module__}.{spec.__qualname__}"
        if spec.__module__ == "__main__" or "<" in spec.__qualname__ or "." in spec.__qualname__:
            raise InputError(f"sample_fn {path} must be a top-level function of an importable module "
                             "(worker processes import it by name)")
        if _resolve_fn(path)[1] is not spec:
            raise InputError(f"sample_fn {path}: importing that name gives another object")
        return path, spec
    if not isinstance(spec, str) or "." not in spec:
        raise InputError(f"sample_fn must be a function or a dotted path 'module.function', got {spec!r}")
    module, _, name = spec.rpartition(".")
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        hint = " (it is written by the cell-run stage; pass another sample_fn meanwhile)" \
            if spec == DEFAULT_SAMPLE_FN and getattr(exc, "name", None) == "cell.cellrun" else ""
        raise InputError(f"sample function {spec} cannot be imported: {exc}{hint}") from None
    if not callable(fn):
        raise InputError(f"sample function {spec} is not callable")
    return spec, fn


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


def _read_settings(out: Path) -> dict:
    path = out / "dataset.json"
    try:
        settings = json.loads(path.read_text())
        if settings.get("format") != FORMAT:
            raise ValueError(f"format {settings.get('format')!r}, expected {FORMAT!r}")
        return settings
    except FileNotFoundError:
        raise InputError(f"{out} is not a dataset folder: no dataset.json") from None
    except (ValueError, AttributeError) as exc:
        raise InputError(f"{path}: not a SoleCell dataset settings file ({exc})") from None


def _prepare(out: Path, settings: dict) -> Path:
    """Create ``out`` with its dataset.json, or check an existing one has the same settings."""
    if out.exists() and not out.is_dir():
        raise InputError(f"{out} exists and is not a folder; choose another output folder")
    if (out / "dataset.json").exists():
        old = _read_settings(out)
        diff = [k for k in _IDENTITY if old.get(k) != settings[k]]
        if diff:
            said = ", ".join(f"{k}={old.get(k)!r} (now {settings[k]!r})" for k in diff)
            raise InputError(f"{out} holds a dataset made with other settings: {said}; re-run with "
                             "the same settings to complete it, or choose another output folder")
        from . import __version__

        if old.get("solecell_version") != __version__:
            logger.warning("%s was started with solecell %s, this is %s", out,
                           old.get("solecell_version"), __version__)
        return out
    if out.is_dir() and any(out.iterdir()):
        raise InputError(f"{out} is not empty and has no dataset.json: not a dataset folder, left "
                         "untouched; choose a new or empty output folder")
    from . import __version__

    out.mkdir(parents=True, exist_ok=True)
    meta = {**settings, "solecell_version": __version__,
            "created_utc": _utc_now(), "manifest_schema": MANIFEST_SCHEMA}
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
    with open(out / ".lock", "a+") as f:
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
        shutil.rmtree(path)
    if stale:
        logger.info("removed %d half-written folder(s) of an interrupted run in %s", len(stale), out)


def _complete(out: Path, n: int) -> set[int]:
    """Indices whose sample folder is in place."""
    done, width = set(), _width(n)
    for folder in (out / "samples").iterdir():
        if folder.name.startswith("."):
            continue
        ok = folder.name.isdigit() and int(folder.name) < n and folder.name == f"{int(folder.name):0{width}d}"
        if not (ok and (folder / _SAMPLE_JSON).is_file()):
            raise InputError(f"{folder}: not a sample folder of this dataset (expected "
                             f"samples/NNNNNN/{_SAMPLE_JSON} with NNNNNN < {n}); move it away")
        done.add(int(folder.name))
    return done


def _utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


# --- the task (runs in the workers) ---------------------------------------------------------------

def _run_sample(fn_path: str, kwargs: dict, index: int, seed: int, work_root: str) -> dict:
    """Make one sample in a private folder; return its row with the files' bytes (``file_data``).

    Any exception of the sample function becomes a ``failed`` row: one bad sample never stops
    the run.
    """
    start = time.perf_counter()
    row = {"index": index, "seed": seed, "status": "failed", "error": None}
    root = work_root if os.path.isdir(work_root) else None  # a remote Ray node: system temp
    try:
        with tempfile.TemporaryDirectory(prefix=f"{index}-", dir=root) as tmp:
            fields = _resolve_fn(fn_path)[1](index, seed, Path(tmp), **kwargs)
            fields, timings = _check_fields(fields)
            data = _read_files(Path(tmp))
        row.update(status="done", fields=fields, timings_s=timings, file_data=data,
                   files=sorted(data))
    except Exception as exc:
        row.update(error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    row.update(wall_s=time.perf_counter() - start, host=socket.gethostname(), pid=os.getpid(),
               finished_utc=_utc_now())
    return row


def _check_fields(fields) -> tuple[dict, dict | None]:
    if not isinstance(fields, Mapping):
        raise InputError(f"sample_fn must return a dict of manifest fields, got {type(fields).__name__}")
    fields = dict(fields)
    timings = fields.pop("timings_s", None)
    clash = sorted(_RESERVED & set(fields))
    if clash:
        raise InputError(f"sample_fn returned reserved manifest field(s) {', '.join(clash)}")
    if timings is not None:
        if not isinstance(timings, Mapping) or not all(
                isinstance(k, str) and isinstance(v, numbers.Real) and not isinstance(v, bool)
                and math.isfinite(v) and v >= 0 for k, v in timings.items()):
            raise InputError(f"sample_fn's timings_s must map stage names to seconds >= 0, got {timings!r}")
        timings = {k: float(v) for k, v in timings.items()}
    try:
        fields = json.loads(json.dumps(fields, allow_nan=False, default=json_default))
    except (TypeError, ValueError) as exc:
        raise InputError(f"sample_fn returned fields that are not JSON-serialisable without NaN: {exc}") \
            from None
    return fields, timings


def _read_files(folder: Path) -> dict[str, bytes]:
    data = {}
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder).as_posix()
        if path.is_symlink():
            raise InputError(f"sample_fn wrote a symbolic link {rel}; write regular files only")
        if path.is_file():
            if rel == _SAMPLE_JSON:
                raise InputError(f"sample_fn wrote {_SAMPLE_JSON}, a name the dataset reserves")
            data[rel] = path.read_bytes()
    return data


def _store(samples: Path, width: int, res: dict) -> None:
    """Write a done sample into a temp folder, then rename it into place (the driver only)."""
    final = samples / f"{res['index']:0{width}d}"
    tmp = samples / f".tmp-{final.name}"  # under the run lock: no one else writes here
    tmp.mkdir()
    try:
        for rel, data in res["file_data"].items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)
        record = {"index": res["index"], "seed": res["seed"], "files": res["files"], **res["fields"]}
        (tmp / _SAMPLE_JSON).write_text(json.dumps(record, indent=2) + "\n")
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def _appender(path: Path) -> Iterator[Callable[[dict], None]]:
    """Append JSON lines to ``path``, starting on a fresh line if a killed run left half of one."""
    with open(path, "a+b") as f:
        if f.tell() > 0:
            f.seek(-1, os.SEEK_END)
            if f.read(1) != b"\n":
                f.write(b"\n")

        def write(row: dict) -> None:
            f.write((json.dumps(row, default=json_default) + "\n").encode())
            f.flush()

        yield write


def _read_log(path: Path) -> Iterator[dict]:
    if not path.is_file():
        return
    for line in path.read_text().splitlines():
        with contextlib.suppress(ValueError):  # a line cut by a kill
            row = json.loads(line)
            if isinstance(row, dict):
                yield row


def _bar(progress: bool, n: int, initial: int):
    from tqdm.auto import tqdm

    return tqdm(total=n, initial=initial, desc="dataset", unit="sample", disable=not progress,
                dynamic_ncols=True, smoothing=0.1)


# --- backends ----------------------------------------------------------------------------------

def _lost(spec, why: str) -> dict:
    """The failed row of a sample whose worker died."""
    return {"index": spec[2], "seed": spec[3], "status": "failed", "error": why,
            **dict.fromkeys(_RUN_KEYS), "finished_utc": _utc_now()}


def _worker_init(parent_pid: int) -> None:
    """Worker set-up: leave Ctrl-C to the driver, and exit if the driver dies (SIGKILL)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _local_results(specs: list, workers: int) -> Iterator[dict]:
    """Rows of ``specs`` made by ``workers`` spawned processes (in this process if 1)."""
    if workers == 1:
        yield from (_run_sample(*spec) for spec in specs)
        return
    todo, pending, pool, broken = collections.deque(specs), {}, None, False
    ctx = multiprocessing.get_context("spawn")  # PyBullet and numba do not survive a fork
    try:
        while todo or pending:
            if pool is None:
                pool, broken = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                                                   initargs=(os.getpid(),)), False
            # As many in flight as workers: a crash then only involves samples that were running.
            while not broken and todo and len(pending) < workers:
                try:
                    pending[pool.submit(_run_sample, *todo[0])] = todo[0]
                    todo.popleft()
                except BrokenProcessPool:
                    broken = True
            if pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    spec = pending.pop(fut)
                    try:
                        row = fut.result()
                    except BrokenProcessPool:  # its worker, or one beside it, died
                        broken, row = True, _lost(spec, _DIED)
                    yield row
            if broken and not pending:  # a fresh pool for the rest
                _terminate(pool)
                pool = None
    finally:
        if pool is not None:
            _terminate(pool)


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now, killing samples in progress (no public API for that before 3.14)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in processes:
        with contextlib.suppress(Exception):
            p.join(5)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise InputError("backend 'ray' needs Ray, an optional extra: pip install .[ray]") from None
    return ray


@contextlib.contextmanager
def _ray_session(workers: int | None, address: str | None):
    """Yield ``(ray, cpus)``: Ray initialised here (and shut down after) unless it already was."""
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        try:
            if address:
                ray.init(address=address, logging_level=logging.WARNING)
            else:
                ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False,
                         logging_level=logging.WARNING)
        except Exception as exc:
            raise CellError(f"could not start or reach Ray{f' at {address}' if address else ''}: "
                            f"{exc}") from None
    try:
        yield ray, workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    finally:
        if started:
            ray.shutdown()


def _ray_results(ray, specs: list, cpus: int) -> Iterator[dict]:
    """Rows of ``specs`` made by Ray tasks, up to two per CPU in flight."""
    task = ray.remote(num_cpus=1, max_retries=0)(_run_sample)
    todo, pending = iter(specs), {}
    try:
        while True:
            while len(pending) < 2 * cpus and (spec := next(todo, None)) is not None:
                pending[task.remote(*spec)] = spec
            if not pending:
                return
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            spec = pending.pop(ref)
            try:
                row = ray.get(ref)
            except Exception as exc:  # the task's worker died or Ray failed it
                row = _lost(spec, f"Ray task failed: {type(exc).__name__}: {exc}")
            yield row
    finally:
        for ref in pending:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)


def read_manifest(path: str | os.PathLike) -> list[dict]:
    """The rows of a ``manifest.jsonl`` (or of a dataset folder's manifest), in index order."""
    path = Path(path)
    if path.is_dir():
        path = path / "manifest.jsonl"
    if not path.is_file():
        raise InputError(f"{path}: no such manifest")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
