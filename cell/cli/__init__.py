"""The ``solecell`` command: one subcommand per stage of the cell, plus runs and studies.

Each subcommand lives in its own module of this package and exposes ``add_parser(subparsers)``,
which registers its arguments and sets ``func(args) -> int``. Modules are discovered, so a new
stage adds a module here and nothing else. Heavy imports happen inside ``func``.

Exit status (README, "Errors and guarantees"): 0 done; 1 done but incomplete (a dataset with
failed samples); 2 an error, said in one line on stderr: a :class:`cell.errors.CellError`, an OS
error (a file, a disk, a permission), running out of memory, or any other exception from below
(its traceback goes to the log: ``-vv``); 130 interrupted (Ctrl-C, SIGINT); 143 terminated
(SIGTERM). Interruptions unwind like errors, so no command leaves a partial output behind.
:class:`cell.errors.CellWarning` warnings are printed as one line each, on stdout with the
command's report; other libraries' warnings go to the log.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import pkgutil
import signal
import sys
import threading
import warnings

from ..errors import CellError, CellWarning

__all__ = ["main", "build_parser", "Terminated"]

logger = logging.getLogger(__name__)

# Order in ``solecell --help``: the order data flows through the cell.
_ORDER = ["sole", "scan", "knots", "plan", "paper", "robot", "run", "line", "replay", "study",
          "dataset"]


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every subcommand module of this package registered.

    With ``command``, only that subcommand gets its options; the others are listed with their
    help line: their options come from the settings dataclasses, whose modules cost ~0.25 s to
    import (``solecell --help`` went from 0.37 s to below 0.1 s; ``benchmarks/bench_startup.py``).
    """
    parser = _Parser(
        prog="solecell",
        description="SoleCell: a robot-cell digital twin for glue dispensing on shoe soles.",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"solecell {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log more (-v info, -vv debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    names = [m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")]
    for name in sorted(names, key=lambda n: (_ORDER.index(n) if n in _ORDER else len(_ORDER), n)):
        module = importlib.import_module(f"{__name__}.{name}")
        if command is None or name == command:
            module.add_parser(sub)
        else:
            sub.add_parser(name, help=module.HELP)
    return parser


def _command(argv: list[str]) -> str:
    """The subcommand named in ``argv`` (its first word that is not an option), or ""."""
    return next((a for a in argv if not a.startswith("-")), "")


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the command unwinds (temporary files and
    folders removed, a dataset's index written) before it exits with status 143."""


_SIGNALLED: list[int] = []  # the signals that arrived during the command


def _on_signal(signum, frame):
    # a library may wrap what the handler raises (an extension module interrupted while it
    # initialises raises "ImportError: initialization failed"): the signal is remembered too
    _SIGNALLED.append(signum)
    raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _os_error(exc: OSError) -> str:
    if exc.strerror and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror}"
    return _one_line(exc)


def main(argv: list[str] | None = None) -> int:
    """Run ``solecell`` with ``argv`` (default: the process arguments); returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command(argv))
    args = parser.parse_args(argv)
    logging.basicConfig(level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    name = f"solecell {args.command}"

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, CellWarning):
            print(f"{name}: warning: {message}")  # with the command's report, on stdout
        else:  # the libraries' own warnings are not this command's lines
            logger.debug("%s:%s: %s: %s", filename, lineno, category.__name__, message)

    previous = {}
    if threading.current_thread() is threading.main_thread():
        _SIGNALLED.clear()
        previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, _on_signal)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not if ignored
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, _on_signal)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", CellWarning)
            warnings.showwarning = show
            return int(args.func(args) or 0)
    except BaseException as exc:
        wrapped = bool(_SIGNALLED) and not isinstance(exc, (Terminated, KeyboardInterrupt))
        if wrapped:
            logger.debug("the signal arrived as %r", exc, exc_info=True)
            exc = Terminated() if _SIGNALLED[0] == signal.SIGTERM else KeyboardInterrupt()
        status = _status(name, exc)
        if wrapped:
            # what was interrupted is half-initialised: open3d's, stopped while it loads, reports
            # "leaks" and exits 1 at interpreter shutdown. Ours has unwound: end here instead.
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)
        return status
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _status(name: str, exc: BaseException) -> int:
    """One line on stderr for what ended the command, and its exit status."""
    if isinstance(exc, (SystemExit, GeneratorExit)):  # argparse's usage errors: its own line
        raise exc
    if isinstance(exc, KeyboardInterrupt):
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
    if isinstance(exc, Terminated):
        print(f"{name}: terminated", file=sys.stderr)
        return 143
    if isinstance(exc, CellError):
        print(f"{name}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    logger.debug("traceback", exc_info=exc)
    if isinstance(exc, MemoryError):
        why = "out of memory (ask for less: see 'Errors and guarantees' in the README for the limits)"
    elif isinstance(exc, OSError):
        why = _os_error(exc)
    else:  # a library's error that SoleCell did not wrap: still one line
        why = f"{type(exc).__name__}: {_one_line(exc)} (unexpected; -vv shows the traceback)"
    print(f"{name}: error: {why}", file=sys.stderr)
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
