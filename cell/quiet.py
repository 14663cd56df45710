"""Output that C and C++ libraries write straight to the process's stdout and stderr
(PyBullet's ``b3Warning``/``b3Error`` lines, open3d's and RPly's messages), kept off the terminal.

Python cannot catch it with ``contextlib.redirect_stdout``: it is written to file descriptors 1
and 2 below Python. :func:`to_log` points both descriptors at a temporary file around a library
call and sends what was written to the log, one record per line, so a command prints only its own
lines and ``-v`` still shows the libraries' messages.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import re
import sys
import tempfile
from collections.abc import Iterator

__all__ = ["to_log"]

_ANSI = re.compile(r"\x1b\[[0-9;]*m")  # open3d colours its warnings

try:
    _LIBC: ctypes.CDLL | None = ctypes.CDLL(None)
except OSError:  # pragma: no cover - no C library to flush (not Linux/macOS)
    _LIBC = None


@contextlib.contextmanager
def to_log(logger: logging.Logger, level: int = logging.INFO) -> Iterator[None]:
    """Capture what is written to fds 1 and 2 inside the block and log it on ``logger``.

    C's stdio buffers stdout when it is not a terminal, so the C library's buffers are flushed
    before the descriptors are put back (else the text would appear after the block). Where the
    descriptors cannot be duplicated (an embedded interpreter), the block runs uncaptured.
    """
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    try:
        buf = tempfile.TemporaryFile()
        saved = [os.dup(1), os.dup(2)]
    except OSError:
        yield
        return
    with buf:
        os.dup2(buf.fileno(), 1)
        os.dup2(buf.fileno(), 2)
        try:
            yield
        finally:
            if _LIBC is not None:
                _LIBC.fflush(None)
            for fd, old in zip((1, 2), saved, strict=True):
                os.dup2(old, fd)
                os.close(old)
            buf.seek(0)
            text = _ANSI.sub("", buf.read().decode("utf-8", "replace"))
            for line in text.replace("\r", "\n").splitlines():
                if line.strip():
                    logger.log(level, "%s", line.strip())
