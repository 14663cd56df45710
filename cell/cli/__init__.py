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
import pkgutil
import signal
import sys
import threading
import warnings

from ..errors import CellError, CellWarning

__all__ = ["main", "build_parser", "Terminated"]

logger = logging.getLogger(__name__)

# Order in ``solecell --help``: the order data flows through the cell.
_ORDER = ["sole", "scan", "knots", "plan", "paper", "robot", "run", "replay", "study", "dataset"]


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand module of this package registered."""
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
        importlib.import_module(f"{__name__}.{name}").add_parser(sub)
    return parser


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that the command unwinds (temporary files and
    folders removed, a dataset's index written) before it exits with status 143."""


def _terminate(signum, frame):
    raise Terminated


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _os_error(exc: OSError) -> str:
    if exc.strerror and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror}"
    return _one_line(exc)


def main(argv: list[str] | None = None) -> int:
    """Run ``solecell`` with ``argv`` (default: the process arguments); returns the exit status."""
    parser = build_parser()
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

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", CellWarning)
            warnings.showwarning = show
            return int(args.func(args) or 0)
    except CellError as exc:
        print(f"{name}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print(f"{name}: terminated", file=sys.stderr)
        return 143
    except MemoryError:
        print(f"{name}: error: out of memory (ask for less: see 'Errors and guarantees' in the "
              "README for the limits)", file=sys.stderr)
        return 2
    except OSError as exc:
        logger.debug("traceback", exc_info=True)
        print(f"{name}: error: {_os_error(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # a library's error that SoleCell did not wrap: still one line
        logger.debug("traceback", exc_info=True)
        print(f"{name}: error: {type(exc).__name__}: {_one_line(exc)} (unexpected; -vv shows the "
              "traceback)", file=sys.stderr)
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
