"""Figures, one module per stage. Each function takes computed objects, draws, and saves a PNG;
nothing is recomputed here.

May import: `flexsym.studies`, `flexsym.bench`, `flexsym.planning`, `flexsym.model`, `flexsym.files`; never the
command line. Loads matplotlib (Agg), so nothing below it imports a plot.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

STYLE = {"figure.dpi": 110, "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False,
         "axes.spines.right": False, "font.size": 9, "legend.frameon": False}


def save(fig: plt.Figure, path: str | os.PathLike) -> None:
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
