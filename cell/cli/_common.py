"""Argument types shared by the subcommands: each rejects a bad value with one clear line."""

from __future__ import annotations

import argparse
import math


def _parse(text: str, cast, ok, what: str):
    try:
        value = cast(text)
    except ValueError:
        kind = "an integer" if cast is int else "a number"
        raise argparse.ArgumentTypeError(f"not {kind}: {text!r}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite float > 0."""
    return _parse(text, float, lambda v: math.isfinite(v) and v > 0, "a finite number > 0")


def nonnegative_float(text: str) -> float:
    """argparse type: a finite float >= 0."""
    return _parse(text, float, lambda v: math.isfinite(v) and v >= 0, "a finite number >= 0")


def unit_float(text: str) -> float:
    """argparse type: a float in [0, 1]."""
    return _parse(text, float, lambda v: 0.0 <= v <= 1.0, "in [0, 1]")


def positive_int(text: str) -> int:
    """argparse type: an integer > 0."""
    return _parse(text, int, lambda v: v > 0, "an integer > 0")


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _parse(text, int, lambda v: v >= 0, "an integer >= 0")


def knot_count(text: str) -> int:
    """argparse type: a number of knots, an integer >= 4."""
    return _parse(text, int, lambda v: v >= 4, "an integer >= 4 (the fewest knots of a loop)")


def finite_float(text: str) -> float:
    """argparse type: any finite float."""
    return _parse(text, float, math.isfinite, "a finite number")


# -- options generated from the settings dataclasses: a default lives in one place -----------
def setting(proto, path: str):
    """The value at a dotted ``path`` of a (nested) settings dataclass instance."""
    node = proto
    for part in path.split("."):
        node = getattr(node, part)
    return node


def _show(value) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, tuple):  # an nargs option: its values as typed
        return " ".join(_show(v) for v in value)
    return "none" if value is None else str(value)


def add_setting_options(parser, proto, options: dict) -> None:
    """Add one option per entry of ``options``: ``{flag: (settings path, help, argparse kwargs)}``.

    The default shown in ``--help`` is read from ``proto`` (the settings' defaults), the option's
    own default is None ("not given": the settings keep their value), booleans become
    ``--flag/--no-flag``, and the value type follows the default's unless the kwargs say.
    """
    for flag, (path, help_, kw) in options.items():
        default = setting(proto, path)
        kw = dict(kw)
        if isinstance(default, bool):
            kw.setdefault("action", argparse.BooleanOptionalAction)
        elif "choices" not in kw:
            kw.setdefault("type", int if isinstance(default, int) else
                          finite_float if isinstance(default, float) else str)
        kw.setdefault("metavar", flag.lstrip("-").replace("-", "_").upper())
        if kw.get("action") or "choices" in kw:
            kw.pop("metavar")
        parser.add_argument(flag, dest=path.replace(".", "__"), default=None,
                            help=f"{help_} (default: {_show(default)})", **kw)


def apply_setting_options(args, settings: dict, options: dict) -> dict:
    """Put the options given on the command line into a settings dict (``to_dict()`` form)."""
    for path, *_ in options.values():
        value = getattr(args, path.replace(".", "__"))
        if value is None:
            continue
        node = settings
        *parents, leaf = path.split(".")
        for part in parents:
            node = node[part]
        node[leaf] = value
    return settings


def option_for(name: str | None, options: dict) -> str | None:
    """The flag of a settings error's field ``name``: the option whose settings path is ``name``
    (a dotted path, e.g. ``glue.flow_mm3_s``), else, for a plain name, whose path ends in it."""
    if not name:
        return None
    for flag, (path, *_) in options.items():
        if path == name:
            return flag
    for flag, (path, *_) in options.items():
        if "." not in name and path.split(".")[-1] == name:
            return flag
    return None


def name_option(exc: Exception, flags: dict) -> Exception:
    """Put the option behind an error's ``name`` attribute in front of its message
    (``--rate: ...``); ``flags`` maps names to options. Returns the error, changed in place."""
    flag = flags.get(getattr(exc, "name", None) or "")
    if flag and not str(exc).startswith(flag):
        exc.args = (f"{flag}: {exc}", *exc.args[1:])
    return exc


def show_progress(args) -> bool:
    """Whether to draw a progress bar: not with ``--no-progress``, and only on a terminal (a bar
    redrawn into a log or a pipe is noise, not the command's output)."""
    import sys

    return not args.no_progress and sys.stderr.isatty()
