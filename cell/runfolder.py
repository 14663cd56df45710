"""Run folders on disk: telling one from any other folder, building one beside its final name,
replacing one (``--force``) and resuming one (``--resume``).

A run is built in a hidden sibling ``.NAME.partial-PID`` and renamed into place when complete, so
``NAME`` either holds a whole run or does not exist. A process killed outright (SIGKILL, power)
leaves its sibling behind; the next run into the same ``NAME`` removes the siblings of processes
that are gone. A run folder is recognised by its files (``settings.json`` with the run's
settings, ``summary.json``, ``report.md``, only regular files), never by its name: ``--force``
replaces only such a folder, never one a user made.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
from pathlib import Path

from .errors import OutputError, OutputExistsError

__all__ = ["RUN_FILES", "partial_path", "clean_stale", "is_run_folder", "why_not_resumable",
           "check_replaceable", "replace_folder"]

logger = logging.getLogger(__name__)

RUN_FILES = ("settings.json", "summary.json", "report.md")
"""The files every run folder has (with ``settings.json`` holding ``{"settings": ...}``)."""

_SIBLING = re.compile(r"\.(?P<name>.+)\.(?P<kind>partial|old)-(?P<pid>\d+)")


def partial_path(out: Path) -> Path:
    """The hidden sibling this process builds ``out`` in."""
    return out.parent / f".{out.name}.partial-{os.getpid()}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def clean_stale(out: Path) -> list[Path]:
    """Remove what killed runs into ``out`` left: ``.NAME.partial-PID`` folders of processes that
    are gone; a ``.NAME.old-PID`` (a replaced run whose replacement was cut short) is put back as
    ``NAME`` when ``NAME`` is missing, else removed. Returns the paths removed or restored."""
    done: list[Path] = []
    if not out.parent.is_dir():
        return done
    for entry in out.parent.iterdir():
        m = _SIBLING.fullmatch(entry.name)
        if (not m or m["name"] != out.name or int(m["pid"]) == os.getpid()
                or _alive(int(m["pid"])) or entry.is_symlink() or not entry.is_dir()):
            continue
        if m["kind"] == "old" and not out.exists():
            entry.rename(out)
            logger.warning("restored %s from %s (its replacement was interrupted)", out, entry.name)
        else:
            shutil.rmtree(entry, ignore_errors=True)
            logger.info("removed %s, left by a run that was killed", entry)
        done.append(entry)
    return done


def _json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def is_run_folder(path: str | os.PathLike) -> bool:
    """True when ``path`` is a folder (not a link) of regular files only, holding a run's
    ``settings.json`` (with its settings), ``summary.json`` (with a headline) and ``report.md``."""
    path = Path(path)
    if path.is_symlink() or not path.is_dir():
        return False
    entries = list(path.iterdir())
    if any(e.is_symlink() or not e.is_file() for e in entries):
        return False
    if not all((path / name).is_file() for name in RUN_FILES):
        return False
    settings, summary = _json(path / "settings.json"), _json(path / "summary.json")
    return (isinstance(settings, dict) and isinstance(settings.get("settings"), dict)
            and isinstance(summary, dict) and "headline" in summary)


def _flat(d, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def why_not_resumable(path: str | os.PathLike, settings) -> str | None:
    """None when ``path`` holds a complete run of exactly ``settings``; else why it does not.

    Complete: a run folder (:func:`is_run_folder`) whose every file listed in ``summary.json``
    is there and not empty.
    """
    from .io import json_default

    path = Path(path)
    if not is_run_folder(path):
        return (f"{path} is not a run folder (a run has {', '.join(RUN_FILES)} and regular files "
                "only)")
    saved = _flat(_json(path / "settings.json")["settings"])
    wanted = _flat(json.loads(json.dumps(settings.to_dict(), default=json_default)))
    differ = [k for k in sorted(set(saved) | set(wanted)) if saved.get(k) != wanted.get(k)]
    if differ:
        shown = ", ".join(f"{k} {saved.get(k)!r} there, {wanted.get(k)!r} now" for k in differ[:3])
        more = f" and {len(differ) - 3} more" if len(differ) > 3 else ""
        return f"{path} holds a run with other settings ({shown}{more})"
    for entry in _json(path / "summary.json").get("files", {}).values():
        name = entry.get("path") if isinstance(entry, dict) else None
        if not name or not (path / name).is_file() or (path / name).stat().st_size == 0:
            return f"{path} is incomplete: {name} is missing or empty"
    return None


def replace_folder(new: Path, out: Path, *, force: bool) -> None:
    """Rename the finished ``new`` folder to ``out``; with ``force`` an existing run folder at
    ``out`` is replaced (it stays whole until ``new`` is in place, then is deleted).

    Raises:
        OutputExistsError: ``out`` exists and ``force`` is false.
        OutputError: ``out`` exists and is not a run folder.
    """
    if not (out.exists() or out.is_symlink()):
        new.rename(out)
        return
    check_replaceable(out, force)
    old = out.parent / f".{out.name}.old-{os.getpid()}"  # clean_stale puts it back if cut short
    out.rename(old)
    new.rename(out)
    shutil.rmtree(old, ignore_errors=True)


def check_replaceable(out: Path, force: bool) -> None:
    """Refuse ``out`` as a run's destination unless it does not exist, or it is a run folder and
    ``force`` is set.

    Raises:
        OutputExistsError: it exists and ``force`` is false.
        OutputError: it is not a run folder (a file, a link, a folder a user made).
    """
    if not (out.exists() or out.is_symlink()):
        return
    if not force:
        raise OutputExistsError(out)
    if not is_run_folder(out):
        what = ("a file" if out.is_file() and not out.is_symlink() else
                "a symbolic link" if out.is_symlink() else "a folder that is not a run folder")
        raise OutputError(f"{out} is {what} (a run folder has {', '.join(RUN_FILES)} and regular "
                          "files only): --force replaces only a run folder; choose another "
                          "output folder", out)
