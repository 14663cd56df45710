"""Figure helpers shared by the stages: a headless matplotlib figure and a safe PNG save.

Each stage keeps its own ``plot_*`` functions next to its data (``cell.sole.plot_sole``...);
they all make figures with :func:`figure` and write them with :func:`save_figure`.
"""

from __future__ import annotations

import os
from pathlib import Path

from .io import atomic_path

__all__ = ["figure", "save_figure"]


def figure(*args, **kwargs):
    """``matplotlib.pyplot.subplots`` on the headless Agg backend; returns (fig, axes)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kwargs)


def save_figure(fig, path: str | os.PathLike, *, force: bool = False, dpi: int = 120) -> Path:
    """Save ``fig`` as PNG (atomically, never over an existing file unless ``force``), close it."""
    import matplotlib.pyplot as plt

    try:
        with atomic_path(path, force) as tmp:
            fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format=Path(path).suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return Path(path)
