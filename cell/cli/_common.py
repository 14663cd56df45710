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
