"""Shared planner test problems: the paper's Table 1 tasks, a sole-like rim, random knot sets."""

from __future__ import annotations

import numpy as np

TASK1 = np.array([(0, 0, 0), (100, 0, 0), (100, 100, 0), (200, 100, 0), (200, 0, 0)], float)
TASK2 = np.array([(0, 0, 0), (100, 0, 0), (100, 200, 0), (400, 200, 0), (400, 0, 0)], float)


def rim(n: int = 169) -> np.ndarray:
    """A closed sole-like loop (about 290 x 105 mm, 657 mm around, gently 3-D), not repeated."""
    th = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack([145.0 * np.cos(th), 52.5 * np.sin(th) * (1 - 0.15 * np.cos(th)),
                            5.0 * np.sin(2 * th)])


def random_knots(seed: int, n: int, scale: float, kind: str) -> np.ndarray:
    """Random knot sets of several kinds, consecutive knots at least 1e-3 * scale apart.

    kinds: "walk" (3-D random walk), "collinear" (near-collinear run), "hairpin" (back and
    forth along a line), "planar" (2-D zig-zag), "spiky" (wildly uneven spacing).
    """
    rng = np.random.default_rng(seed)
    if kind == "walk":
        steps = rng.normal(size=(n - 1, 3))
    elif kind == "collinear":
        steps = np.column_stack([rng.uniform(0.2, 1.0, n - 1), 1e-4 * rng.normal(size=(n - 1, 2))])
    elif kind == "hairpin":
        sign = np.where(np.arange(n - 1) % 2 == 0, 1.0, -1.0)
        steps = np.column_stack([sign * rng.uniform(0.5, 1.0, n - 1), 0.01 * rng.normal(size=(n - 1, 2))])
    elif kind == "planar":
        steps = np.column_stack([rng.uniform(0.1, 1.0, n - 1), rng.uniform(-1, 1, n - 1), np.zeros(n - 1)])
    else:  # spiky
        steps = rng.normal(size=(n - 1, 3)) * 10.0 ** rng.uniform(-2, 1, (n - 1, 1))
    lengths = np.linalg.norm(steps, axis=1, keepdims=True)
    steps = steps / lengths * np.maximum(lengths, 1e-3)
    knots = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    return knots * (scale / max(np.ptp(knots, axis=0).max(), 1e-12))
