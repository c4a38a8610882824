"""Shared helpers of the plotting modules."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def new_figure(**kwargs: Any):
    """A matplotlib Figure on the Agg canvas (no pyplot, no window, no backend change)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(**kwargs)
    FigureCanvasAgg(figure)
    return figure


def save(figure, path: str | Path | None, dpi: int = 150):
    """Save ``figure`` to ``path`` (PNG by suffix) when a path is given; return the figure."""
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(path, dpi=dpi, bbox_inches="tight")
    return figure
