"""Where dataset samples are made: the task a worker runs, a local process pool, and Ray.

:mod:`cell.dataset` owns the dataset folder and calls these; nothing here writes into it. A task
(:func:`run_sample`) makes one sample and returns its row with the sample's bytes, so the driver
alone writes, and Ray nodes need no shared filesystem. Rows carry what a worker knows about itself
(:data:`RUN_KEYS`); a sample function may not return fields of those names or of the index's own
columns (:data:`RESERVED`).
"""

from __future__ import annotations

import contextlib
import datetime
import importlib
import io
import json
import logging
import math
import multiprocessing
import numbers
import os
import signal
import socket
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Generator, Iterable, Mapping
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from .errors import CellError, InputError
from .io import json_default
from .samplefile import ARRAYS_FILE, RUN_RECORD, encode_sample

__all__ = ["RUN_KEYS", "RESERVED", "resolve_fn", "run_sample", "local_results", "import_ray", "probe_ray",
           "ray_session", "ray_results", "utc_now"]

logger = logging.getLogger(__name__)

RUN_KEYS = ("wall_s", "cpu_s", "host", "pid", "node_id", "node_ip", "finished_utc")
RESERVED = {"index", "seed", "status", "error", "file", "size_bytes", "sha256", *RUN_KEYS, "timings_s",
            "arrays"}

_DIED = ("worker process died (crashed or killed) while this sample or one running beside it "
         "was made; re-run to retry")


def resolve_fn(spec) -> tuple[str, Callable]:
    """(dotted path, function) of a sample function given as a function or a dotted path."""
    if callable(spec):
        path = f"{spec.__module__}.{spec.__qualname__}"
        if spec.__module__ == "__main__" or "<" in spec.__qualname__ or "." in spec.__qualname__:
            raise InputError(f"sample_fn {path} must be a top-level function of an importable module "
                             "(worker processes import it by name)")
        if resolve_fn(path)[1] is not spec:
            raise InputError(f"sample_fn {path}: importing that name gives another object")
        return path, spec
    if not isinstance(spec, str) or "." not in spec:
        raise InputError(f"sample_fn must be a function or a dotted path 'module.function', got {spec!r}")
    module, _, name = spec.rpartition(".")
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise InputError(f"sample function {spec} cannot be imported: {exc}") from None
    if not callable(fn):
        raise InputError(f"sample function {spec} is not callable")
    return spec, fn


def utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


# --- the task (runs in the workers) ---------------------------------------------------------------

def run_sample(fn_path: str, kwargs: dict, fmt: str, index: int, seed: int, work_root: str) -> dict:
    """Make one sample; return its row with its bytes (``data``: the .npz; ``files``: a run
    folder's files).

    Any exception of the sample function becomes a ``failed`` row: one bad sample never stops
    the run.
    """
    start, cpu = time.perf_counter(), time.process_time()
    row = {"index": index, "seed": seed, "status": "failed", "error": None}
    root = work_root if os.path.isdir(work_root) else None  # a remote Ray node: system temp
    try:
        fn = resolve_fn(fn_path)[1]
        meta = {"index": index, "seed": seed, "sample_fn": fn_path, "params": kwargs}
        if fmt == "npz":
            fields, arrays, timings = _check_result(fn(index, seed, None, **kwargs))
            if arrays is None:
                raise InputError("sample_fn returned no 'arrays': an npz sample stores arrays")
            row["data"] = encode_sample(arrays, {**meta, "fields": fields})
        else:
            with tempfile.TemporaryDirectory(prefix=f"{index}-", dir=root) as tmp:
                fields, arrays, timings = _check_result(fn(index, seed, Path(tmp), **kwargs))
                files = _read_files(Path(tmp))
            if arrays is not None:
                if ARRAYS_FILE in files:
                    raise InputError(f"sample_fn wrote {ARRAYS_FILE} and returned arrays; the dataset "
                                     f"stores returned arrays under that name")
                files[ARRAYS_FILE] = encode_sample(arrays, {**meta, "fields": fields})
            row["files"] = files
        row.update(status="done", fields=fields, timings_s=timings)
    except Exception as exc:
        row.update(error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    row.update(wall_s=time.perf_counter() - start, cpu_s=time.process_time() - cpu,
               host=socket.gethostname(), pid=os.getpid(),
               finished_utc=utc_now())
    return row


def _check_result(result) -> tuple[dict, dict | None, dict | None]:
    """``(fields, arrays, timings)`` of what a sample function returned."""
    if not isinstance(result, Mapping):
        raise InputError(f"sample_fn must return a dict of fields, got {type(result).__name__}")
    fields = dict(result)
    timings, arrays = fields.pop("timings_s", None), fields.pop("arrays", None)
    clash = sorted(RESERVED & set(fields))
    if clash:
        raise InputError(f"sample_fn returned reserved field name(s) {', '.join(clash)}")
    if timings is not None:
        if not isinstance(timings, Mapping) or not all(
                isinstance(k, str) and isinstance(v, numbers.Real) and not isinstance(v, bool)
                and math.isfinite(v) and float(v) >= 0 for k, v in timings.items()):
            raise InputError(f"sample_fn's timings_s must map stage names to seconds >= 0, got {timings!r}")
        timings = {k: float(v) for k, v in timings.items()}
    try:
        fields = json.loads(json.dumps(fields, allow_nan=False, default=json_default))
    except (TypeError, ValueError) as exc:
        raise InputError(f"sample_fn returned fields that are not JSON-serialisable without NaN: {exc}") \
            from None
    return fields, arrays, timings


def _read_files(folder: Path) -> dict[str, bytes]:
    data = {}
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder).as_posix()
        if path.is_symlink():
            raise InputError(f"sample_fn wrote a symbolic link {rel}; write regular files only")
        if path.is_file():
            if rel == RUN_RECORD:
                raise InputError(f"sample_fn wrote {RUN_RECORD}, a name the dataset reserves")
            data[rel] = path.read_bytes()
    return data


# --- the local backend ---------------------------------------------------------------------------

def _lost(spec, why: str) -> dict:
    """The failed row of a sample whose worker died."""
    return {"index": spec[3], "seed": spec[4], "status": "failed", "error": why,
            **dict.fromkeys(RUN_KEYS), "finished_utc": utc_now()}


def _worker_init(parent_pid: int) -> None:
    """Worker set-up: leave Ctrl-C to the driver, exit cleanly on SIGTERM, and exit if the driver
    dies (SIGKILL).

    A clean exit runs multiprocessing's finalizers: a worker killed outright leaves the semaphores
    its libraries made (tqdm's lock) to the resource tracker, which then warns "leaked semaphore
    objects" on the driver's terminal.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    # One OpenMP thread per worker (open3d reads it when it loads, in the first sample): the
    # workers already fill the cores, and OpenMP threads beyond them spin against each other.
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def local_results(specs: Iterable, workers: int) -> Generator[dict, None, None]:
    """Rows of ``specs`` made by ``workers`` spawned processes (in this process if 1)."""
    if workers == 1:
        yield from (run_sample(*spec) for spec in specs)
        return
    todo, pool, broken, finished = iter(specs), None, False, False
    pending: dict = {}
    spec = next(todo, None)
    ctx = multiprocessing.get_context("spawn")  # PyBullet and numba do not survive a fork
    try:
        while spec is not None or pending:
            if pool is None:
                pool, broken = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                                                   initargs=(os.getpid(),)), False
            # As many in flight as workers: a crash then only involves samples that were running.
            while not broken and spec is not None and len(pending) < workers:
                try:
                    pending[pool.submit(run_sample, *spec)] = spec
                    spec = next(todo, None)
                except BrokenProcessPool:
                    broken = True
            if pending:
                ready, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in ready:
                    lost = pending.pop(fut)
                    try:
                        row = fut.result()
                    except BrokenProcessPool:  # its worker, or one beside it, died
                        broken, row = True, _lost(lost, _DIED)
                    yield row
            if broken and not pending:  # a fresh pool for the rest
                _terminate(pool)
                pool = None
        finished = True
    finally:
        if pool is not None:
            if finished:
                pool.shutdown(wait=True)
            else:
                _terminate(pool)


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now, ending samples in progress (no public API for that before 3.14)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in processes:
        with contextlib.suppress(Exception):
            p.join(5)
            if p.is_alive():
                p.kill()
                p.join(5)


# --- the Ray backend -----------------------------------------------------------------------------

def import_ray():
    try:
        import ray
    except ImportError:
        raise InputError("backend 'ray' needs Ray, an optional extra: pip install .[ray]") from None
    return ray


def probe_ray(address: str, timeout_s: float = 3.0) -> None:
    """Refuse at once an address where no Ray head answers.

    ``ray.init`` on a closed or foreign port retries for minutes, printing a stream of
    ``gcs_client`` lines, and can end the process; so first open a TCP connection and check an
    HTTP/2 (gRPC) server answers, as Ray's GCS and Ray Client servers do.

    Raises:
        InputError: not ``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``.
        CellError: nothing listens there, or something that is not a gRPC server.
    """
    if address == "auto":
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        raise InputError(f"ray_address must be HOST:PORT, ray://HOST:PORT or 'auto', got {address!r}")
    preface = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])  # + SETTINGS
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s) as s:
            s.sendall(preface)
            head = b""
            while len(head) < 9:
                chunk = s.recv(9 - len(head))
                if not chunk:
                    break
                head += chunk
    except OSError as exc:
        raise CellError(f"no Ray cluster at {address}: {exc.strerror or exc}") from None
    if len(head) < 9 or head[3] != 4:  # a server's first HTTP/2 frame is SETTINGS (type 4)
        raise CellError(f"no Ray cluster at {address}: something answers there, but not Ray (no gRPC)")


class _ToLog(io.TextIOBase):
    """A text stream whose lines go to this module's logger (INFO): what Ray prints on its own."""

    def write(self, text: str) -> int:
        for line in text.splitlines():
            if line.strip():
                logger.info("ray: %s", line)
        return len(text)


@contextlib.contextmanager
def ray_session(workers: int | None, address: str | None):
    """Yield ``(ray, cpus)``: Ray initialised here (and shut down after) unless it already was.

    Ray's own output (its error listener prints node deaths and worker crashes on stdout) goes to
    the log, so a command prints only its own lines; workers' output stays in Ray's logs.
    """
    ray = import_ray()
    started = not ray.is_initialized()
    main = threading.current_thread() is threading.main_thread()
    with contextlib.redirect_stdout(_ToLog()):
        if started:
            handler = signal.getsignal(signal.SIGTERM) if main else None
            try:
                if address:
                    ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
                else:
                    ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False,
                             logging_level=logging.WARNING, log_to_driver=False)
            except Exception as exc:
                raise CellError(f"could not start or reach Ray{f' at {address}' if address else ''}: "
                                f"{exc}") from None
            finally:
                if handler is not None:  # ray.init sets SIGTERM to sys.exit(15): keep the caller's
                    signal.signal(signal.SIGTERM, handler)
        try:
            yield ray, workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        finally:
            if started:
                ray.shutdown()


def _ray_sample(*spec) -> dict:
    """The Ray task: one sample, with the node that made it."""
    import ray

    row = run_sample(*spec)
    row.update(node_id=ray.get_runtime_context().get_node_id(), node_ip=ray.util.get_node_ip_address())
    return row


def ray_results(ray, specs: Iterable, cpus: int) -> Generator[dict, None, None]:
    """Rows of ``specs`` made by Ray tasks, up to two per CPU in flight.

    A task whose worker or node dies is run again by Ray (``max_retries``), elsewhere if its node
    is gone; the driver stores each index once, so nothing is lost or duplicated.
    """
    task = ray.remote(num_cpus=1, max_retries=3)(_ray_sample)
    todo, pending = iter(specs), dict[object, tuple]()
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
            except Exception as exc:  # retries used up, or Ray failed the task
                row = _lost(spec, f"Ray task failed: {type(exc).__name__}: {exc}")
            yield row
    finally:
        for ref in pending:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
