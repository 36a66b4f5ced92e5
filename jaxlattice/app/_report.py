"""What the applications' reports share: a figure's result record, markdown tables and a
description of the machine that ran them."""

from __future__ import annotations

import dataclasses
import os
import platform

__all__ = ["FigureResult", "md_table", "machine", "pyplot", "save_png_pdf"]


@dataclasses.dataclass
class FigureResult:
    """What one figure shows: the claim, the numbers (a markdown table), whether they bear
    the claim out, and the files written."""

    name: str
    title: str
    claim: str
    table: str
    holds: bool
    files: list
    seconds: float = 0.0
    data: dict = dataclasses.field(default_factory=dict)


def md_table(rows, header) -> str:
    """A markdown table of ``rows`` under ``header``."""
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def machine() -> dict:
    import jax

    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpu_count": os.cpu_count(), "jax": jax.__version__,
            "device": str(jax.devices()[0])}


def pyplot():
    """matplotlib's pyplot on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png_pdf(fig, out, stem):
    """Save ``fig`` as ``out/stem.png`` and ``.pdf`` and close it; the paths written."""
    from ..plot import save_figure

    paths = save_figure(fig, os.path.join(out, stem))
    pyplot().close(fig)
    return paths
