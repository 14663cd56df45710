"""Shared fixtures: a PyBullet world in DIRECT mode, seeded generators, temporary folders."""

from __future__ import annotations

import numpy as np
import pytest

from cell.world import World


@pytest.fixture
def world():
    """A fresh PyBullet world in DIRECT mode, always disconnected afterwards."""
    w = World(gui=False)
    try:
        yield w
    finally:
        w.close()


@pytest.fixture
def rng():
    """A seeded generator: tests that draw are deterministic."""
    return np.random.default_rng(12345)
